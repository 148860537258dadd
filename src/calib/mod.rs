//! Camera calibration: marker detection ([`detect`]), robust PnP ([`pnp`]), calibration of a rig
//! from marker correspondences ([`rig`]), and the calibration file formats ([`files`]).

pub mod detect;
pub mod files;
pub mod pnp;
pub mod rig;
