//! Camera calibration: marker detection ([`detect`]), robust PnP ([`pnp`]), calibration of a rig
//! from marker correspondences ([`rig`]), the calibration file formats ([`files`]), and the live
//! check that a camera has not moved since ([`watch`]).

pub mod detect;
pub mod files;
pub mod pnp;
pub mod rig;
pub mod watch;
