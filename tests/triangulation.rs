//! Triangulation against the simulated ground truth, with noisy and outlying detections.

use autocbct::body::joints::KeypointSet;
use autocbct::detect::PatientRegion;
use autocbct::geometry::camera::Camera;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::triangulate::{JointBounds, Observation, Triangulator, TriangulatorOptions};
use autocbct::util::rng::Rng;
use nalgebra::{Point2, Point3};

/// Truth joints (paper 15) of several patients in the suite, the cameras, and where the
/// patient region says joints can be (10 cm slack).
fn truth() -> (Vec<Camera>, Vec<Point3<f64>>, JointBounds) {
    let mut points = Vec::new();
    let mut cams = Vec::new();
    let mut bounds = None;
    for seed in 0..8 {
        let sim = SimulatedSuite::new(Scenario::by_name_or_path("lab-head").unwrap(), 100 + seed)
            .unwrap();
        let posed = sim.patient_at(&sim.initial_state);
        for p in sim.body.keypoints.keypoints(KeypointSet::Paper15, &posed) {
            points.push(Point3::new(p.x, p.y, p.z));
        }
        cams = sim.cameras.clone();
        let region = PatientRegion::for_suite(
            &sim.suite,
            &sim.initial_state,
            sim.patient.sample.head_first,
        )
        .unwrap();
        bounds = Some(region.joint_bounds(0.1));
    }
    let bounds = bounds.unwrap();
    assert!(
        points.iter().all(|p| bounds.contains(p)),
        "every true joint lies in the bounds"
    );
    (cams, points, bounds)
}

/// Simulated detections of `p`: Gaussian noise of `sigma` px, and with probability `outliers`
/// a gross outlier 30–150 px away.
fn detections(
    cams: &[Camera],
    p: &Point3<f64>,
    sigma: f64,
    outliers: f64,
    rng: &mut Rng,
) -> Vec<Option<Observation>> {
    labelled_detections(cams, p, sigma, outliers, rng)
        .into_iter()
        .map(|d| d.map(|(o, _)| o))
        .collect()
}

