//! Driving the C-arm and the table.
//!
//! [`CArmDriver`] is what the console talks to. Three implementations:
//! - [`sim::SimDriver`]: an in-process simulator with per-joint velocity and acceleration limits;
//! - [`client::TcpLink`]: a client of an external controller over the line-delimited JSON protocol
//!   documented in `docs/carm-link-protocol.md` ([`wire`]);
//! - the same protocol served from the simulator by `autocbct carm-sim` ([`server`]).
//!
//! [`Interlocked`] wraps any driver with the safety interlocks: a move outside the joint limits is
//! refused, a move is refused while the collision hook reports a collision on its path (unless the
//! operator overrides it explicitly for the regions they accepted, which is logged:
//! [`accepted`]), stop is always passed on, and a lost link
//! stops the motion.

pub mod accepted;
pub mod client;
pub mod interlock;
pub mod motion;
pub mod server;
pub mod sim;
pub mod wire;

pub use interlock::{CheckedMotion, Interlocked, Motion, PendingCheck, Preparer};

use std::sync::mpsc::Receiver;

/// A joint's limits as the driver enforces them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointLimit {
    /// The joint.
    pub name: String,
    /// Lower limit (rad or m).
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Velocity limit (per second).
    pub velocity: f64,
    /// Acceleration limit (per second squared).
    pub acceleration: f64,
}

impl JointLimit {
    /// The limits of every movable joint of a suite, C-arm first.
    pub fn of_suite(suite: &crate::carm::Suite) -> Vec<JointLimit> {
        suite
            .joint_names()
            .into_iter()
            .filter_map(|n| {
                let j = suite.joint(&n)?;
                let (lower, upper) = match j.kind {
                    crate::carm::robot::JointKind::Continuous => (f64::MIN, f64::MAX),
                    _ => (j.lower, j.upper),
                };
                Some(JointLimit {
                    name: n,
                    lower,
                    upper,
                    velocity: j.velocity,
                    acceleration: j.acceleration.unwrap_or(2.0 * j.velocity),
                })
            })
            .collect()
    }
}

/// The state a driver reports.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CArmState {
    /// Increases with every report.
    pub seq: u64,
    /// The controller's clock, seconds.
    pub t_s: f64,
    /// Joint values in the driver's joint order.
    pub positions: Vec<f64>,
    /// True while a motion runs.
    pub moving: bool,
    /// The motion running, if any.
    pub move_id: Option<u64>,
    /// The last motion that completed.
    pub arrived: Option<u64>,
    /// Why the last motion ended early, or why the link is down.
    pub fault: Option<String>,
}

/// What a driver refuses or fails with.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// A target is outside a joint's limits.
    #[error("move refused: {joint} target {value} is outside its range {lower} to {upper}")]
    Limit {
        /// The joint.
        joint: String,
        /// The target.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// The collision hook found a collision on the path.
    #[error("move refused: {0}")]
    Collision(String),
    /// A joint name the driver does not know.
    #[error("move refused: unknown joint '{0}'")]
    UnknownJoint(String),
    /// The request is malformed.
    #[error("request refused: {0}")]
    BadRequest(String),
    /// The controller link is down or timed out.
    #[error("controller link: {0}")]
    Link(String),
    /// The controller refused the command.
    #[error("controller refused ({code}): {message}")]
    Controller {
        /// The protocol's error code.
        code: String,
        /// Its message.
        message: String,
    },
}

/// A move: named joint targets (SI units). Joints not named keep their values.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MoveRequest {
    /// (joint, target) pairs.
    pub targets: Vec<(String, f64)>,
    /// The operator confirmed a move the collision hook refused, for the collision regions
    /// they accepted (room frame, metres): a refusal for anything else stands. Logged.
    pub override_collision: bool,
    /// The regions the override covers ([`accepted`]).
    pub accepted_m: Vec<accepted::Box3>,
}

