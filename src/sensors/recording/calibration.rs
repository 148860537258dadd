//! A recording's cameras calibrated from a file. A recording straight from the cameras (a
//! RealSense bag) carries their intrinsics but not where they stand in the room; `autocbct
//! calibrate` fits that to the markers and writes `cameras.toml`, and this puts those poses on
//! the recording's cameras so that the console and `autocbct track` can use it (`--calib`).
//! The file is matched to the recording by camera name, and a camera the file lacks, or one
//! whose images are not the size the file was calibrated for, is refused by name: a pose fitted
//! to other images would place everything the camera sees wrongly.

use super::reader::Recording;
use crate::geometry::camera::Camera;

impl Recording {
    /// Takes each camera's pose (and intrinsics) from `calibration`, by name. Errors name the
    /// camera: one the calibration lacks, or whose images the calibration's size does not fit.
    /// Cameras of the calibration that the recording lacks are ignored.
    pub fn use_calibration(&mut self, calibration: &[Camera]) -> Result<(), String> {
        for cam in &self.cameras {
            let Some(c) = calibration.iter().find(|c| c.name == cam.name) else {
                let known: Vec<&str> = calibration.iter().map(|c| c.name.as_str()).collect();
                return Err(format!(
                    "camera {} of the recording is not in the calibration (which has {})",
                    cam.name,
                    if known.is_empty() {
                        "no camera".to_owned()
                    } else {
                        known.join(", ")
                    }
                ));
            };
            let recorded = cam.intrinsics.map(|k| (k.width, k.height)).or_else(|| {
                self.framesets
                    .iter()
                    .flat_map(|f| &f.views)
                    .find(|v| v.camera == cam.name)
                    .map(|v| (v.rgb.width, v.rgb.height))
            });
            let calibrated = (c.intrinsics.width, c.intrinsics.height);
            if let Some(size) = recorded
                && size != calibrated
            {
                return Err(format!(
                    "camera {}: the calibration is for {}×{} images, the recording's are {}×{}",
                    cam.name, calibrated.0, calibrated.1, size.0, size.1
                ));
            }
        }
        for cam in &mut self.cameras {
            if let Some(c) = calibration.iter().find(|c| c.name == cam.name) {
                cam.intrinsics = Some(c.intrinsics);
                cam.room_from_cam = Some(c.room_from_cam);
            }
        }
        Ok(())
    }
}
