//! `autocbct calibrate`: camera extrinsics from the markers seen in a recording.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use autocbct::calib::detect::detect;
use autocbct::calib::files::{self, CalibratedCamera};
use autocbct::calib::rig::{
    MAX_ISOCENTER_SIGMA_M, calibrate_camera, marker_corners_room, moved, read_markers,
};
use autocbct::carm::system::{System, builtin_table_path};
use autocbct::geometry::camera::Camera;
use autocbct::sensors::recording;

/// Options of `calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The recording (MCAP) with the cameras' images and calibration messages.
    #[arg(long)]
    input: PathBuf,
    /// The marker positions (TOML); the shipped default set when absent.
    #[arg(long)]
    markers: Option<PathBuf>,
    /// Where to write the calibration (cameras.toml).
    #[arg(long)]
    out: PathBuf,
    /// Also write an anipose/Pose2Sim calibration.toml here.
    #[arg(long)]
    anipose: Option<PathBuf>,
    /// A previous calibration to compare with (flags cameras that moved); the recording's own
    /// transforms are used when absent.
    #[arg(long)]
    previous: Option<PathBuf>,
    /// How many framesets to use.
    #[arg(long, default_value_t = 5)]
    frames: usize,
    /// The table's system file (for table-top markers).
    #[arg(long)]
    table: Option<PathBuf>,
}

/// Runs the calibration.
pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let rec = recording::read(&args.input, 20_000_000)?;
    if let Some(e) = &rec.report.error {
        eprintln!("warning: {e}");
    }
    if rec.framesets.is_empty() {
        bail!(
            "{}: no complete framesets to calibrate from",
            args.input.display()
        );
    }
    let markers_path = args
        .markers
        .clone()
        .unwrap_or_else(|| autocbct::doctor::assets_dir().join("markers/default.toml"));
    let markers = read_markers(&markers_path)?;
    let table = System::load(&args.table.clone().unwrap_or_else(builtin_table_path))
        .context("loading the table model")?;
    // Table-top markers follow the table: place them with the recorded joint states.
    let mut q = table.home.clone();
    if let Some(j) = &rec.framesets[0].joints {
        for (slot, name) in table.robot.joint_names().iter().enumerate() {
            if let Some(v) = j.get(*name) {
                q[slot] = *v;
            }
        }
    } else {
        eprintln!(
            "warning: the recording has no joint states; table-top markers assume the table at home"
        );
    }
    let mut poses = Vec::new();
    table.robot.forward(&q, &mut poses);
    let (link, z) = table
        .patient_surface
        .context("the table model has no patient surface")?;
    let surface = poses[link] * nalgebra::Isometry3::translation(0.0, 0.0, z);
    let corners = marker_corners_room(&markers, &surface);
    let previous: Vec<Camera> = match &args.previous {
        Some(p) => files::read_cameras(p)?
            .into_iter()
            .map(|c| c.camera)
            .collect(),
        None => rec.cameras.iter().filter_map(|c| c.camera()).collect(),
    };
    let used: Vec<_> = rec.framesets.iter().take(args.frames).collect();
    let mut out = Vec::new();
    let mut failures = Vec::new();
    println!(
        "{:<16} {:>7} {:>11} {:>9} {:>12}  vs previous",
        "camera", "markers", "corners", "RMS (px)", "± iso (mm)"
    );
    for (ci, cam) in rec.cameras.iter().enumerate() {
        let Some(k) = &cam.intrinsics else {
            failures.push(format!(
                "camera {}: no calibration (camera_info) messages",
                cam.name
            ));
            continue;
        };
        let dets: Vec<_> = used
            .iter()
            .filter_map(|f| f.views.get(ci))
            .map(|v| detect(&v.rgb))
            .collect();
        match calibrate_camera(&cam.name, k, &dets, &corners) {
            Ok(fit) => {
                let sigma_m = fit.uncertainty.map_or(f64::INFINITY, |u| u.at_isocenter_m);
                let uncertain = sigma_m > MAX_ISOCENTER_SIGMA_M;
                let note = match previous.iter().find(|p| p.name == cam.name) {
                    // A pose the markers do not pin down says nothing about whether the camera
                    // moved.
                    _ if uncertain => "UNCERTAIN".into(),
                    Some(p) => {
                        let (dt, dr) = moved(&p.room_from_cam, &fit.camera.room_from_cam);
                        let flag = if dt > 0.01 || dr > 0.5 {
                            "MOVED"
                        } else {
                            "unchanged"
                        };
                        format!("{flag}: {:.1} mm, {:.2}°", dt * 1e3, dr)
                    }
                    None => "no previous calibration".into(),
                };
                println!(
                    "{:<16} {:>7} {:>5}/{:<5} {:>9.2} {:>12.1}  {note}",
                    cam.name,
                    fit.markers,
                    fit.corners.0,
                    fit.corners.1,
                    fit.rms_px,
                    sigma_m * 1e3
                );
                if uncertain {
                    // Nothing is lost: the file keeps the pose it had, where there was one.
                    let kept = previous.iter().find(|p| p.name == cam.name);
                    failures.push(format!(
                        "camera {}: its {} marker(s) leave where it sees the isocenter \
                         uncertain to ±{:.0} mm (at most ±{:.0} mm is trusted): put more markers \
                         in its view, or larger ones; {}",
                        cam.name,
                        fit.markers,
                        sigma_m * 1e3,
                        MAX_ISOCENTER_SIGMA_M * 1e3,
                        if kept.is_some() {
                            "its previous pose is written instead"
                        } else {
                            "it is left out"
                        }
                    ));
                    if let Some(p) = kept {
                        out.push(CalibratedCamera {
                            camera: Camera {
                                intrinsics: *k,
                                ..p.clone()
                            },
                            rms_px: None,
                        });
                    }
                    continue;
                }
                out.push(CalibratedCamera {
                    camera: fit.camera,
                    rms_px: Some(fit.rms_px),
                });
            }
            Err(e) => failures.push(e.to_string()),
        }
    }
    if !out.is_empty() {
        files::write_cameras(&args.out, &out)?;
        println!("wrote {}", args.out.display());
        if let Some(a) = &args.anipose {
            let rms = out.iter().filter_map(|c| c.rms_px).fold(0.0, f64::max);
            files::write_anipose(
                a,
                &out.iter().map(|c| c.camera.clone()).collect::<Vec<_>>(),
                rms,
            )?;
            println!("wrote {}", a.display());
        }
    }
    if !failures.is_empty() {
        bail!(
            "{} could not be calibrated:\n  {}",
            autocbct::util::count(failures.len(), "camera"),
            failures.join("\n  ")
        );
    }
    Ok(())
}
