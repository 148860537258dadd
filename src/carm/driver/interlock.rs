//! The safety interlocks in front of any driver: joint limits, a lost link, and the collision
//! hook, which every move and trajectory must pass before the driver sees it.
//!
//! The collision check takes a few hundred milliseconds on a dense room cloud, too long for the
//! console's thread. So a motion is checked in two steps: [`Interlocked::prepare`] resolves it
//! against the state now and hands back a [`PendingCheck`], which can run on any thread and
//! yields a [`CheckedMotion`]; [`Interlocked::send_checked`] then sends it. A `CheckedMotion` can
//! only come out of a check (its fields are private), and it is sent as checked only while it
//! still describes what would be sent: the C-arm and the table where the check started them,
//! the same collision hook, and a check begun at most [`MAX_CHECK_AGE`] ago. Otherwise the
//! motion is checked again, there and then, before anything is sent. [`CArmDriver::move_to`]
//! and [`CArmDriver::run_trajectory`] are the two steps on one thread.

use std::sync::Arc;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use super::{
    CArmDriver, CArmState, CollisionHook, DriverError, JointLimit, MoveRequest, Refusal,
    TrajectoryRequest, resolve_targets,
};

/// A check older than this is made again before its motion is sent: the room it was checked
/// against may have changed since (the console's cloud is renewed every few framesets, and
/// with every one while something moves).
pub const MAX_CHECK_AGE: Duration = Duration::from_secs(2);

/// How far (m or rad, per joint) the C-arm or the table may be from where a check started it
/// for the check to still stand.
const SAME_START: f64 = 1e-5;

/// A motion to send: a move or a timed trajectory.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// A move to joint targets.
    Move(MoveRequest),
    /// A timed trajectory.
    Trajectory(TrajectoryRequest),
}

impl Motion {
    fn what(&self) -> &'static str {
        match self {
            Motion::Move(_) => "a move",
            Motion::Trajectory(_) => "a scan run",
        }
    }

    /// The regions the operator accepted when overriding (none without an override).
    fn accepted_m(&self) -> &[super::accepted::Box3] {
        let (overridden, accepted) = match self {
            Motion::Move(m) => (m.override_collision, &m.accepted_m),
            Motion::Trajectory(t) => (t.override_collision, &t.accepted_m),
        };
        if overridden { accepted } else { &[] }
    }
}

/// A motion resolved against the state it starts from, ready to be checked (on any thread).
pub struct PendingCheck {
    motion: Motion,
    /// Full joint vectors: the start, then each target.
    path: Vec<Vec<f64>>,
    hook: Option<Arc<dyn CollisionHook>>,
    started: Instant,
}

impl std::fmt::Debug for PendingCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PendingCheck")
            .field("motion", &self.motion)
            .field("waypoints", &self.path.len())
            .finish()
    }
}

impl PendingCheck {
    /// Runs the collision check (the slow part).
    pub fn run(self) -> CheckedMotion {
        let verdict = match &self.hook {
            Some(h) => h.check_trajectory_located(&self.path),
            None => Ok(()),
        };
        CheckedMotion {
            pending: self,
            verdict,
        }
    }
}

/// A motion with the collision hook's verdict on it.
pub struct CheckedMotion {
    pending: PendingCheck,
    verdict: Result<(), Refusal>,
}

impl std::fmt::Debug for CheckedMotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CheckedMotion")
            .field("motion", &self.pending.motion)
            .field("verdict", &self.verdict)
            .finish()
    }
}

impl CheckedMotion {
    /// The hook's verdict: `Err` describes the collision.
    pub fn verdict(&self) -> Result<(), &str> {
        self.verdict
            .as_ref()
            .map(|_| ())
            .map_err(|e| e.reason.as_str())
    }

    /// The hook's refusal, with where the collision is when the hook says.
    pub fn refusal(&self) -> Option<&Refusal> {
        self.verdict.as_ref().err()
    }

    /// The motion checked.
    pub fn motion(&self) -> &Motion {
        &self.pending.motion
    }
}

/// The state, the joint limits and the collision hook as [`Interlocked::preparer`] took them:
/// motions resolved against it can be checked on another thread, one after another (the
/// console's search for another way to a target). A check made from it is sent as checked only
/// while the C-arm and the table still stand where it was taken.
#[derive(Clone)]
pub struct Preparer {
    start: Vec<f64>,
    limits: Vec<JointLimit>,
    hook: Option<Arc<dyn CollisionHook>>,
}

impl std::fmt::Debug for Preparer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Preparer")
            .field("start", &self.start)
            .field("hook", &self.hook.is_some())
            .finish()
    }
}

impl Preparer {
    /// The joint positions taken, in the driver's order.
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Resolves a motion against the state taken (its joint limits) and returns its collision
    /// check; the check's age counts from now.
    pub fn prepare(&self, motion: Motion) -> Result<PendingCheck, DriverError> {
        let mut path = vec![self.start.clone()];
        match &motion {
            Motion::Move(m) => path.push(resolve_targets(&self.limits, &self.start, &m.targets)?),
            Motion::Trajectory(t) => {
                for w in &t.waypoints {
                    let prev = path.last().map_or(&self.start, |p| p);
                    let next = resolve_targets(&self.limits, prev, w)?;
                    path.push(next);
                }
            }
        }
        Ok(PendingCheck {
            motion,
            path,
            hook: self.hook.clone(),
            started: Instant::now(),
        })
    }
}

/// A driver with the safety interlocks in front of it.
pub struct Interlocked {
    inner: Box<dyn CArmDriver>,
    hook: Option<Arc<dyn CollisionHook>>,
    /// Overrides the operator confirmed, for the audit log.
    pub overrides: Vec<String>,
}

