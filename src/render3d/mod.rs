//! The 3D view: our own wgpu pipelines drawn inside egui.
//!
//! egui's render pass has no depth buffer, so the view renders into its own colour and depth
//! targets during `prepare` and blits the result into egui's pass during `paint`
//! ([`gpu`]). The CPU side is a [`Scene`] of named layers (point clouds, shaded meshes, line
//! sets), each with its own model transform, so a moving C-arm re-uploads nothing.
//!
//! The camera orbits a target point in the room frame, +Z up ([`camera`]).

pub mod camera;
pub mod gpu;
pub mod primitives;
pub mod scene;
pub mod view;

pub use camera::OrbitCamera;
pub use scene::{Geometry, Layer, LineVertex, MeshVertex, PointVertex, Scene};
pub use view::Viewport3d;
