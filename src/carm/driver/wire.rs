//! The controller link's wire format, version 1: one JSON object per line (UTF-8, at most
//! [`MAX_LINE`] bytes), documented in `docs/carm-link-protocol.md`.

use std::collections::BTreeMap;

use super::JointLimit;

/// The protocol version.
pub const VERSION: u32 = 1;
/// The longest line either side accepts.
pub const MAX_LINE: usize = 64 * 1024;
/// How often the client sends a heartbeat, seconds.
pub const HEARTBEAT_S: f64 = 0.2;
/// The server stops motion when it hears nothing for this long, seconds.
pub const WATCHDOG_S: f64 = 1.0;
/// The client reports the link lost when it hears nothing for this long, seconds.
pub const LINK_TIMEOUT_S: f64 = 1.0;
/// The environment variable that holds the shared token.
pub const TOKEN_ENV: &str = "AUTOCBCT_CARM_TOKEN";

/// Client to server.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// The first message: authenticates with the shared token.
    Hello {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
        /// The shared token.
        token: String,
        /// The client's name and version.
        client: String,
    },
    /// Asks for the joints and their limits.
    Describe {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
    },
    /// Moves joints to targets (SI units).
    Move {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
        /// Joint targets.
        targets: BTreeMap<String, f64>,
    },
    /// Runs a timed trajectory.
    Trajectory {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
        /// Times, seconds.
        times_s: Vec<f64>,
        /// Joint values per time.
        waypoints: Vec<BTreeMap<String, f64>>,
    },
    /// Stops all motion.
    Stop {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
    },
    /// Keeps the watchdog from stopping the motion.
    Heartbeat {
        /// Protocol version.
        v: u32,
        /// Request id.
        id: u64,
    },
}

impl Request {
    /// The request id.
    pub fn id(&self) -> u64 {
        match self {
            Self::Hello { id, .. }
            | Self::Describe { id, .. }
            | Self::Move { id, .. }
            | Self::Trajectory { id, .. }
            | Self::Stop { id, .. }
            | Self::Heartbeat { id, .. } => *id,
        }
    }

    /// The version the request claims.
    pub fn version(&self) -> u32 {
        match self {
            Self::Hello { v, .. }
            | Self::Describe { v, .. }
            | Self::Move { v, .. }
            | Self::Trajectory { v, .. }
            | Self::Stop { v, .. }
            | Self::Heartbeat { v, .. } => *v,
        }
    }
}

/// Server to client.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Reply {
    /// A request was accepted.
    Ack {
        /// Protocol version.
        v: u32,
        /// The request's id.
        id: u64,
        /// The motion started, for move and trajectory.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        move_id: Option<u64>,
    },
    /// A request was refused, or a line could not be read.
    Error {
        /// Protocol version.
        v: u32,
        /// The request's id, when it could be read.
        id: Option<u64>,
        /// A machine-readable code (see the protocol document).
        code: String,
        /// What went wrong.
        message: String,
    },
    /// The joints and limits.
    Describe {
        /// Protocol version.
        v: u32,
        /// The request's id.
        id: u64,
        /// The joints.
        joints: Vec<JointLimit>,
    },
    /// A state report (about 20 per second).
    State {
        /// Protocol version.
        v: u32,
        /// Increases with every report.
        seq: u64,
        /// Controller clock.
        t_s: f64,
        /// Joint values by name.
        joints: BTreeMap<String, f64>,
        /// A motion is running.
        moving: bool,
        /// The running motion.
        move_id: Option<u64>,
        /// The last motion completed.
        arrived: Option<u64>,
        /// Why the last motion stopped early.
        fault: Option<String>,
    },
}

/// Builds an error reply.
pub fn error(id: Option<u64>, code: &str, message: impl Into<String>) -> Reply {
    Reply::Error {
        v: VERSION,
        id,
        code: code.to_owned(),
        message: message.into(),
    }
}

/// One line of JSON, with its newline.
pub fn line<T: serde::Serialize>(msg: &T) -> String {
    let mut s = serde_json::to_string(msg).unwrap_or_else(|_| "{}".into());
    s.push('\n');
    s
}