/// A timed trajectory (a scan protocol's run): waypoints at times, linearly interpolated.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrajectoryRequest {
    /// Times, seconds from the start, increasing.
    pub times_s: Vec<f64>,
    /// One set of (joint, value) per time.
    pub waypoints: Vec<Vec<(String, f64)>>,
    /// The operator confirmed a run the collision hook refused, for the collision regions they
    /// accepted (room frame, metres): a refusal for anything else stands. Logged.
    pub override_collision: bool,
    /// The regions the override covers ([`accepted`]).
    pub accepted_m: Vec<accepted::Box3>,
}

/// Something that can drive the C-arm and the table.
pub trait CArmDriver: Send {
    /// A description for the status bar ("simulator", "TCP 127.0.0.1:7000").
    fn describe(&self) -> String;
    /// The joints, in the order of [`CArmState::positions`].
    fn joints(&self) -> &[JointLimit];
    /// The newest state.
    fn state(&self) -> CArmState;
    /// Starts a move; returns its id.
    fn move_to(&mut self, req: &MoveRequest) -> Result<u64, DriverError>;
    /// Starts a timed trajectory; returns its id.
    fn run_trajectory(&mut self, req: &TrajectoryRequest) -> Result<u64, DriverError>;
    /// Stops all motion (controlled stop). Always accepted by the simulator; a link sends it and
    /// reports whether it got through.
    fn stop(&mut self) -> Result<(), DriverError>;
    /// A stream of states (bounded; slow readers miss states, never block the driver).
    fn subscribe(&mut self) -> Receiver<CArmState>;
}

/// A collision hook's refusal: why, and where, when the hook knows, so that the console can
/// show it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Refusal {
    /// Why, in the operator's words.
    pub reason: String,
    /// Where the path first meets the room: the centres of the cells met, room frame, metres
    /// (empty when the hook does not say).
    pub cells_m: Vec<[f32; 3]>,
    /// The cells' size, metres.
    pub cell_m: [f32; 3],
    /// The full joint vector (the driver's order) at the first contact, when the hook knows it:
    /// where the C-arm and the table would be.
    pub contact: Option<Vec<f64>>,
    /// Every confirmed collision region the path meets, piece by piece (room-frame boxes,
    /// metres; empty when the hook does not say): what an override is matched against.
    pub regions_m: Vec<accepted::Box3>,
}

impl Refusal {
    /// A refusal that says why only.
    pub fn because(reason: String) -> Self {
        Self {
            reason,
            ..Self::default()
        }
    }
}

/// Checks a planned motion for collisions (the virtual test run plugs in here).
pub trait CollisionHook: Send + Sync {
    /// `from` and `to` are full joint vectors in the driver's order; `Err` describes the
    /// collision.
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String>;
    /// Checks a trajectory's waypoints (full joint vectors).
    fn check_trajectory(&self, waypoints: &[Vec<f64>]) -> Result<(), String> {
        for w in waypoints.windows(2) {
            self.check_path(&w[0], &w[1])?;
        }
        Ok(())
    }
    /// [`Self::check_trajectory`], saying where the collision is when the hook knows (the
    /// console draws it).
    fn check_trajectory_located(&self, waypoints: &[Vec<f64>]) -> Result<(), Refusal> {
        self.check_trajectory(waypoints).map_err(Refusal::because)
    }
}

/// Checks a move's targets against the limits; returns the full target vector.
pub fn resolve_targets(
    limits: &[JointLimit],
    current: &[f64],
    targets: &[(String, f64)],
) -> Result<Vec<f64>, DriverError> {
    let mut out = current.to_vec();
    out.resize(limits.len(), 0.0);
    for (name, v) in targets {
        let i = limits
            .iter()
            .position(|l| &l.name == name)
            .ok_or_else(|| DriverError::UnknownJoint(name.clone()))?;
        let l = &limits[i];
        if !v.is_finite() {
            return Err(DriverError::BadRequest(format!(
                "{name} target is not a number"
            )));
        }
        if *v < l.lower - 1e-9 || *v > l.upper + 1e-9 {
            return Err(DriverError::Limit {
                joint: name.clone(),
                value: *v,
                lower: l.lower,
                upper: l.upper,
            });
        }
        out[i] = *v;
    }
    Ok(out)
}
