//! The patient model from noisy 3D keypoints against the ground truth: the regressor alone, and
//! the regressor plus the refinement; per-keypoint errors as in the paper's Table S2, the targets'
//! positioning errors, and whether the stated 95 % radius holds.

use std::sync::Arc;

use autocbct::body::estimate::BodyEstimator;
use autocbct::body::fit::KeypointObs;
use autocbct::body::joints::{KeypointSet, PAPER15_SHORT};
use autocbct::body::prior::LyingPrior;
use autocbct::body::regressor::{BodyRegressor, default_path};
use autocbct::body::{Body, PosedBody, RoiId};
use autocbct::util::rng::Rng;
use glam::DVec3;

mod common;

use common::ort_backend as backend;

/// The shipped body model and regressor, or `None` when ONNX Runtime is not available here.
fn estimator() -> Option<(Arc<Body>, BodyEstimator)> {
    let backend = backend()?;
    let body = Arc::new(Body::load_default().unwrap());
    let regressor = BodyRegressor::load(&backend, &default_path()).unwrap();
    Some((body.clone(), BodyEstimator::new(body, regressor)))
}

/// A patient from the lying prior on the table near the isocenter (posed into `posed`): its true
/// keypoints, and those keypoints with Gaussian noise of `sigma_m` per axis as observations.
fn noisy_patient(
    body: &Body,
    prior: &LyingPrior,
    rng: &mut Rng,
    posed: &mut PosedBody,
    sigma_m: f64,
) -> (Vec<DVec3>, [Option<KeypointObs>; 15]) {
    let mut truth = prior.sample(&body.model, rng).params;
    truth.translation = DVec3::new(rng.range(-0.05, 0.05), rng.range(-0.6, -0.2), -0.12);
    body.model.forward(&truth, posed);
    let kp = body.keypoints.keypoints(KeypointSet::Paper15, posed);
    let mut obs = [None; 15];
    for (o, p) in obs.iter_mut().zip(&kp) {
        let noise = DVec3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_m;
        *o = Some(KeypointObs {
            position: *p + noise,
            sigma_m,
        });
    }
    (kp, obs)
}

#[test]
fn regression_and_refinement_against_the_truth() {
    let Some((body, mut est)) = estimator() else {
        return;
    };
    // Patients the network has not seen (training used seed 1), on the table at the isocenter.
    let prior = LyingPrior::default();
    let mut rng = Rng::new(4242);
    let mut posed = PosedBody::for_model(&body.model);
    let n = 150;
    let sigma_m = 0.008;
    let (mut net_err, mut fit_err) = (vec![0.0; 15], vec![0.0; 15]);
    let mut roi_err = std::collections::BTreeMap::<RoiId, (f64, f64, usize)>::new();
    let (mut within, mut total) = (0, 0);
    for _ in 0..n {
        let (kp, obs) = noisy_patient(&body, &prior, &mut rng, &mut posed, sigma_m);
        let true_rois = body.rois.locate_all(&posed);
        est.reset();
        let e = est.estimate(&obs).unwrap();
        // Network alone.
        let mut net_posed = PosedBody::for_model(&body.model);
        body.model.forward(&e.network, &mut net_posed);
        let net_kp = body.keypoints.keypoints(KeypointSet::Paper15, &net_posed);
        let mut fit_posed = PosedBody::for_model(&body.model);
        body.model.forward(&e.fit.params, &mut fit_posed);
        let fit_kp = body.keypoints.keypoints(KeypointSet::Paper15, &fit_posed);
        for k in 0..15 {
            net_err[k] += (net_kp[k] - kp[k]).length() / n as f64;
            fit_err[k] += (fit_kp[k] - kp[k]).length() / n as f64;
        }
        let net_rois = body.rois.locate_all(&net_posed);
        for t in &e.targets {
            let Some(truth) = true_rois.iter().find(|r| r.id == t.location.id) else {
                continue;
            };
            let Some(net) = net_rois.iter().find(|r| r.id == t.location.id) else {
                continue;
            };
            let fit_d = (t.location.position - truth.position).length();
            let entry = roi_err.entry(t.location.id).or_default();
            entry.0 += (net.position - truth.position).length() / n as f64;
            entry.1 += fit_d / n as f64;
            entry.2 += 1;
            within += usize::from(fit_d <= t.radius95_m);
            total += 1;
        }
    }
    println!("| keypoint | {} | mean |", PAPER15_SHORT.join(" | "));
    println!("|---|{}---|", "---|".repeat(15));
    for (label, err) in [
        ("regression (cm)", &net_err),
        ("regression + refinement (cm)", &fit_err),
    ] {
        println!(
            "| {label} | {} | {:.2} |",
            err.iter()
                .map(|e| format!("{:.2}", e * 100.0))
                .collect::<Vec<_>>()
                .join(" | "),
            err.iter().sum::<f64>() / 15.0 * 100.0
        );
    }
    println!("| target | regression (cm) | + refinement (cm) |");
    println!("|---|---|---|");
    for (id, (a, b, _)) in &roi_err {
        println!("| {} | {:.2} | {:.2} |", id.label(), a * 100.0, b * 100.0);
    }
    println!("targets within their stated 95 % radius: {within}/{total}");
    let mean_fit = fit_err.iter().sum::<f64>() / 15.0;
    let mean_net = net_err.iter().sum::<f64>() / 15.0;
    // The paper's mean joint error is 2.30 cm; the refinement must not make things worse.
    assert!(
        mean_fit < 0.023,
        "mean keypoint error {:.2} cm",
        mean_fit * 100.0
    );
    assert!(
        mean_fit <= mean_net,
        "refinement made it worse: {mean_net} -> {mean_fit}"
    );
    let head_top = roi_err[&RoiId::HeadTop].1;
    let radial = 0.5 * (roi_err[&RoiId::RadialArteryLeft].1 + roi_err[&RoiId::RadialArteryRight].1);
    // With 8 mm of noise per axis on every keypoint (what the triangulation gives at 2 px), the
    // head top lands at about 1.1 cm: above the paper's 0.86 cm, and said so in the notes.
    assert!(
        head_top < 0.012,
        "head top {:.2} cm (the paper: 0.86)",
        head_top * 100.0
    );
    assert!(
        radial < 0.0234,
        "radial artery {:.2} cm (the paper: 2.34)",
        radial * 100.0
    );
    assert!(
        within as f64 >= 0.9 * total as f64,
        "only {within}/{total} targets within their 95 % radius"
    );
}

