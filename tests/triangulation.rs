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
        let posed = sim.patient_at(0.0, &sim.initial_state);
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

/// How often a detection is a gross outlier, and where it lands.
#[derive(Clone, Copy, Debug)]
struct Outliers {
    /// The probability of an outlier per detection.
    rate: f64,
    /// Anywhere in the image (another person, a reflection) instead of 30–150 px from the truth
    /// (a neighbouring joint, a swapped side).
    anywhere: bool,
}

impl Outliers {
    const NONE: Self = Self::near(0.0);

    const fn near(rate: f64) -> Self {
        Self {
            rate,
            anywhere: false,
        }
    }

    const fn anywhere(rate: f64) -> Self {
        Self {
            rate,
            anywhere: true,
        }
    }
}

/// Simulated detections of `p`: Gaussian noise of `sigma` px, and with the probability
/// `outliers` gives a gross outlier, where it says.
fn detections(
    cams: &[Camera],
    p: &Point3<f64>,
    sigma: f64,
    outliers: Outliers,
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
    outliers: Outliers,
    rng: &mut Rng,
) -> Vec<Option<(Observation, bool)>> {
    cams.iter()
        .map(|c| {
            let (uv, _) = c.project(p)?;
            let outlier = rng.chance(outliers.rate);
            let (du, dv, rho) = if outlier && outliers.anywhere {
                let (w, h) = (
                    f64::from(c.intrinsics.width),
                    f64::from(c.intrinsics.height),
                );
                (
                    rng.range(0.0, w) - uv.x,
                    rng.range(0.0, h) - uv.y,
                    rng.range(0.2, 0.9),
                )
            } else if outlier {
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
fn oracle_error(cams: &[Camera], points: &[Point3<f64>], sigma: f64, outliers: Outliers) -> f64 {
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
    outliers: Outliers,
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
    outliers: Outliers,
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
        let none = Outliers::NONE;
        let (b0, _) = mean_error(&cams, &points, baseline.clone(), sigma, none, None);
        let (o0, _) = mean_error(&cams, &points, ours.clone(), sigma, none, Some(&bounds));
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
        for outliers in [
            Outliers::near(0.1),
            Outliers::near(0.3),
            Outliers::anywhere(0.1),
            Outliers::anywhere(0.3),
        ] {
            let (b, _) = mean_error(&cams, &points, baseline.clone(), sigma, outliers, None);
            let (p, _) = mean_error(&cams, &points, paper.clone(), sigma, outliers, None);
            let (u, u_refused) = mean_error(&cams, &points, ours.clone(), sigma, outliers, None);
            let (o, refused) =
                mean_error(&cams, &points, ours.clone(), sigma, outliers, Some(&bounds));
            let excess = (b - b0) / (o - o0).max(1e-4);
            let oracle = oracle_error(&cams, &points, sigma, outliers);
            let (rate, model) = (
                outliers.rate,
                if outliers.anywhere {
                    "anywhere in the image"
                } else {
                    "30–150 px off"
                },
            );
            println!(
                "| {sigma} | {:.0} %, {model} | {:.1} | {:.1} | {:.1} | {:.1} % | {:.1} | {:.1} % | {:.1}x | {excess:.1}x | {:.1} | {:.1}x |",
                rate * 100.0,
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
                "σ {sigma}, {outliers:?}: excess ratio {excess:.2}"
            );
            // With one outlier in three views in a tenth of the detections, the two views left
            // are what any method has: ours stays within a fifth of the oracle's error.
            if rate <= 0.1 {
                assert!(
                    o <= oracle * 1.2,
                    "σ {sigma}, {outliers:?}: {o:.4} against the oracle's {oracle:.4}"
                );
            }
            // Outliers anywhere in the image are cut threefold outright. Those 30-150 px off at
            // σ 5 px are not: even the oracle cuts a tenth of them only 2.6-fold, since the
            // noise it cannot remove is most of what is left.
            if outliers.anywhere {
                assert!(
                    b >= 3.0 * o,
                    "σ {sigma}, {outliers:?}: {b:.4} against {o:.4}"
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
    let mut obs = detections(&cams, &p, 0.0, Outliers::NONE, &mut Rng::new(1));
    obs[1] = None;
    obs[2] = None;
    assert!(
        t.triangulate(&obs).is_none(),
        "one view must not triangulate"
    );
    // A gross outlier in camera 2 every time: it is the excluded one.
    let mut rng = Rng::new(5);
    for p in &points {
        let mut obs = detections(&cams, p, 1.0, Outliers::NONE, &mut rng);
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

/// The lab's set-ups where the C-arm hides the head in some views (table raised 5 cm and moved
/// 10 cm, propeller at ±30°): per joint, the truth's pixels with 1 px noise, and where the C-arm
/// hides the joint a confident guess 6 px off (what the detector does there: 5.7 px at ρ 0.90 in
/// the lab suite's run 1406). Triangulated with and without the line-of-sight check on the
/// rendered depth: the mean error (mm) over the joints with a hidden view, and over those every
/// view sees, with how many of the latter the check changed.
#[test]
fn a_view_the_c_arm_hides_leaves_the_joint() {
    use autocbct::track::line_of_sight::{LineOfSightOptions, triangulate_in_sight};
    let mut rng = Rng::new(77);
    let (mut hidden, mut seen) = ((0.0, 0.0, 0), (0.0, 0.0, 0));
    let (mut seen_changed, mut hidden_changed) = (0, 0);
    for (k, seed) in (1800..1806).enumerate() {
        let sim =
            SimulatedSuite::new(Scenario::by_name_or_path("lab-head").unwrap(), seed).unwrap();
        let mut state = sim.initial_state.clone();
        let propeller = if k % 2 == 0 { 30f64 } else { -30.0 };
        for (name, d) in [
            ("table_height", 0.05),
            ("table_longitudinal", 0.10),
            ("propeller", propeller.to_radians()),
        ] {
            let v = sim.suite.get(&state, name).unwrap();
            sim.suite.set(&mut state, name, v + d);
        }
        assert!(sim.suite.limit_violation(&state).is_none());
        let (fs, gt) = sim.frame(0, &state);
        let depths: Vec<_> = fs.views.iter().map(|v| Some(&*v.depth)).collect();
        let mut plain = Triangulator::new(sim.cameras.clone(), TriangulatorOptions::default());
        let mut checked = Triangulator::new(sim.cameras.clone(), TriangulatorOptions::default());
        for (j, truth) in gt.paper15.iter().enumerate() {
            let truth = Point3::from(*truth);
            let mut any_hidden = false;
            let obs: Vec<Option<Observation>> = gt
                .views
                .iter()
                .map(|v| {
                    let t = &v.paper15[j];
                    if !t.in_frustum {
                        return None;
                    }
                    let by_c_arm = t
                        .occluded_by
                        .as_deref()
                        .is_some_and(|b| b.starts_with("C-arm"));
                    any_hidden |= by_c_arm;
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    let off = if by_c_arm { 6.0 } else { 0.0 };
                    Some(Observation {
                        uv: Point2::new(
                            t.uv[0] + rng.normal() + off * a.cos(),
                            t.uv[1] + rng.normal() + off * a.sin(),
                        ),
                        confidence: 0.9,
                        visibility: 1.0,
                    })
                })
                .collect();
            let all_visible = gt.views.iter().all(|v| v.paper15[j].visible());
            let (Some(a), Some(b)) = (
                plain.triangulate(&obs),
                triangulate_in_sight(
                    &mut checked,
                    &obs,
                    &depths,
                    Some(&LineOfSightOptions::default()),
                )
                .point,
            ) else {
                continue;
            };
            let (ea, eb) = (
                (a.point - truth).norm() * 1e3,
                (b.point - truth).norm() * 1e3,
            );
            if any_hidden {
                hidden_changed += usize::from(a.cameras != b.cameras);
                hidden = (hidden.0 + ea, hidden.1 + eb, hidden.2 + 1);
            } else if all_visible {
                seen = (seen.0 + ea, seen.1 + eb, seen.2 + 1);
                seen_changed += usize::from(a.cameras != b.cameras);
            }
        }
    }
    let mean = |(a, b, n): (f64, f64, usize)| (a / n as f64, b / n as f64, n);
    let (h, s) = (mean(hidden), mean(seen));
    println!(
        "joints with a view the C-arm hides: {} (mean error {:.1} mm without the check, {:.1} mm with it; {} changed)",
        h.2, h.0, h.1, hidden_changed
    );
    println!(
        "joints every view sees: {} (mean error {:.1} mm without, {:.1} mm with; {} changed)",
        s.2, s.0, s.1, seen_changed
    );
    assert!(h.2 >= 5, "the set-ups hide some joints: {h:?}");
    assert!(
        2 * hidden_changed > h.2 && h.1 < 0.75 * h.0,
        "the check must catch most hidden views and cut their joints' error: {h:?}, {hidden_changed}"
    );
    assert!(
        s.2 >= 30 && seen_changed == 0,
        "visible joints untouched: {s:?}, {seen_changed}"
    );
}

#[test]
fn the_noise_estimate_follows_the_detections_noise() {
    let (cams, points, bounds) = truth();
    for sigma in [1.0, 2.0, 5.0] {
        for outliers in [Outliers::NONE, Outliers::near(0.1)] {
            let mut t = Triangulator::new(cams.clone(), TriangulatorOptions::default());
            t.set_bounds(Some(bounds.clone()));
            assert_eq!(t.noise_px(), None, "no estimate before any joint");
            error_over(&mut t, &cams, &points, sigma, outliers, false);
            let n = t.noise_px().expect("an estimate after 480 joints");
            println!(
                "σ {sigma} px, {:.0} % outliers: estimated {n:.2} px",
                outliers.rate * 100.0
            );
            assert!(
                (n / sigma - 1.0).abs() < 0.1,
                "σ {sigma}, {outliers:?}: estimated {n:.3} px"
            );
        }
    }
}

/// Lenses with distortion (a wide-angle barrel, as on many RGB-D colour cameras; it moves the
/// joints, near the image centre, by 1.2 px on average): the
/// triangulator works in the undistorted image, so raw pixels undistorted first give back the
/// truth, whatever the lens; the raw pixels themselves would not.
#[test]
fn a_distorted_lens_triangulates_from_undistorted_pixels() {
    let (mut cams, points, _) = truth();
    for c in &mut cams {
        c.intrinsics.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
    }
    let mut t = Triangulator::new(cams.clone(), TriangulatorOptions::default());
    let (mut worst_m, mut raw_sum_m, mut shift_sum_px, mut n) = (0.0_f64, 0.0, 0.0, 0);
    for p in &points {
        let raw: Vec<Point2<f64>> = cams.iter().map(|c| c.project(p).unwrap().0).collect();
        let obs = |undistort: bool| -> Vec<Option<Observation>> {
            cams.iter()
                .zip(&raw)
                .map(|(c, uv)| {
                    Some(Observation {
                        uv: if undistort {
                            c.intrinsics.undistort_px(uv)
                        } else {
                            *uv
                        },
                        confidence: 1.0,
                        visibility: 1.0,
                    })
                })
                .collect()
        };
        let x = t.triangulate(&obs(true)).unwrap();
        worst_m = worst_m.max((x.point - p).norm());
        if let Some(x) = t.triangulate(&obs(false)) {
            raw_sum_m += (x.point - p).norm();
            n += 1;
        }
        shift_sum_px += cams
            .iter()
            .zip(&raw)
            .map(|(c, uv)| (c.intrinsics.undistort_px(uv) - uv).norm())
            .sum::<f64>()
            / cams.len() as f64;
    }
    let (raw_mean_m, shift_px) = (raw_sum_m / n as f64, shift_sum_px / points.len() as f64);
    eprintln!(
        "distorted lenses: worst error {:.2e} m from undistorted pixels; {:.1} mm mean from raw \
         pixels ({n} of {} points); the lens moves a joint by {shift_px:.1} px on average",
        worst_m,
        raw_mean_m * 1e3,
        points.len()
    );
    assert!(worst_m < 1e-6, "{worst_m} m");
    assert!(
        shift_px > 0.5,
        "the lens must matter for the test to mean anything"
    );
    assert!(raw_mean_m > 5e-3, "{raw_mean_m} m");
}
