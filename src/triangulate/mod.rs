//! 3D keypoints from multi-view 2D detections: the paper's two-stage confidence-weighted
//! triangulation (eq. 1) with a robust refinement ([`two_stage`]), the plain DLT it starts from
//! ([`dlt`]), per-camera exclusion statistics, the detections' noise the refinement adapts to
//! ([`noise`]), and where a joint can be ([`bounds`]).

pub mod bounds;
pub mod detections;
pub mod dlt;
pub mod noise;
pub mod two_stage;

pub use bounds::JointBounds;
pub use two_stage::{Observation, Triangulated, Triangulator, TriangulatorOptions};
