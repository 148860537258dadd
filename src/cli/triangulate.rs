//! `autocbct triangulate`: 3D joints from 2D detections and an anipose/Pose2Sim calibration.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use autocbct::calib::files::read_anipose;
use autocbct::triangulate::detections::{Detections, JointOut, TriangulationOut};
use autocbct::triangulate::{Observation, Triangulator, TriangulatorOptions};
use nalgebra::Point2;

/// Options of `triangulate`.
#[derive(Debug, clap::Args)]
pub struct TriangulateArgs {
    /// The anipose/Pose2Sim calibration.toml.
    #[arg(long)]
    calib: PathBuf,
    /// The detections JSON.
    #[arg(long)]
    keypoints: PathBuf,
    /// The output JSON.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the triangulation.
pub fn run(args: TriangulateArgs) -> anyhow::Result<()> {
    let cams = read_anipose(&args.calib)?;
    let det = Detections::read(&args.keypoints)?;
    // Each camera once: the same camera twice would count its views as independent.
    for (i, name) in det.cameras.iter().enumerate() {
        if det.cameras[..i].contains(name) {
            bail!(
                "{}: camera '{name}' is named twice in \"cameras\" (at {} and {i})",
                args.keypoints.display(),
                det.cameras[..i].iter().position(|n| n == name).unwrap_or(0)
            );
        }
    }
    // Every camera named in the detections must be in the calibration.
    let mut order = Vec::new();
    for (i, name) in det.cameras.iter().enumerate() {
        match cams.iter().find(|c| &c.name == name) {
            Some(c) => order.push(c.clone()),
            None => {
                let frame = det
                    .frames
                    .iter()
                    .position(|f| f.get(i).is_some_and(|c| c.iter().any(Option::is_some)));
                bail!(
                    "{}: camera '{name}' (first detections in frame {}) is not in the calibration {} (it has: {})",
                    args.keypoints.display(),
                    frame.map_or("none".into(), |f| f.to_string()),
                    args.calib.display(),
                    cams.iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
    }
    let mut t = Triangulator::new(order, TriangulatorOptions::default());
    let mut frames = Vec::with_capacity(det.frames.len());
    for frame in &det.frames {
        let mut joints = Vec::with_capacity(det.joints.len());
        for j in 0..det.joints.len() {
            let obs: Vec<Option<Observation>> = frame
                .iter()
                .map(|cam| {
                    cam[j].map(|[u, v, c]| Observation {
                        uv: Point2::new(u, v),
                        confidence: c,
                        visibility: 1.0,
                    })
                })
                .collect();
            joints.push(match t.triangulate(&obs) {
                Some(x) => JointOut {
                    xyz: Some([x.point.x, x.point.y, x.point.z]),
                    reprojection_px: Some(x.reprojection_px),
                    cameras: x.cameras.iter().map(|&c| det.cameras[c].clone()).collect(),
                },
                None => JointOut {
                    xyz: None,
                    reprojection_px: None,
                    cameras: Vec::new(),
                },
            });
        }
        frames.push(joints);
    }
    let exclusion: Vec<(String, f64)> = t
        .exclusion_rates()
        .into_iter()
        .map(|(n, r, _)| (n, r))
        .collect();
    for (n, r) in &exclusion {
        println!("camera {n} was excluded {:.1} % of the time", r * 100.0);
    }
    super::print_detection_noise(t.noise_px());
    let out = TriangulationOut {
        joints: det.joints.clone(),
        frames,
        camera_exclusion: exclusion,
        detection_noise_px: t.noise_px(),
    };
    let text = serde_json::to_string_pretty(&out)?;
    autocbct::util::write_atomically(&args.out, |w| std::io::Write::write_all(w, text.as_bytes()))
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "wrote {} frames of {} joints to {}",
        out.frames.len(),
        out.joints.len(),
        args.out.display()
    );
    Ok(())
}