impl Interlocked {
    /// Wraps a driver.
    pub fn new(inner: Box<dyn CArmDriver>) -> Self {
        Self {
            inner,
            hook: None,
            overrides: Vec::new(),
        }
    }

    /// Installs (or removes) the collision hook.
    pub fn set_hook(&mut self, hook: Option<Arc<dyn CollisionHook>>) {
        self.hook = hook;
    }

    /// Resolves a motion against the state now (the joint limits, a link that is down) and
    /// returns its collision check, to run on any thread.
    pub fn prepare(&self, motion: Motion) -> Result<PendingCheck, DriverError> {
        self.preparer()?.prepare(motion)
    }

    /// The state now, the joint limits and the collision hook, to resolve motions against on
    /// another thread ([`Preparer::prepare`]); `Err` when the link is down.
    pub fn preparer(&self) -> Result<Preparer, DriverError> {
        let state = self.inner.state();
        link_up(&state)?;
        let limits = self.inner.joints();
        if let Some(i) = state.positions.iter().position(|p| !p.is_finite()) {
            return Err(DriverError::BadRequest(format!(
                "the driver reports no position for {}: no motion can start from a pose it does not know",
                limits.get(i).map_or("a joint", |l| l.name.as_str())
            )));
        }
        if state.positions.len() != limits.len() {
            return Err(DriverError::BadRequest(format!(
                "the driver reports {} joint positions for its {} joints",
                state.positions.len(),
                limits.len()
            )));
        }
        Ok(Preparer {
            start: state.positions,
            limits: limits.to_vec(),
            hook: self.hook.clone(),
        })
    }

    /// Sends a checked motion: as it was checked while the check still stands (see the module's
    /// doc), otherwise after checking it again now. A collision refuses it unless the operator
    /// overrode the warning (logged) and everything the check meets lies in the regions they
    /// accepted ([`super::accepted::all_accepted`]).
    pub fn send_checked(&mut self, checked: CheckedMotion) -> Result<u64, DriverError> {
        let checked = if self.still_stands(&checked) {
            checked
        } else {
            log::info!(
                "{} was checked against a room or a start that has changed: checking it again",
                checked.pending.motion.what()
            );
            self.prepare(checked.pending.motion)?.run()
        };
        link_up(&self.inner.state())?;
        let CheckedMotion { pending, verdict } = checked;
        self.guard(pending.motion.what(), verdict, pending.motion.accepted_m())?;
        match &pending.motion {
            Motion::Move(m) => self.inner.move_to(m),
            Motion::Trajectory(t) => self.inner.run_trajectory(t),
        }
    }

    /// True when the check still describes what would be sent now.
    fn still_stands(&self, checked: &CheckedMotion) -> bool {
        let p = &checked.pending;
        let same_hook = match (&p.hook, &self.hook) {
            (None, None) => true,
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            _ => false,
        };
        let now = self.inner.state().positions;
        let same_start = p.path.first().is_some_and(|s| {
            s.len() == now.len() && s.iter().zip(&now).all(|(a, b)| (a - b).abs() <= SAME_START)
        });
        same_hook && same_start && p.started.elapsed() <= MAX_CHECK_AGE
    }

    /// Lets a motion through when its check is clear, or when everything the check meets lies
    /// in the regions the operator `accepted` (an override, logged). A check that could not be
    /// made, or meets something else, refuses it whatever was accepted.
    fn guard(
        &mut self,
        what: &str,
        result: Result<(), Refusal>,
        accepted: &[super::accepted::Box3],
    ) -> Result<(), DriverError> {
        let refusal = match result {
            Ok(()) => return Ok(()),
            Err(r) => r,
        };
        if accepted.is_empty() {
            return Err(DriverError::Collision(refusal.reason));
        }
        if super::accepted::all_accepted(refusal.regions_m.iter().copied(), accepted) {
            let entry = format!(
                "operator override of a collision warning for {what}: {}",
                refusal.reason
            );
            log::warn!("{entry}");
            self.overrides.push(entry);
            return Ok(());
        }
        let beyond = if refusal.regions_m.is_empty() {
            "the override covers the collision regions the operator accepted, not a check that could not place what it found"
        } else {
            "the check meets something beyond the collision regions the operator accepted, which the override does not cover"
        };
        let reason = refusal.reason.trim_end_matches('.');
        Err(DriverError::Collision(format!("{reason} ({beyond})")))
    }
}

/// `Err` when the state says the controller link is down.
fn link_up(state: &CArmState) -> Result<(), DriverError> {
    match state.fault.as_deref().filter(|f| f.starts_with("link")) {
        Some(f) => Err(DriverError::Link(f.to_owned())),
        None => Ok(()),
    }
}

impl CArmDriver for Interlocked {
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn joints(&self) -> &[JointLimit] {
        self.inner.joints()
    }

    fn state(&self) -> CArmState {
        self.inner.state()
    }

    fn move_to(&mut self, req: &MoveRequest) -> Result<u64, DriverError> {
        let checked = self.prepare(Motion::Move(req.clone()))?.run();
        self.send_checked(checked)
    }

    fn run_trajectory(&mut self, req: &TrajectoryRequest) -> Result<u64, DriverError> {
        let checked = self.prepare(Motion::Trajectory(req.clone()))?.run();
        self.send_checked(checked)
    }

    fn stop(&mut self) -> Result<(), DriverError> {
        self.inner.stop()
    }

    fn subscribe(&mut self) -> Receiver<CArmState> {
        self.inner.subscribe()
    }
}
