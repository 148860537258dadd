//! The 2D keypoint detector against the simulated suite's truth, and its refusals of models that
//! do not fit their sidecar.

use std::path::PathBuf;

use autocbct::detect::fusion::Fusion;
use autocbct::detect::multiview::DetectOptions;
use autocbct::detect::score::Scorecard;
use autocbct::detect::{Branches, DetectError, MultiViewDetector, PatientRegion, Sidecar};
use autocbct::ml::onnx_build::{Attr, DataType, ModelBuilder};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};

mod common;

use common::ort_backend as backend;

fn shipped() -> PathBuf {
    autocbct::detect::onnx::default_rgb_sidecar()
}

/// Scores a detector variant on `frames` framesets of a scenario (the scenario's seed unless
/// given) against the truth.
fn score(
    scenario: &str,
    seed: Option<u64>,
    frames: u64,
    variant: (Branches, bool),
    backend: &OrtBackend,
) -> Scorecard {
    score_fused_by(scenario, seed, frames, variant, backend, None, &|_| {})
}

/// As [`score`], with the fusion's parameters given instead of the shipped ones.
fn score_fused_by(
    scenario: &str,
    seed: Option<u64>,
    frames: u64,
    (branches, second_stage): (Branches, bool),
    backend: &OrtBackend,
    fusion: Option<Fusion>,
    adjust: &dyn Fn(&mut DetectOptions),
) -> Scorecard {
    let s = Scenario::by_name_or_path(scenario).unwrap();
    let seed = seed.unwrap_or(s.seed);
    let sim = SimulatedSuite::new(s, seed).unwrap();
    let mut det = match fusion {
        None => MultiViewDetector::load_default(backend, sim.cameras.len()).unwrap(),
        Some(f) => MultiViewDetector::load(backend, &shipped(), sim.cameras.len())
            .unwrap()
            .with_depth(
                backend,
                &autocbct::detect::onnx::default_depth_sidecar(),
                Some(f),
            )
            .unwrap()
            .with_depth_zoom(
                backend,
                &autocbct::detect::onnx::default_depth_zoom_sidecar(),
            )
            .unwrap()
            .with_shipped_depth_parts(backend)
            .unwrap(),
    };
    assert_eq!(det.has_depth_zoom(), det.has_depth());
    assert_eq!(det.has_depth_parts(), det.has_depth());
    assert!(det.has_depth(), "the shipped depth branch and fusion load");
    det.options.branches = branches;
    det.options.second_stage = second_stage;
    adjust(&mut det.options);
    let state = sim.initial_state.clone();
    let region =
        PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first).unwrap();
    let mut card = Scorecard::default();
    for k in 0..frames {
        let (fs, truth) = sim.frame(k * 10, &state);
        let views = det.detect(&fs, &sim.cameras, &region).unwrap();
        assert_eq!(views.len(), 3);
        for (v, t) in views.iter().zip(&truth.views) {
            assert_eq!(v.camera, t.camera);
            card.add(&v.joints, &t.paper15);
        }
    }
    card
}

#[test]
fn the_detector_finds_the_lying_patient_and_the_second_stage_helps() {
    let Some(backend) = backend() else { return };
    let first = score("lab-head", Some(1), 6, (Branches::Rgb, false), &backend).total();
    let second = score("lab-head", Some(1), 6, (Branches::Rgb, true), &backend).total();
    eprintln!(
        "lab-head PCK@0.1/0.15, MPJPE: stage 1 {:.1}/{:.1}, {:.1} px; + stage 2 {:.1}/{:.1}, {:.1} px",
        first.pck10(),
        first.pck15(),
        first.mpjpe_px(),
        second.pck10(),
        second.pck15(),
        second.mpjpe_px()
    );
    assert_eq!(
        second.n,
        6 * 3 * 15,
        "every joint is in the image and scored"
    );
    assert!(second.pck15() > 88.0, "PCK@0.15 {:.1}", second.pck15());
    assert!(
        second.mpjpe_px() < 10.0,
        "MPJPE {:.1} px",
        second.mpjpe_px()
    );
    assert!(second.pck10() > first.pck10() + 5.0);
}

