//! Recalibrating a camera from the console. When the calibration watch finds a camera moved
//! (its tile framed in red, its view left out of the room cloud and the patient model), the
//! service engineer need not stop the session and run `autocbct calibrate` on a recording: the
//! tile's **Recalibrate** button fits the camera's pose again to the markers it sees now, over
//! [`FRAMESETS`] framesets, as that command does. The new pose replaces the old one in the room
//! cloud and the patient model (whose history starts afresh, since its triangulation changed),
//! and the watch checks the camera again.
//!
//! The fit is held to the command's standard: a pose the markers do not pin down (one standard
//! deviation at the isocenter over [`MAX_ISOCENTER_SIGMA_M`]) is refused, naming the camera and
//! what to do, and the camera stays left out. So is a room without known markers, and a camera
//! that sends no view.
//!
//! File → **Save calibration…** writes the poses in use (a recalibrated camera's new one) as
//! `cameras.toml`, the file `autocbct calibrate` writes; until then a new pose lives only in
//! the console.

use std::collections::BTreeMap;

use nalgebra::Point3;

use crate::calib::detect::{Detection, detect};
use crate::calib::rig::{MAX_ISOCENTER_SIGMA_M, calibrate_camera, moved};
use crate::geometry::camera::Camera;
use crate::sensors::FrameSet;

use super::status::Severity;

/// Framesets whose detections one recalibration fits.
pub const FRAMESETS: usize = 3;

/// A recalibration under way: the camera and the markers found in its views so far.
#[derive(Debug)]
pub struct Recalibrating {
    /// The camera recalibrated.
    pub camera: String,
    detections: Vec<Vec<Detection>>,
}

/// What a recalibration found.
#[derive(Clone, Debug, PartialEq)]
pub struct Recalibrated {
    /// The camera's new calibration (its intrinsics kept).
    pub camera: Camera,
    /// Markers the fit used.
    pub markers: usize,
    /// Reprojection RMS, pixels.
    pub rms_px: f64,
    /// One standard deviation of where it places the isocenter, metres.
    pub at_isocenter_m: f64,
    /// How far the new pose lies from the old one: metres and degrees.
    pub moved: (f64, f64),
}

/// A recalibration's end, for the status bar.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// The camera.
    pub camera: String,
    /// The new calibration, or why there is none.
    pub result: Result<Recalibrated, String>,
}

impl Outcome {
    /// The status bar's line.
    pub fn message(&self) -> String {
        match &self.result {
            Ok(r) => format!(
                "{} recalibrated from {} markers (±{:.0} mm at the isocenter, {:.2} px RMS): it had moved {:.0} mm and {:.1}°, and is used again",
                self.camera,
                r.markers,
                r.at_isocenter_m * 1e3,
                r.rms_px,
                r.moved.0 * 1e3,
                r.moved.1
            ),
            Err(e) => format!(
                "{} could not be recalibrated: {e}; it stays left out",
                self.camera
            ),
        }
    }
}

impl Recalibrating {
    /// Starts recalibrating `camera`.
    pub fn new(camera: &str) -> Self {
        Self {
            camera: camera.to_owned(),
            detections: Vec::new(),
        }
    }

    /// Adds the markers found in this frameset's view of the camera. Returns true once
    /// [`FRAMESETS`] views are in; an error when the frameset has no view of it.
    pub fn add(&mut self, frameset: &FrameSet) -> Result<bool, String> {
        let view = frameset
            .views
            .iter()
            .find(|v| v.camera == self.camera)
            .ok_or_else(|| format!("frameset {} has no view of it", frameset.index))?;
        self.detections.push(detect(&view.rgb));
        Ok(self.detections.len() >= FRAMESETS)
    }