#[test]
fn missing_hips_and_a_wrong_model_file_are_refused() {
    let Some(backend) = backend() else { return };
    let body = Arc::new(Body::load_default().unwrap());
    let regressor = BodyRegressor::load(&backend, &default_path()).unwrap();
    let mut est = BodyEstimator::new(body, regressor);
    let obs = [Some(KeypointObs {
        position: DVec3::ZERO,
        sigma_m: 0.01,
    }); 15];
    let mut no_hip = obs;
    no_hip[3] = None;
    let err = est.estimate(&no_hip).unwrap_err().to_string();
    assert!(err.contains("left hip"), "{err}");
    // A model with the wrong inputs (the self-test model) is refused by name.
    let dir = tempfile::tempdir().unwrap();
    let wrong = dir.path().join("wrong.onnx");
    std::fs::write(&wrong, autocbct::ml::selftest::tiny_model()).unwrap();
    let err = BodyRegressor::load(&backend, &wrong)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("wrong.onnx") && err.contains("15 keypoints"),
        "{err}"
    );
}

/// One confidently wrong keypoint (a staff member's hand taken for the left wrist, 15 cm off,
/// with the σ of a good point): the Huber loss keeps the rest of the body nearer where the other
/// keypoints put it than least squares does (measured: 1.34 cm to 1.19 cm). The regressor still
/// sees the wrong point, so its start is off either way.
#[test]
fn one_confidently_wrong_keypoint_does_not_drag_the_body() {
    let Some((body, mut est)) = estimator() else {
        return;
    };
    let prior = LyingPrior::default();
    let sigma_m = 0.008;
    let wrong = PAPER15_SHORT.iter().position(|s| *s == "L.Wr.").unwrap();
    let mut errors = Vec::new();
    for huber in [None, Some(3.0)] {
        est.options.huber_sigmas = huber;
        let mut rng = Rng::new(77);
        let mut posed = PosedBody::for_model(&body.model);
        let mut fit_posed = PosedBody::for_model(&body.model);
        let (mut sum, mut n) = (0.0, 0);
        for _ in 0..40 {
            let (kp, mut obs) = noisy_patient(&body, &prior, &mut rng, &mut posed, sigma_m);
            let a = rng.range(0.0, std::f64::consts::TAU);
            if let Some(o) = obs[wrong].as_mut() {
                o.position += DVec3::new(a.cos(), a.sin(), 0.0) * 0.15;
            }
            est.reset();
            let e = est.estimate(&obs).unwrap();
            body.model.forward(&e.fit.params, &mut fit_posed);
            let fit_kp = body.keypoints.keypoints(KeypointSet::Paper15, &fit_posed);
            for k in (0..15).filter(|&k| k != wrong) {
                sum += (fit_kp[k] - kp[k]).length();
                n += 1;
            }
        }
        errors.push(sum / n as f64);
    }
    println!(
        "the other keypoints' mean error with a 15 cm wrong left wrist: least squares {:.2} cm, Huber at 3 σ {:.2} cm",
        errors[0] * 100.0,
        errors[1] * 100.0
    );
    assert!(
        errors[1] < 0.95 * errors[0],
        "Huber {:.4} m against least squares {:.4} m",
        errors[1],
        errors[0]
    );
}