#[test]
fn a_model_that_does_not_fit_its_sidecar_is_refused_naming_both_shapes() {
    let Some(backend) = backend() else { return };
    let dir = tempfile::tempdir().unwrap();
    // A model with a 128-pixel input where the sidecar says 192.
    let bytes = ModelBuilder::new()
        .input("input:0", DataType::Int32, &[1, 128, 128, 3])
        .output("Identity:0", DataType::Float, &[1, 128, 128, 3])
        .node(
            "Cast",
            &["input:0"],
            &["Identity:0"],
            vec![("to", Attr::Int(1))],
        )
        .build();
    std::fs::write(dir.path().join("movenet_lightning.onnx"), bytes).unwrap();
    let text = std::fs::read_to_string(shipped()).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json.as_object_mut().unwrap().remove("sha256");
    let sidecar = dir.path().join("model.json");
    std::fs::write(&sidecar, json.to_string()).unwrap();
    let err = MultiViewDetector::load(&backend, &sidecar, 3).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, DetectError::Model { .. }), "{msg}");
    assert!(
        msg.contains("[1, 192, 192, 3]") && msg.contains("[1, 128, 128, 3]"),
        "{msg}"
    );

    // A checksum that does not match is refused before the model is used.
    json["sha256"] = serde_json::Value::String("00".repeat(32));
    std::fs::write(&sidecar, json.to_string()).unwrap();
    let msg = MultiViewDetector::load(&backend, &sidecar, 1)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("SHA-256"), "{msg}");
}

#[test]
fn a_sidecar_with_a_missing_field_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(shipped()).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json.as_object_mut().unwrap().remove("joints");
    let sidecar = dir.path().join("model.json");
    std::fs::write(&sidecar, json.to_string()).unwrap();
    let msg = Sidecar::read(&sidecar).unwrap_err().to_string();
    assert!(
        msg.contains("model.json") && msg.contains("joints"),
        "{msg}"
    );

    json = serde_json::from_str(&text).unwrap();
    json["output"]["shape"] = serde_json::json!([1, 1, 15, 3]);
    std::fs::write(&sidecar, json.to_string()).unwrap();
    let msg = Sidecar::read(&sidecar).unwrap_err().to_string();
    assert!(
        msg.contains("[1, 1, 17, 3]") && msg.contains("[1, 1, 15, 3]"),
        "{msg}"
    );

    // A heatmap finer than the input cannot be.
    json = serde_json::from_str(&text).unwrap();
    json["output"]["heatmap_side"] = serde_json::json!(400);
    std::fs::write(&sidecar, json.to_string()).unwrap();
    let msg = Sidecar::read(&sidecar).unwrap_err().to_string();
    assert!(msg.contains("heatmap_side 400"), "{msg}");
    // The shipped depth sidecar declares its 64-cell heatmap.
    let depth = Sidecar::read(&autocbct::detect::onnx::default_depth_sidecar()).unwrap();
    assert_eq!(depth.0.heatmap_side(), 64);
    let (rgb, _) = Sidecar::read(&shipped()).unwrap();
    assert_eq!(
        rgb.heatmap_side(),
        192 / 4,
        "a quarter of the input when absent"
    );
}

#[test]
fn under_drapes_the_fused_detector_matches_depth_and_beats_colour_and_the_paper() {
    let Some(backend) = backend() else { return };
    let [rgb, depth, fused] = [Branches::Rgb, Branches::Depth, Branches::Fused]
        .map(|b| score("draped", None, 6, (b, true), &backend).total());
    eprintln!(
        "draped PCK@0.1 / @0.15: RGB {:.1}/{:.1}, depth {:.1}/{:.1}, fused {:.1}/{:.1} (paper 88.9/97.4)",
        rgb.pck10(),
        rgb.pck15(),
        depth.pck10(),
        depth.pck15(),
        fused.pck10(),
        fused.pck15()
    );
    assert!(fused.pck10() >= 88.9 && fused.pck15() >= 97.4);
    assert!(fused.pck10() > rgb.pck10() + 20.0);
    assert!(fused.pck10() >= depth.pck10() && fused.mpjpe_px() <= depth.mpjpe_px() + 0.05);
}

