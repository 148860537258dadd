//! MCAP recordings: writing Foxglove schemas (protobuf), and reading our recordings and ROS 2
//! bags as the RealSense ROS 2 driver records them.
//!
//! Written topics, per camera `C`:
//! - `/C/color/image`: `foxglove.RawImage`, `rgb8`;
//! - `/C/depth/image`: `foxglove.RawImage`, `16UC1` (millimetres, aligned to colour);
//! - `/C/calibration`: `foxglove.CameraCalibration`;
//! - `/tf`: `foxglove.FrameTransforms`, `room` → `C_optical` (room_from_cam);
//! - `/robot/joint_states`: JSON `{"names": [...], "positions": [...]}` (SI units), as reported;
//! - `/groundtruth`: JSON ground truth (simulated recordings only).
//!
//! The reader also takes `sensor_msgs/msg/Image` and `CameraInfo` in CDR on topics
//! `/<ns>/<name>/color/image_raw`, `/<ns>/<name>/aligned_depth_to_color/image_raw` and their
//! `camera_info` topics, for any number of camera namespaces. Views are synchronized by time
//! (nearest frame within a tolerance); frames with a missing view are dropped and counted. A
//! truncated or corrupt file stops the reading with an error that names the file, and every
//! frame before the damage is still returned.

mod calibration;
mod reader;
mod writer;

use std::path::Path;

pub use reader::{ReadReport, RecordedCamera, Recording, read};
pub use writer::RecordingWriter;

/// What can go wrong with a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// Reading or writing failed.
    #[error("recording {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// The error for `path`, with what went wrong.
pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}
