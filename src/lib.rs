//! # autocbct
//!
//! The library behind the `autocbct` operator console: a live 3D model of an angiography suite
//! from three RGB-D cameras, automated C-arm positioning on a picked body region, and a virtual
//! test run of the scan rotation that shows collisions before any X-ray is taken.
//!
//! Modules follow the stages of the pipeline (see `DESIGN.md` in the steering repository and the
//! README): each module holds one concept and appears when it holds real code.
//!
//! Frames and units are documented once, in [`geometry`].

pub mod app;
pub mod bench;
pub mod body;
pub mod calib;
pub mod carm;
pub mod cloud;
pub mod detect;
pub mod doctor;
pub mod geometry;
pub mod ml;
pub mod render3d;
pub mod sensors;
pub mod sim;
pub mod temporal;
pub mod track;
pub mod triangulate;
pub mod util;
pub mod vtr;