/// [`detections`], each with whether it is an outlier.
fn labelled_detections(
    cams: &[Camera],
    p: &Point3<f64>,
    sigma: f64,
    outliers: f64,
    rng: &mut Rng,
) -> Vec<Option<(Observation, bool)>> {
    cams.iter()
        .map(|c| {
            let (uv, _) = c.project(p)?;
            let outlier = rng.chance(outliers);
            let (du, dv, rho) = if outlier {
                let (r, a) = (
                    rng.range(30.0, 150.0),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                (r * a.cos(), r * a.sin(), rng.range(0.2, 0.9))
            } else {
                (
                    rng.normal() * sigma,
                    rng.normal() * sigma,
                    rng.range(0.6, 1.0),
                )
            };
            Some((
                Observation {
                    uv: Point2::new(uv.x + du, uv.y + dv),
                    confidence: rho,
                    visibility: 1.0,
                },
                outlier,
            ))
        })
        .collect()
}

/// The bound no method can beat: an oracle told which detections are outliers triangulates the
/// rest (at least two views) by least squares, from the same detections as [`mean_error`].
fn oracle_error(cams: &[Camera], points: &[Point3<f64>], sigma: f64, outliers: f64) -> f64 {
    let opts = TriangulatorOptions {
        weighted: false,
        subset_search: false,
        huber_px: 1e9,
        truncate_px: None,
        require_consensus: false,
        ..Default::default()
    };
    let mut t = Triangulator::new(cams.to_vec(), opts);
    error_over(&mut t, cams, points, sigma, outliers, true)
}

/// The mean error of `t` over four rounds of detections of `points` (the same detections for
/// every caller: one seed), with the outliers left out when `drop_outliers`.
fn error_over(
    t: &mut Triangulator,
    cams: &[Camera],
    points: &[Point3<f64>],
    sigma: f64,
    outliers: f64,
    drop_outliers: bool,
) -> f64 {
    let mut rng = Rng::new(2024);
    let (mut sum, mut n) = (0.0, 0);
    for _ in 0..4 {
        for p in points {
            let obs: Vec<_> = labelled_detections(cams, p, sigma, outliers, &mut rng)
                .into_iter()
                .map(|d| d.and_then(|(o, outlier)| (!(drop_outliers && outlier)).then_some(o)))
                .collect();
            if let Some(x) = t.triangulate(&obs) {
                sum += (x.point - p).norm();
                n += 1;
            }
        }
    }
    sum / n as f64
}

fn mean_error(
    cams: &[Camera],
    points: &[Point3<f64>],
    opts: TriangulatorOptions,
    sigma: f64,
    outliers: f64,
    bounds: Option<&JointBounds>,
) -> (f64, f64) {
    let mut t = Triangulator::new(cams.to_vec(), opts);
    t.set_bounds(bounds.cloned());
    let e = error_over(&mut t, cams, points, sigma, outliers, false);
    (e, t.refusal_rate())
}

#[test]
fn two_stage_cuts_the_error_under_outliers_threefold() {
    let (cams, points, bounds) = truth();
    let baseline = TriangulatorOptions {
        weighted: false,
        subset_search: false,
        refine: false,
        truncate_px: None,
        require_consensus: false,
        ..Default::default()
    };
    let paper = TriangulatorOptions {
        truncate_px: None,
        squared_cost: false,
        require_consensus: false,
        ..Default::default()
    };
    let ours = TriangulatorOptions::default();
    println!(
        "| noise σ (px) | outliers | all-view DLT (mm) | paper's two-stage (mm) | ours, no bounds (mm) | refused | ours in the patient region (mm) | refused | ratio | ratio of the excess over no outliers | oracle (mm) | DLT / oracle |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for sigma in [2.0, 5.0] {
        let (b0, _) = mean_error(&cams, &points, baseline.clone(), sigma, 0.0, None);
        let (o0, _) = mean_error(&cams, &points, ours.clone(), sigma, 0.0, Some(&bounds));
        println!(
            "| {sigma} | 0 % | {:.1} | - | - | - | {:.1} | - | {:.1}x | - | - | - |",
            b0 * 1000.0,
            o0 * 1000.0,
            b0 / o0
        );
        assert!(
            o0 <= b0 * 1.2,
            "no outliers: two-stage {o0:.4} vs DLT {b0:.4}"
        );
        for outliers in [0.1, 0.3] {
            let (b, _) = mean_error(&cams, &points, baseline.clone(), sigma, outliers, None);
            let (p, _) = mean_error(&cams, &points, paper.clone(), sigma, outliers, None);
            let (u, u_refused) = mean_error(&cams, &points, ours.clone(), sigma, outliers, None);
            let (o, refused) =
                mean_error(&cams, &points, ours.clone(), sigma, outliers, Some(&bounds));
            let excess = (b - b0) / (o - o0).max(1e-4);
            let oracle = oracle_error(&cams, &points, sigma, outliers);
            println!(
                "| {sigma} | {:.0} % | {:.1} | {:.1} | {:.1} | {:.1} % | {:.1} | {:.1} % | {:.1}x | {excess:.1}x | {:.1} | {:.1}x |",
                outliers * 100.0,
                b * 1000.0,
                p * 1000.0,
                u * 1000.0,
                u_refused * 100.0,
                o * 1000.0,
                refused * 100.0,
                b / o,
                oracle * 1000.0,
                b / oracle
            );
            assert!(o <= u, "the bounds only remove wrong candidates");
            assert!(
                excess >= 3.0,
                "σ {sigma}, {outliers}: excess ratio {excess:.2}"
            );
            // With one outlier in three views in a tenth of the detections, the two views left
            // are what any method has: ours stays within a fifth of the oracle's error.
            if outliers <= 0.1 {
                assert!(
                    o <= oracle * 1.2,
                    "σ {sigma}, {outliers}: {o:.4} against the oracle's {oracle:.4}"
                );
            }
        }
    }
}

#[test]
fn fewer_than_two_views_never_triangulate_and_exclusions_are_counted() {
    let (cams, points, _) = truth();
    let mut t = Triangulator::new(cams.clone(), TriangulatorOptions::default());
    let p = points[0];
    let mut obs = detections(&cams, &p, 0.0, 0.0, &mut Rng::new(1));
    obs[1] = None;
    obs[2] = None;
    assert!(
        t.triangulate(&obs).is_none(),
        "one view must not triangulate"
    );
    // A gross outlier in camera 2 every time: it is the excluded one.
    let mut rng = Rng::new(5);
    for p in &points {
        let mut obs = detections(&cams, p, 1.0, 0.0, &mut rng);
        if let Some(o) = obs[2].as_mut() {
            o.uv.x += 120.0;
        }
        t.triangulate(&obs).unwrap();
    }
    let rates = t.exclusion_rates();
    assert!(
        rates[2].1 > 0.95 && rates[0].1 < 0.05 && rates[1].1 < 0.05,
        "{rates:?}"
    );
}
