//! `autocbct track`: the whole headless patient pipeline on a recording — 2D keypoints,
//! triangulation, temporal consolidation, the body and its targets — written as `track.json`
//! (format in `autocbct::track::output`), with a per-stage latency summary.

use std::io::IsTerminal as _;
use std::path::PathBuf;

use anyhow::{Context as _, bail};

use autocbct::body::Body;
use autocbct::body::estimate::BodyEstimator;
use autocbct::body::regressor::{self, BodyRegressor};
use autocbct::carm::system::{Suite, builtin_table_path};
use autocbct::detect::{MultiViewDetector, PatientRegion};
use autocbct::ml::ort_backend::OrtBackend;
use autocbct::track::output::{
    PositionJson, TrackJson, frame_json, hidden_shares, joint_names, latency_summary,
};
use autocbct::track::position::{PositionCheck, Verdict, position_name};
use autocbct::track::{Tracker, TrackerOptions};

/// `autocbct track`.
#[derive(Debug, clap::Args)]
pub struct TrackArgs {
    /// The recording (MCAP) with calibrated cameras.
    #[arg(long)]
    input: PathBuf,
    /// The cameras' poses from this calibration (`cameras.toml`, as `autocbct calibrate` writes
    /// it) instead of the recording's own.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// The output JSON.
    #[arg(long)]
    out: PathBuf,
    /// The C-arm system whose table the patient lies on (floor, ceiling, a system.toml or a
    /// URDF); the recording's own when it names one.
    #[arg(long)]
    carm: Option<String>,
    /// The patient lies feet first (toward the table's foot end is the head); a recording
    /// that says how its patient lay (a simulated one does) is tracked so without it.
    #[arg(long, conflicts_with = "head_first")]
    feet_first: bool,
    /// The patient lies head first, whatever the recording says.
    #[arg(long)]
    head_first: bool,
    /// A 2D keypoint model's sidecar, used alone (the shipped colour and depth branches, fused,
    /// when absent).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Track at most this many framesets.
    #[arg(long)]
    frames: Option<usize>,
    /// Move the head top onto the crown seen in depth (off: the fitted body's head top, which
    /// is nearer the truth on the simulated suite; for a patient the body model fits poorly).
    #[arg(long)]
    head_on_crown: bool,
}

