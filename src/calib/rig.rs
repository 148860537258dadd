//! Calibrating the cameras of the suite from the markers: every detection of a marker whose room
//! position is known (room markers, and table-top markers placed through the table's kinematics)
//! gives four 2D–3D correspondences; each camera's pose follows by robust PnP.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point2, Point3};

use super::detect::Detection;
use super::pnp::{self, PoseUncertainty};
use crate::geometry::camera::{Camera, Intrinsics};
use crate::sim::markers::{Marker, MarkerMount};

/// What can go wrong calibrating.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// Too few known markers were seen.
    #[error(
        "camera {camera}: only {found} known marker corners seen (need at least {needed}); check that the markers are visible and well lit"
    )]
    TooFew {
        /// The camera.
        camera: String,
        /// Corners found.
        found: usize,
        /// Corners needed.
        needed: usize,
    },
    /// PnP failed.
    #[error("camera {camera}: no consistent pose from {corners} marker corners")]
    NoPose {
        /// The camera.
        camera: String,
        /// Corners used.
        corners: usize,
    },
    /// The marker file is broken.
    #[error("marker file {path}: {reason}")]
    MarkerFile {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// The markers in a TOML file (`[[marker]]` tables with the fields of [`Marker`]).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct MarkerFile {
    marker: Vec<Marker>,
}

/// Reads a marker file.
pub fn read_markers(path: &Path) -> Result<Vec<Marker>, CalibError> {
    let bad = |reason: String| CalibError::MarkerFile {
        path: path.display().to_string(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let f: MarkerFile = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    Ok(f.marker)
}

/// Writes a marker file.
pub fn write_markers(path: &Path, markers: &[Marker]) -> std::io::Result<()> {
    let text = toml::to_string(&MarkerFile {
        marker: markers.to_vec(),
    })
    .map_err(std::io::Error::other)?;
    let text = format!(
        "# Calibration markers: id, mount (room or table_top), centre, normal, up (unit vectors), size (m).\n{text}"
    );
    crate::util::write_atomically(path, |w| std::io::Write::write_all(w, text.as_bytes()))
}

/// The room positions of every marker's corners, with the table top at `room_from_table_top`.
pub fn marker_corners_room(
    markers: &[Marker],
    room_from_table_top: &Isometry3<f64>,
) -> BTreeMap<u32, [Point3<f64>; 4]> {
    markers
        .iter()
        .map(|m| {
            let c = m.corners().map(|c| {
                let p = Point3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z));
                match m.mount {
                    MarkerMount::Room => p,
                    MarkerMount::TableTop => room_from_table_top * p,
                }
            });
            (m.id, c)
        })
        .collect()
}

/// A camera's calibration result.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFit {
    /// The calibrated camera.
    pub camera: Camera,
    /// Reprojection RMS over the inlier corners, pixels.
    pub rms_px: f64,
    /// Distinct markers used.
    pub markers: usize,
    /// Corners used (inliers) and offered.
    pub corners: (usize, usize),
    /// How well the markers pin the pose down (`None`: they do not), each inlier corner taken
    /// once (the frames of a still camera repeat one measurement) at the larger of the RMS and
    /// [`MIN_CORNER_SIGMA_PX`] per axis.
    pub uncertainty: Option<PoseUncertainty>,
}

/// The least corner noise the uncertainty assumes, pixels per axis: a fit to a few markers can
/// have a smaller RMS than the detector's real error.
pub const MIN_CORNER_SIGMA_PX: f64 = 0.5;

/// A pose that places what it sees at the isocenter less certainly than this (one standard
/// deviation, metres; [`PoseUncertainty::at_isocenter_m`]) is not to be trusted: its camera
/// needs more markers in view, or larger ones. The test run keeps a 2 cm margin. On the
/// simulated suite three markers in view gave 8–10 mm, four or more 3–4 mm, two 42–65 mm.
pub const MAX_ISOCENTER_SIGMA_M: f64 = 0.015;

/// Calibrates one camera from its detections over several frames.
pub fn calibrate_camera(
    name: &str,
    intrinsics: &Intrinsics,
    detections: &[Vec<Detection>],
    corners_room: &BTreeMap<u32, [Point3<f64>; 4]>,
) -> Result<CameraFit, CalibError> {
    let mut world = Vec::new();
    let mut image = Vec::new();
    let mut ids = std::collections::BTreeSet::new();
    for frame in detections {
        for d in frame {
            let Some(c3) = corners_room.get(&d.id) else {
                continue;
            };
            ids.insert(d.id);
            world.extend_from_slice(c3);
            image.extend_from_slice(&d.corners);
        }
    }
    if world.len() < 12 {
        return Err(CalibError::TooFew {
            camera: name.to_owned(),
            found: world.len(),
            needed: 12,
        });
    }
    let r = pnp::solve(intrinsics, &world, &image, 4.0, 7).ok_or(CalibError::NoPose {
        camera: name.to_owned(),
        corners: world.len(),
    })?;
    let inliers = r.inliers.iter().filter(|b| **b).count();
    // Each inlier corner once, at the mean of its detections.
    let mut unique: Vec<(Point3<f64>, Point2<f64>, f64)> = Vec::new();
    for ((w, q), _) in world
        .iter()
        .zip(&image)
        .zip(&r.inliers)
        .filter(|(_, i)| **i)
    {
        match unique.iter_mut().find(|(u, _, _)| u == w) {
            Some((_, sum, n)) => {
                *sum += q.coords;
                *n += 1.0;
            }
            None => unique.push((*w, *q, 1.0)),
        }
    }
    let (uw, ui): (Vec<Point3<f64>>, Vec<Point2<f64>>) =
        unique.iter().map(|(w, q, n)| (*w, q / *n)).unzip();
    let uncertainty = pnp::pose_uncertainty(
        intrinsics,
        &r.cam_from_room,
        &uw,
        &ui,
        r.rms_px.max(MIN_CORNER_SIGMA_PX),
    );
    Ok(CameraFit {
        camera: Camera {
            name: name.to_owned(),
            intrinsics: *intrinsics,
            room_from_cam: r.cam_from_room.inverse(),
        },
        rms_px: r.rms_px,
        markers: ids.len(),
        corners: (inliers, world.len()),
        uncertainty,
    })
}

/// How far a camera has moved from a previous calibration: (translation, rotation in degrees).
pub fn moved(previous: &Isometry3<f64>, now: &Isometry3<f64>) -> (f64, f64) {
    let dt = (previous.translation.vector - now.translation.vector).norm();
    let dr = previous.rotation.angle_to(&now.rotation).to_degrees();
    (dt, dr)
}

/// Turns ground-truth marker corners into detections (for tests and the noise-free bound).
pub fn detections_from_truth(markers: &[crate::sim::truth::MarkerTruth]) -> Vec<Detection> {
    markers
        .iter()
        .filter(|m| m.visible)
        .map(|m| Detection {
            id: m.id,
            corners: m.corners.map(|c| Point2::new(c[0], c[1])),
            corrected_bits: 0,
        })
        .collect()
}