#[test]
fn the_part_crops_bring_the_wrists_elbows_head_top_and_nose_closer() {
    let Some(backend) = backend() else { return };
    let parts = autocbct::detect::parts::Part::ALL;
    let refined: Vec<usize> = autocbct::body::joints::PAPER15
        .iter()
        .enumerate()
        .filter(|(_, n)| parts.iter().any(|p| p.refines().contains(n)))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(refined.len(), 6);
    // The depth branch alone, so the fusion cannot hide a change; the radial set-up (an arm out
    // on its board) and the cluttered room.
    let pooled = |on: bool| {
        let mut card = Scorecard::default();
        for (scenario, seed) in [("lab-radial", 2), ("cluttered", 3)] {
            card.merge(&score_fused_by(
                scenario,
                Some(seed),
                6,
                (Branches::Depth, true),
                &backend,
                None,
                &|o| o.part_crops = on,
            ));
        }
        let (n, err) = refined.iter().fold((0, 0.0), |(n, e), &i| {
            (n + card.joints[i].n, e + card.joints[i].err_sum_px)
        });
        (n, err / n.max(1) as f64, card.total())
    };
    let (n_off, off, all_off) = pooled(false);
    let (n_on, on, all_on) = pooled(true);
    eprintln!(
        "wrists, elbows, head top and nose ({n_on} detections): {off:.2} px without the part crops, {on:.2} px with them; all joints {:.2} / {:.2} px, PCK@0.1 {:.1} / {:.1}",
        all_off.mpjpe_px(),
        all_on.mpjpe_px(),
        all_off.pck10(),
        all_on.pck10()
    );
    assert_eq!(n_on, n_off);
    assert!(n_on > 100);
    assert!(on < off * 0.95, "{on:.2} px against {off:.2} px");
    assert!(all_on.pck10() >= all_off.pck10() - 0.5);
}

#[test]
fn in_clutter_the_reliability_classifier_loses_nothing_to_either_branch_or_the_error_weights() {
    let Some(backend) = backend() else { return };
    let shipped = Fusion::read(&autocbct::detect::fusion::default_path()).unwrap();
    assert!(
        shipped.reliability.is_some(),
        "the shipped fusion has a classifier"
    );
    let plain = Fusion {
        reliability: None,
        ..shipped.clone()
    };
    let pooled = |variant, fusion: Option<&Fusion>| {
        let mut card = Scorecard::default();
        // Seeds the fit never saw (it uses 300 and up).
        for seed in [3, 11, 15] {
            card.merge(&score_fused_by(
                "cluttered",
                Some(seed),
                4,
                variant,
                &backend,
                fusion.cloned(),
                &|_| {},
            ));
        }
        card.total()
    };
    let rgb = pooled((Branches::Rgb, true), None);
    let depth = pooled((Branches::Depth, true), None);
    let by_errors = pooled((Branches::Fused, true), Some(&plain));
    let classified = pooled((Branches::Fused, true), Some(&shipped));
    eprintln!(
        "cluttered seeds 3, 11, 15, PCK@0.1 / @0.15: RGB {:.1}/{:.1}, depth {:.1}/{:.1}, fused by typical errors {:.1}/{:.1}, by the classifier {:.1}/{:.1} (paper 88.9/97.4)",
        rgb.pck10(),
        rgb.pck15(),
        depth.pck10(),
        depth.pck15(),
        by_errors.pck10(),
        by_errors.pck15(),
        classified.pck10(),
        classified.pck15()
    );
    assert!(classified.pck10() >= 88.9 && classified.pck15() >= 97.0);
    // Since the depth branch has its second stage it finds 96 % of these joints alone, so the
    // classifier has little left to add (with the first-stage depth branch it added more than 2
    // points over each branch, and 1 over the typical errors): it must not lose any of it.
    assert!(classified.pck10() >= rgb.pck10().max(depth.pck10()));
    assert!(classified.pck15() >= rgb.pck15().max(depth.pck15()));
    assert!(classified.pck10() >= by_errors.pck10());
}

#[test]
fn joints_outside_the_frustum_are_flagged_invisible() {
    let Some(backend) = backend() else { return };
    let card = score("cluttered", None, 4, (Branches::Fused, true), &backend);
    eprintln!(
        "cluttered: {} of {} joints outside the frustum got v < 0.5",
        card.outside.1, card.outside.0
    );
    assert!(
        card.outside.0 >= 10,
        "the scenario has joints outside a view"
    );
    assert!(card.outside_flagged_pct() >= 95.0);
}

/// A scenario's suite, its patient region and its first frameset.
fn first_frameset(
    scenario: &str,
    seed: u64,
) -> (SimulatedSuite, PatientRegion, autocbct::sensors::FrameSet) {
    let sim = SimulatedSuite::new(Scenario::by_name_or_path(scenario).unwrap(), seed).unwrap();
    let state = sim.initial_state.clone();
    let region =
        PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first).unwrap();
    let (fs, _) = sim.frame(0, &state);
    (sim, region, fs)
}

