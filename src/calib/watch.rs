//! Has a camera moved since it was calibrated? The room's fixed markers tell.
//!
//! A camera knocked by a trolley keeps streaming, and everything built on its view (the room
//! cloud the collision checks use, the patient's triangulation) goes quietly wrong. So the live
//! pipeline detects the room-mounted calibration markers in each colour view now and then, and
//! projects their known corners with the calibration: where the detections sit more than a few
//! pixels from the projections, the camera is no longer where its calibration says. Table-top
//! markers count when the table's pose at the frameset is known, and are left out when it is
//! not. A camera that sees too few markers is reported as not checked, never as fine.

use std::collections::BTreeMap;

use nalgebra::Point3;

use super::detect::detect;
use crate::geometry::camera::Camera;
use crate::sensors::RgbImage;

/// When a camera counts as moved.
#[derive(Clone, Debug, PartialEq)]
pub struct WatchOptions {
    /// The median corner offset above which the camera has moved, pixels.
    pub moved_px: f64,
    /// Markers a check needs.
    pub min_markers: usize,
}

impl Default for WatchOptions {
    fn default() -> Self {
        Self {
            moved_px: 4.0,
            min_markers: 2,
        }
    }
}

/// What one check found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// The markers are where the calibration puts them.
    Holds,
    /// They are not: the camera has moved (or its calibration is wrong).
    Moved,
    /// Too few markers seen to tell.
    NotChecked,
}

/// One camera's check.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCheck {
    /// The camera.
    pub camera: String,
    /// Markers found in its view (of those in `corners_room`).
    pub markers: usize,
    /// The median distance of their corners from the calibration's projection, pixels (NaN
    /// when none was found).
    pub median_px: f64,
    /// The verdict.
    pub verdict: Verdict,
}

impl CameraCheck {
    /// A line for the status bar.
    pub fn message(&self) -> String {
        match self.verdict {
            Verdict::Holds => format!(
                "{}: calibration holds ({} markers, {:.1} px)",
                self.camera, self.markers, self.median_px
            ),
            Verdict::Moved => format!(
                "{} has moved since calibration (markers {:.1} px off): its view is left out; \
                 recalibrate",
                self.camera, self.median_px
            ),
            Verdict::NotChecked => format!(
                "{}: calibration not checked ({} markers in view)",
                self.camera, self.markers
            ),
        }
    }
}

/// Checks one camera's calibration against the room markers seen in its colour image.
/// `corners_room` holds the markers' corners in the room frame, by id ([`marker_corners`]).
pub fn check_camera(
    camera: &Camera,
    rgb: &RgbImage,
    corners_room: &BTreeMap<u32, [Point3<f64>; 4]>,
    opt: &WatchOptions,
) -> CameraCheck {
    let mut offsets = Vec::new();
    let mut markers = 0;
    for d in detect(rgb) {
        let Some(corners) = corners_room.get(&d.id) else {
            continue;
        };
        let projected: Option<Vec<_>> = corners.iter().map(|c| camera.project(c)).collect();
        let Some(projected) = projected else {
            continue;
        };
        markers += 1;
        for ((px, _), seen) in projected.iter().zip(&d.corners) {
            offsets.push((px - seen).norm());
        }
    }
    offsets.sort_by(f64::total_cmp);
    let median_px = offsets.get(offsets.len() / 2).copied().unwrap_or(f64::NAN);
    let verdict = if markers < opt.min_markers {
        Verdict::NotChecked
    } else if median_px > opt.moved_px {
        Verdict::Moved
    } else {
        Verdict::Holds
    };
    CameraCheck {
        camera: camera.name.clone(),
        markers,
        median_px,
        verdict,
    }
}

/// The markers' corners in the room frame: the table-top ones placed with the table top's pose
/// when it is known (the joints the frameset was captured at), left out when it is not.
pub fn marker_corners(
    markers: &[crate::sim::markers::Marker],
    room_from_table_top: Option<&nalgebra::Isometry3<f64>>,
) -> BTreeMap<u32, [Point3<f64>; 4]> {
    let usable: Vec<_> = markers
        .iter()
        .filter(|m| {
            m.mount == crate::sim::markers::MarkerMount::Room || room_from_table_top.is_some()
        })
        .cloned()
        .collect();
    let table = room_from_table_top
        .copied()
        .unwrap_or_else(nalgebra::Isometry3::identity);
    super::rig::marker_corners_room(&usable, &table)
}
