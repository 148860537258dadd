//! The perception worker's watch on the calibration: every [`CHECK_EVERY`] framesets, and on
//! every frameset while the C-arm or the table moves (so that the move watch does not rely on a
//! camera knocked on the way), it checks each camera against the calibration markers it sees
//! ([`crate::calib::watch`]), and a camera
//! that has moved is left out of the room cloud and the patient model until it is recalibrated.
//! The status bar and the camera tiles say so.

use std::sync::Arc;

use rayon::prelude::*;

use crate::calib::watch::{CameraCheck, Verdict, WatchOptions, check_camera, marker_corners};
use crate::geometry::camera::Camera;
use crate::sensors::FrameSet;
use crate::sim::markers::Marker;

/// Framesets between two checks (about two seconds at 15 framesets/s).
pub const CHECK_EVERY: u64 = 30;

/// The markers, the last checks and when they ran.
#[derive(Debug, Default)]
pub struct CameraWatch {
    markers: Vec<Marker>,
    options: WatchOptions,
    checks: Arc<Vec<CameraCheck>>,
    checked_at: Option<u64>,
}

impl CameraWatch {
    /// A watch on these markers (none: nothing is ever checked, and the tiles say so).
    pub fn new(markers: Vec<Marker>) -> Self {
        Self {
            markers,
            ..Self::default()
        }
    }

    /// The markers checked against.
    pub fn markers(&self) -> &[Marker] {
        &self.markers
    }

    /// Checks again at the next frameset (after a scene change).
    pub fn recheck(&mut self) {
        self.checked_at = None;
    }

    /// Checks the cameras when a check is due; the table top's pose places the table-top
    /// markers (`None`: room markers only).
    pub fn update(
        &mut self,
        frameset: &FrameSet,
        calibration: &[Camera],
        room_from_table_top: Option<&nalgebra::Isometry3<f64>>,
    ) {
        let due = self
            .checked_at
            .is_none_or(|at| frameset.index >= at + CHECK_EVERY || frameset.index < at);
        if !due || self.markers.is_empty() {
            return;
        }
        let corners = marker_corners(&self.markers, room_from_table_top);
        let checks = frameset
            .views
            .par_iter()
            .filter_map(|v| {
                let cam = calibration.iter().find(|c| c.name == v.camera)?;
                Some(check_camera(cam, &v.rgb, &corners, &self.options))
            })
            .collect();
        self.checks = Arc::new(checks);
        self.checked_at = Some(frameset.index);
    }

    /// The last checks.
    pub fn checks(&self) -> Arc<Vec<CameraCheck>> {
        self.checks.clone()
    }

    /// True when the last check found this camera moved.
    pub fn has_moved(&self, camera: &str) -> bool {
        self.checks
            .iter()
            .any(|c| c.camera == camera && c.verdict == Verdict::Moved)
    }

    /// The frameset without the views of cameras that moved.
    pub fn trusted(&self, frameset: &FrameSet) -> FrameSet {
        let mut fs = frameset.clone();
        fs.views.retain(|v| !self.has_moved(&v.camera));
        fs
    }
}