#[test]
fn a_batch_of_crops_gives_what_the_crops_give_one_by_one_or_split_over_two_sessions() {
    use autocbct::detect::onnx::{self, OnnxDetector};
    use autocbct::detect::twin::TwinDetector;
    use autocbct::detect::{Detector, UprightCrop};
    let Some(backend) = backend() else { return };
    let (sim, region, fs) = first_frameset("lab-radial", 2);
    let (view, cam) = (&fs.views[1], &sim.cameras[1]);
    for sidecar in [
        onnx::default_depth_sidecar(),
        onnx::default_depth_zoom_sidecar(),
        onnx::default_depth_parts_sidecar(),
    ] {
        let mut det = OnnxDetector::load(&backend, &sidecar).unwrap();
        assert!(
            det.max_batch() > 1,
            "{}: a dynamic batch",
            sidecar.display()
        );
        let base = UprightCrop::for_region(cam, &region, det.input_size()).unwrap();
        // Shifted and mirrored crops, one more than a call takes, so the batch is split.
        let crops: Vec<UprightCrop> = (0..det.max_batch() + 1)
            .map(|k| {
                let c = base.shifted(3.0 * k as f64, -2.0 * k as f64);
                if k % 2 == 1 { c.mirror() } else { c }
            })
            .collect();
        let batched = det.detect_many(view, cam, &region, &crops).unwrap();
        assert_eq!(batched.len(), crops.len());
        for (c, b) in crops.iter().zip(&batched) {
            let one = det.detect(view, cam, &region, c).unwrap();
            assert_eq!(one.len(), 15);
            for (x, y) in one.iter().zip(b) {
                assert_eq!(x.uv_px, y.uv_px, "{}", sidecar.display());
                assert_eq!(x.score, y.score);
            }
        }
        // Two sessions, each given half of the crops (on two threads when one is free), give
        // the same again.
        let mut twin = TwinDetector::new(
            Box::new(OnnxDetector::load(&backend, &sidecar).unwrap()),
            Box::new(OnnxDetector::load(&backend, &sidecar).unwrap()),
        );
        let split = twin.detect_many(view, cam, &region, &crops).unwrap();
        assert_eq!(split.len(), crops.len());
        for (s, b) in split.iter().zip(&batched) {
            for (x, y) in s.iter().zip(b) {
                assert_eq!(
                    (x.uv_px, x.score),
                    (y.uv_px, y.score),
                    "{}",
                    sidecar.display()
                );
            }
        }
        // Different crops see different things: the comparison is not of copies.
        let differs = batched[0]
            .iter()
            .zip(&batched[2])
            .any(|(a, b)| a.uv_px.is_finite() && b.uv_px.is_finite() && a.uv_px != b.uv_px);
        assert!(differs, "{}", sidecar.display());
    }
    // The colour model's batch is fixed at one.
    let rgb = OnnxDetector::load(&backend, &shipped()).unwrap();
    assert_eq!(rgb.max_batch(), 1);
}

#[test]
fn fused_the_colour_zoom_runs_only_when_asked_and_alone_it_always_runs() {
    let Some(backend) = backend() else { return };
    let (sim, region, fs) = first_frameset("lab-head", 1);
    let mut det = MultiViewDetector::load_default(&backend, sim.cameras.len()).unwrap();
    let mut run = |branches, colour_zoom_fused| {
        det.options.branches = branches;
        det.options.colour_zoom_fused = colour_zoom_fused;
        det.detect(&fs, &sim.cameras, &region).unwrap()
    };
    for v in run(Branches::Fused, false) {
        assert!(v.zoom.is_none(), "{}: no colour zoom when fused", v.camera);
        assert!(v.depth_zoom.is_some(), "{}: the depth zoom runs", v.camera);
        assert!(
            !v.depth_parts.is_empty(),
            "{}: the part crops run",
            v.camera
        );
    }
    for v in run(Branches::Fused, true) {
        assert!(v.zoom.is_some(), "{}: asked for", v.camera);
    }
    for v in run(Branches::Rgb, false) {
        assert!(v.zoom.is_some(), "{}: colour alone zooms", v.camera);
        assert!(v.depth_zoom.is_none());
    }
}