    /// Fits the camera's pose to the markers found (their corners in the room at
    /// `corners_room`), starting from its calibration in `calibration`.
    pub fn fit(
        &self,
        calibration: &[Camera],
        corners_room: &BTreeMap<u32, [Point3<f64>; 4]>,
    ) -> Result<Recalibrated, String> {
        let old = calibration
            .iter()
            .find(|c| c.name == self.camera)
            .ok_or("it is not among the calibrated cameras")?;
        if corners_room.is_empty() {
            return Err("no calibration markers are known for this room".into());
        }
        let fit = calibrate_camera(
            &self.camera,
            &old.intrinsics,
            &self.detections,
            corners_room,
        )
        .map_err(|e| e.to_string())?;
        let sigma_m = fit.uncertainty.map_or(f64::INFINITY, |u| u.at_isocenter_m);
        if sigma_m > MAX_ISOCENTER_SIGMA_M {
            return Err(format!(
                "its {} markers in view leave where it sees the isocenter uncertain to ±{:.0} mm (at most ±{:.0} mm is trusted): put more markers in its view, or larger ones",
                fit.markers,
                sigma_m * 1e3,
                MAX_ISOCENTER_SIGMA_M * 1e3
            ));
        }
        Ok(Recalibrated {
            moved: moved(&old.room_from_cam, &fit.camera.room_from_cam),
            camera: Camera {
                intrinsics: old.intrinsics,
                ..fit.camera
            },
            markers: fit.markers,
            rms_px: fit.rms_px,
            at_isocenter_m: sigma_m,
        })
    }
}

/// `calibration` with `new` in place of the camera of its name.
pub fn replaced(calibration: &[Camera], new: &Camera) -> Vec<Camera> {
    calibration
        .iter()
        .map(|c| {
            if c.name == new.name {
                new.clone()
            } else {
                c.clone()
            }
        })
        .collect()
}

impl super::ConsoleApp {
    /// Asks where to save the cameras' calibration in use and writes it (cameras.toml). Refused,
    /// saying why, while a camera is left out as moved: its pose is the one it no longer has.
    pub fn save_calibration(&mut self) {
        let Some(snap) = self.live.as_ref().and_then(|l| l.latest()).cloned() else {
            self.status.push(
                Severity::Warning,
                "No calibration to save: no source is open",
            );
            return;
        };
        let moved: Vec<&str> = snap
            .cameras
            .iter()
            .map(|c| c.name.as_str())
            .filter(|n| snap.camera_moved(n))
            .collect();
        if !moved.is_empty() {
            self.status.push(
                Severity::Warning,
                format!(
                    "The calibration was not saved: {} moved since calibration; recalibrate first",
                    moved.join(", ")
                ),
            );
            return;
        }
        let Some(path) = self.picker.save_file(
            "Save calibration",
            "cameras.toml",
            &[("Camera calibration", &["toml"])],
        ) else {
            return;
        };
        let cameras: Vec<_> = snap
            .cameras
            .iter()
            .map(|c| crate::calib::files::CalibratedCamera {
                camera: c.clone(),
                rms_px: None,
            })
            .collect();
        match crate::calib::files::write_cameras(&path, &cameras) {
            Ok(()) => {
                self.unsaved_poses.clear();
                self.status.push(
                    Severity::Info,
                    format!(
                        "Calibration of {} written to {}",
                        crate::util::count(cameras.len(), "camera"),
                        path.display()
                    ),
                );
            }
            Err(e) => self.status.push(
                Severity::Error,
                format!("The calibration was not saved: {e}"),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refusal_names_the_camera_and_says_it_stays_left_out() {
        let o = Outcome {
            camera: "cam1".into(),
            result: Err("no calibration markers are known for this room".into()),
        };
        assert_eq!(
            o.message(),
            "cam1 could not be recalibrated: no calibration markers are known for this room; it stays left out"
        );
        let r = Recalibrating::new("cam1");
        assert_eq!(
            r.fit(&[], &BTreeMap::new()),
            Err("it is not among the calibrated cameras".into())
        );
    }
}
