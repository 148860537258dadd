//! The C-arm and the patient table: models, kinematics, protocols, positioning and drivers.
//!
//! - [`robot`]: URDF robots with OBJ meshes (any URDF with revolute and prismatic joints);
//! - [`system`]: a robot with its home pose and roles; the suite of C-arm and table; the beam;
//! - [`protocol`]: scan protocols as joint trajectories (TOML);
//! - [`plan`]: joint values that put the isocenter on a target, or a refusal naming the limit;
//! - [`driver`]: the driver trait, the in-process simulator and the TCP controller link;
//! - [`cadgen`]: the generator of the shipped CAD models in `cad/`.

pub mod cadgen;
pub mod driver;
pub mod plan;
pub mod protocol;
pub mod robot;
pub mod system;

pub use protocol::Protocol;
pub use system::{Beam, BuiltinCArm, Suite, SuiteState};