/// Runs the tracker over a recording.
pub fn run(args: TrackArgs) -> anyhow::Result<()> {
    let mut rec = autocbct::sensors::recording::read(&args.input, 20_000_000)?;
    if let Some(file) = &args.calib {
        let cameras: Vec<_> = autocbct::calib::files::read_cameras(file)?
            .into_iter()
            .map(|c| c.camera)
            .collect();
        rec.use_calibration(&cameras).map_err(|e| {
            anyhow::anyhow!("{} with {}: {e}", args.input.display(), file.display())
        })?;
    }
    if let Some(e) = &rec.report.error {
        eprintln!(
            "warning: {}: the reading stopped early, tracking what was read: {e}",
            args.input.display()
        );
    }
    let cameras: Vec<_> = rec.cameras.iter().filter_map(|c| c.camera()).collect();
    if cameras.len() != rec.cameras.len() || cameras.len() < 2 {
        bail!(
            "{}: {} cameras with intrinsics and pose (of {}); tracking needs at least two calibrated cameras (`autocbct calibrate --out cameras.toml`, then `--calib cameras.toml`)",
            args.input.display(),
            cameras.len(),
            rec.cameras.len()
        );
    }
    if rec.framesets.is_empty() {
        bail!("{}: no complete framesets", args.input.display());
    }
    let sim_meta = rec.metadata.get("autocbct.simulation");
    let carm_arg = args
        .carm
        .clone()
        .or_else(|| sim_meta.and_then(|m| m.get("carm_system").cloned()));
    let Some(carm_arg) = carm_arg else {
        bail!(
            "which table? Give --carm (floor, ceiling, a system.toml or a URDF); the recording does not name its C-arm system"
        );
    };
    let suite = Suite::load(&super::vtr::resolve_carm(&carm_arg)?, &builtin_table_path())?;
    let rt = autocbct::ml::runtime::runtime(&|l| eprintln!("{l}"))?;
    let backend = OrtBackend::new(rt, 1);
    let detector = match &args.model {
        Some(sidecar) => MultiViewDetector::load(&backend, sidecar, cameras.len())?,
        None => MultiViewDetector::load_default(&backend, cameras.len())?,
    };
    let body = Body::shared_default()?;
    let regressor = BodyRegressor::load(&backend, &regressor::default_path())?;
    let estimator = BodyEstimator::new(body, regressor);
    let names: Vec<String> = cameras.iter().map(|c| c.name.clone()).collect();
    let options = TrackerOptions {
        crown: args
            .head_on_crown
            .then(autocbct::track::crown::CrownOptions::default),
        ..TrackerOptions::default()
    };
    let mut tracker = Tracker::new(detector, cameras, estimator, options);
    let head_first = args.head_first || (!args.feet_first && rec.head_first().unwrap_or(true));
    let mut position = PositionCheck::new(head_first);
    let total = args.frames.unwrap_or(usize::MAX).min(rec.framesets.len());
    let terminal = std::io::stderr().is_terminal();
    let mut frames = Vec::with_capacity(total);
    let mut times = Vec::with_capacity(total);
    let mut camera_use = Vec::with_capacity(total);
    let mut no_joints_warned = false;
    for (k, fs) in rec.framesets.iter().take(total).enumerate() {
        let mut state = suite.home();
        match &fs.joints {
            Some(j) => {
                for (name, v) in j {
                    suite.set(&mut state, name, *v);
                }
            }
            None if !no_joints_warned => {
                eprintln!(
                    "warning: frameset {} carries no table joints; the table is assumed at its home pose",
                    fs.index
                );
                no_joints_warned = true;
            }
            None => {}
        }
        let region = PatientRegion::for_suite(&suite, &state, head_first)
            .context("the table model has no patient surface")?;
        let mut f = tracker
            .step(fs, &region)
            .with_context(|| format!("frameset {}", fs.index))?;
        // The check's time is the keypoints' (as in the console).
        let t = std::time::Instant::now();
        position
            .run(&mut tracker, fs, &region)
            .with_context(|| format!("frameset {}: the patient position's check", fs.index))?;
        f.times.detect_ms += t.elapsed().as_secs_f64() * 1e3;
        times.push(f.times);
        camera_use.push(f.camera_use.clone());
        frames.push(frame_json(&f, &names));
        if terminal {
            let done = (k + 1) * 30 / total;
            eprint!(
                "\r[{}{}] {}/{} framesets, {:.0} ms ",
                "#".repeat(done),
                " ".repeat(30 - done),
                k + 1,
                total,
                f.times.detect_ms
                    + f.times.triangulate_ms
                    + f.times.temporal_ms
                    + f.times.body_ms
                    + f.times.depth_refine_ms
            );
        } else if (k + 1) % 25 == 0 || k + 1 == total {
            eprintln!("{}/{} framesets", k + 1, total);
        }
    }
    if terminal {
        eprintln!();
    }
    let latency = latency_summary(&times);
    let with_body = frames.iter().filter(|f| f.body_error.is_none()).count();
    let out = TrackJson {
        source: args.input.display().to_string(),
        joints: joint_names(),
        frames,
        latency_ms: latency.clone(),
        camera_exclusion: tracker
            .exclusion_rates()
            .into_iter()
            .map(|(n, r, _)| (n, r))
            .collect(),
        camera_hidden: hidden_shares(&names, camera_use.iter().map(Vec::as_slice)),
        cameras: names,
        detection_noise_px: tracker.noise_px(),
        patient_position: Some(PositionJson::of(&position)),
    };
    let text = serde_json::to_string(&out)?;
    autocbct::util::write_atomically(&args.out, |w| std::io::Write::write_all(w, text.as_bytes()))
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "tracked {} framesets ({} with a body) into {}",
        out.frames.len(),
        with_body,
        args.out.display()
    );
    println!("stage          median ms   p95 ms");
    for (stage, l) in &latency {
        println!("{stage:<14} {:>9.2} {:>8.2}", l.median, l.p95);
    }
    super::print_detection_noise(out.detection_noise_px);
    if position.verdict() == Verdict::Contradicted {
        eprintln!(
            "warning: tracked {}: {} (track it {})",
            position_name(head_first),
            position.contradiction(),
            if head_first {
                "with --feet-first"
            } else {
                "with --head-first"
            }
        );
    }
    Ok(())
}
