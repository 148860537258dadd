//! `autocbct dev fusion-calibrate`: fits the fusion of the colour and depth branches on seeds of
//! the simulated suite that no evaluation uses (300 and up; the evaluations use the scenarios'
//! own seeds and 1000 and up).
//!
//! It runs both branches unfused on every view, then
//! 1. measures each branch's typical pixel error per joint (the averaging weights);
//! 2. fits the reliability classifier on every joint both branches found, labelled by which one
//!    lies nearer the truth and weighted by the pixel error a wrong choice costs (capped at 50);
//! 3. picks the gate beyond which the classifier decides instead of the typical errors
//!    averaging, and whether it then takes one branch or blends them by its probability: the
//!    choice that puts the most joints within 0.1 torso on these seeds (then within 0.15).

use anyhow::Context;

use autocbct::detect::fusion::{Fusion, ViewContext};
use autocbct::detect::reliability::{N_FEATURES, Pair, Reliability};
use autocbct::detect::score::{Scorecard, torso_px};
use autocbct::detect::{Branches, MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::sim::{Scenario, SimulatedSuite};

/// The scenarios fitted on.
const SCENARIOS: [&str; 5] = [
    "lab-head",
    "lab-radial",
    "draped",
    "cluttered",
    "staff-walkthrough",
];

/// One joint both branches found, with its truth.
struct Row {
    pair: Pair,
    rgb_err_px: f64,
    depth_err_px: f64,
    torso_px: f64,
    truth_px: glam::DVec2,
}

/// Runs `autocbct dev fusion-calibrate`.
pub fn fusion_calibrate(seeds: u64, frames: u64, out: &std::path::Path) -> anyhow::Result<()> {
    let rt = autocbct::ml::runtime::runtime(&|l| eprintln!("{l}"))?;
    let backend = OrtBackend::new(rt, 1);
    // The depth branch as it runs: with its second stage, when it ships.
    let mut det =
        MultiViewDetector::load(&backend, &autocbct::detect::onnx::default_rgb_sidecar(), 3)?
            .with_depth(
                &backend,
                &autocbct::detect::onnx::default_depth_sidecar(),
                None,
            )?
            .with_shipped_depth_zoom(&backend)?;
    let (mut rgb, mut dep) = (Scorecard::default(), Scorecard::default());
    let mut rows = Vec::new();
    for name in SCENARIOS {
        for seed in 300..300 + seeds {
            let sim = SimulatedSuite::new(Scenario::by_name_or_path(name)?, seed)?;
            let state = sim.initial_state.clone();
            let region =
                PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first)
                    .context("the scenario's table has no patient surface")?;
            for k in 0..frames {
                let (fs, truth) = sim.frame(k * 7, &state);
                det.options.branches = Branches::Rgb;
                det.options.second_stage = true;
                let by_rgb = det.detect(&fs, &sim.cameras, &region)?;
                det.options.branches = Branches::Depth;
                let by_depth = det.detect(&fs, &sim.cameras, &region)?;
                for ((r, d), tv) in by_rgb.iter().zip(&by_depth).zip(&truth.views) {
                    rgb.add(&r.joints, &tv.paper15);
                    dep.add(&d.joints, &tv.paper15);
                    let (Some(torso), Some(crop)) = (torso_px(&tv.paper15), r.crop.as_ref()) else {
                        continue;
                    };
                    let cam = sim.cameras.iter().find(|c| c.name == r.camera);
                    let view = fs.views.iter().find(|v| v.camera == r.camera);
                    let (Some(cam), Some(view)) = (cam, view) else {
                        continue;
                    };
                    let context = ViewContext::new(cam, &view.depth, &region, crop);
                    for (j, t) in tv.paper15.iter().enumerate() {
                        let (kr, kd) = (&r.joints[j], &d.joints[j]);
                        let (pr, pd) = (kr.uv_px.into(), kd.uv_px.into());
                        if !(t.in_frustum
                            && glam::DVec2::is_finite(pr)
                            && glam::DVec2::is_finite(pd))
                        {
                            continue;
                        }
                        let truth_px = glam::DVec2::from(t.uv);
                        rows.push(Row {
                            pair: Fusion::pair(j, (pr, kr.rho), (pd, kd.rho), kr.refined, &context),
                            rgb_err_px: (pr - truth_px).length(),
                            depth_err_px: (pd - truth_px).length(),
                            torso_px: torso,
                            truth_px,
                        });
                    }
                }
            }
            eprint!("\r{name} seed {seed} ({} pairs) ", rows.len());
        }
    }
    eprintln!();
    anyhow::ensure!(
        rows.len() > 10 * N_FEATURES,
        "only {} joint pairs to fit the reliability classifier on",
        rows.len()
    );
    let err =
        |c: &Scorecard| -> Vec<f64> { c.joints.iter().map(|j| j.mpjpe_px().max(0.5)).collect() };
    let mut f = Fusion {
        rgb_err_px: err(&rgb),
        depth_err_px: err(&dep),
        gate: 3.0,
        provenance: String::new(),
        reliability: None,
    };
    let samples: Vec<([f64; N_FEATURES], bool, f64)> = rows
        .iter()
        .map(|r| {
            let cost = (r.rgb_err_px - r.depth_err_px).abs().min(50.0);
            (r.pair.features(), r.rgb_err_px < r.depth_err_px, cost)
        })
        .collect();
    let mut rel = Reliability::fit(&samples, 1.0);
    // The gate: the most joints within 0.1 torso (then within 0.15) on these seeds.
    let tally = |pick: &dyn Fn(&Row) -> f64| {
        rows.iter().fold((0usize, 0usize), |(a, b), r| {
            let e = pick(r);
            (
                a + usize::from(e < 0.1 * r.torso_px),
                b + usize::from(e < 0.15 * r.torso_px),
            )
        })
    };
    let averaged = |r: &Row| {
        let p = &r.pair;
        (f.average(p.joint, p.rgb, p.depth, 0.5).uv_px - r.truth_px).length()
    };
    let mut best = ((f64::INFINITY, false), (0, 0));
    for soft in [false, true] {
        for gate in [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0] {
            let score = tally(&|r: &Row| {
                let p = &r.pair;
                let apart = (p.rgb.0 - p.depth.0).length() / f.combined_err_px(p.joint);
                let p_rgb = rel.p_rgb(&p.features());
                if apart <= gate {
                    averaged(r)
                } else if soft {
                    (f.average(p.joint, p.rgb, p.depth, p_rgb).uv_px - r.truth_px).length()
                } else if p_rgb >= 0.5 {
                    r.rgb_err_px
                } else {
                    r.depth_err_px
                }
            });
            eprintln!(
                "gate {gate}{}: {:.1} % / {:.1} % within 0.1 / 0.15 torso",
                if soft { " soft" } else { "" },
                100.0 * score.0 as f64 / rows.len() as f64,
                100.0 * score.1 as f64 / rows.len() as f64
            );
            if score > best.1 || best.0.0.is_infinite() {
                best = ((gate, soft), score);
            }
        }
    }
    (rel.pick_gate, rel.soft) = best.0;
    let pct = |n: usize| 100.0 * n as f64 / rows.len() as f64;
    let (r10, _) = tally(&|r| r.rgb_err_px);
    let (d10, _) = tally(&|r| r.depth_err_px);
    let (o10, _) = tally(&|r| r.rgb_err_px.min(r.depth_err_px));
    println!(
        "{} pairs: the classifier picks the nearer branch in {:.1} % (cost-weighted); gate {} combined typical errors{}",
        rows.len(),
        rel.train_accuracy_pct,
        rel.pick_gate,
        if rel.soft {
            ", blending by probability"
        } else {
            ", picking"
        }
    );
    println!(
        "within 0.1 torso on these seeds: colour {:.1} %, depth {:.1} %, fused {:.1} %, always the nearer {:.1} %",
        pct(r10),
        pct(d10),
        pct(best.1.0),
        pct(o10)
    );
    f.provenance = format!(
        "autocbct dev fusion-calibrate --seeds {seeds} --frames {frames}: typical (mean) pixel error per joint of the colour branch (with its second stage) and the depth branch, and the reliability classifier fitted on {} joint pairs (cost-weighted accuracy {:.1} %), scenarios {} with seeds 300..{}, every 7th frame",
        rows.len(),
        rel.train_accuracy_pct,
        SCENARIOS.join(", "),
        300 + seeds
    );
    f.reliability = Some(rel);
    let text = serde_json::to_string_pretty(&f)?;
    autocbct::util::write_atomically(out, |w| std::io::Write::write_all(w, text.as_bytes()))
        .with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}
