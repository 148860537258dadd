//! "Move to target": the plan's motion for the driver, and its collision check, on a named
//! background thread: the check of a route through a dense room cloud takes a few hundred
//! milliseconds, and the console keeps drawing the cameras and the room meanwhile, with
//! "Checking the route" under the button. The driver's interlocks decide whether the check still
//! stands when it comes back ([`crate::carm::driver::interlock`]); the panel only carries it
//! there, and sends it unless a hold came up meanwhile.
//!
//! When the room refuses the planned way (something the table's model does not have is in it:
//! the patient, a drape, a pole), the same thread checks the other ways to the target
//! ([`approach::other_ways`]: other approaches and orders of motion), one after another, and
//! the first that the check clears is the one sent; the panel says which. Each is checked as the
//! planned one is, so nothing is sent that the check did not clear. The search is bounded in
//! time as well as in number ([`OTHER_WAYS_BUDGET`]): after the first other way, no further one
//! is begun once the budget is spent, and the refusal says how many were left unchecked.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use nalgebra::Point3;

use super::{CArmPanel, MoveStatus};
use crate::app::status::Severity;
use crate::carm::driver::{
    CArmDriver, CheckedMotion, JointLimit, Motion, MoveRequest, PendingCheck, Preparer,
    TrajectoryRequest,
};
use crate::carm::plan::PlanOptions;
use crate::carm::protocol::Protocol;
use crate::carm::{Suite, SuiteState};
use crate::util::job::Job;
use crate::vtr::approach::{self, ClearPlan, Order};
use crate::vtr::clearance::TableClearance;

impl CArmPanel {
    /// Starts the move to the planned position: plans it, and checks its route against the room
    /// on a background thread ([`MoveStatus::Checking`]); [`Self::tick`] sends it when the
    /// check is done ([`Self::finish_route_check`] waits for it instead).
    pub fn move_to_target(&mut self) {
        if self.checking.is_some() {
            return;
        }
        self.replan();
        self.went_another_way = None;
        if let Some(why) = &self.hold {
            self.status = MoveStatus::Refused(format!("Not sent: {why}"));
            return;
        }
        let planned = match &self.plan {
            Some(Ok(c)) => c.clone(),
            Some(Err(e)) => {
                self.status = MoveStatus::Refused(e.to_string());
                return;
            }
            None => {
                self.status = MoveStatus::Refused("no target picked".into());
                return;
            }
        };
        let start_distance_m = self.distance_to_target().unwrap_or(0.0);
        let velocity = self.velocity_limits();
        // The order of motion that keeps the C-arm clear of the table; the collision hook
        // checks the route against the room before the driver takes it, and the other ways
        // when it refuses this one.
        let motion = motion_for(&self.suite, &velocity, planned.order, &planned.route);
        let search = match (self.target_room(), self.protocol(), self.driver.preparer()) {
            (Some(target), Some(protocol), Ok(preparer)) => Some(Search {
                suite: self.suite.clone(),
                clearance: self.clearance.clone(),
                target,
                protocol: protocol.clone(),
                preparer,
                velocity,
                budget: self.other_ways_budget,
            }),
            _ => None,
        };
        let started = self
            .driver
            .prepare(motion)
            .map_err(|e| e.to_string())
            .and_then(|p| RouteCheck::spawn(p, planned.clone(), search, start_distance_m));
        match started {
            Ok(check) => {
                self.checking = Some(check);
                self.status = MoveStatus::Checking;
            }
            Err(why) => {
                self.last_route = Some((planned.order, planned.route));
                self.status = MoveStatus::Refused(why);
            }
        }
    }

    /// Each joint's velocity limit as the driver states it (the suite's where it names none),
    /// in the suite's order.
    fn velocity_limits(&self) -> Vec<f64> {
        JointLimit::of_suite(&self.suite)
            .iter()
            .map(|o| {
                let stated = self.driver.joints().iter().find(|j| j.name == o.name);
                stated.map_or(o.velocity, |j| j.velocity)
            })
            .collect()
    }

    /// True while "Move to target"'s route is being checked.
    pub fn is_checking(&self) -> bool {
        self.checking.is_some()
    }

    /// Drops the route being checked, unsent, and says why in the status.
    pub fn drop_check(&mut self, why: &str) {
        if self.checking.take().is_some() {
            self.status = MoveStatus::Refused(format!("Not sent: {why}"));
        }
    }

    /// True when no route check runs, or the one that runs is done (the next [`Self::tick`]
    /// sends its move). Scripted tests wait for this without drawing frames, so that the frames
    /// after "Move to target" do not depend on how fast the machine checks.
    pub fn route_check_ready(&mut self) -> bool {
        self.checking.as_mut().is_none_or(|c| c.ready())
    }

    /// Waits for the route check "Move to target" started, and sends the move if it passed (what
    /// [`Self::tick`] does once the check is done; for scripted use). Nothing happens when no
    /// check runs.
    pub fn finish_route_check(&mut self) {
        if let Some(mut check) = self.checking.take() {
            let done = check.wait();
            self.send_route(check, done);
        }
    }

    /// Sends a checked route through the interlocks (unless a hold came up meanwhile). A route
    /// the check refused is not sent: its refusal is shown, with where it would meet the room.
    pub(super) fn send_route(&mut self, check: RouteCheck, done: Result<Checked, String>) {
        let (planned, start_distance_m) = (check.planned.clone(), check.start_distance_m);
        drop(check);
        let (taken, others, done) = match done {
            Ok(Checked {
                motion,
                taken,
                others,
            }) => (taken, others, Ok(motion)),
            Err(why) => (None, Tried::default(), Err(why)),
        };
        let way_sent = taken.as_ref().unwrap_or(&planned);
        self.last_route = Some((way_sent.order, way_sent.route.clone()));
        if let Some(why) = &self.hold {
            self.status = MoveStatus::Refused(format!("Not sent: {why}"));
            return;
        }
        let refusal = done.as_ref().ok().and_then(|c| c.refusal().cloned());
        let sent = match (done, &refusal) {
            (Err(why), _) => Err(why),
            // Refused as checked: nothing to send (sending would only check it again).
            (Ok(_), Some(r)) => Err(format!("Not sent: {}", r.reason)),
            (Ok(c), None) => self.driver.send_checked(c).map_err(|e| e.to_string()),
        };
        match sent {
            Ok(id) => {
                self.begin_move(id, start_distance_m);
                if let Some(way) = taken {
                    self.said.push((
                        Severity::Info,
                        format!(
                            "The planned way to the target ({}) would meet the room as the cameras see it: the C-arm goes another way the collision check clears, {}",
                            approach::describe_way(&planned),
                            approach::describe_way(&way)
                        ),
                    ));
                    self.went_another_way = Some(approach::describe_way(&planned));
                    self.plan = Some(Ok(way));
                }
            }
            Err(mut why) => {
                // (When another way was taken, the driver refused it for its own reason.)
                let more = others.words();
                if taken.is_none() && !more.is_empty() {
                    // A sentence of its own after the reason.
                    if !why.ends_with('.') {
                        why.push('.');
                    }
                    why.push_str(&more);
                }
                // Where the planned way would meet the room.
                self.status = MoveStatus::Refused(why);
                self.show_where(refusal);
            }
        }
    }

    /// Sets how long "Move to target" may look for another way when the room refuses the
    /// planned one: after the first other way, no further one is begun once `budget` has passed
    /// since the search began (a service engineer's setting for a slower machine or a denser
    /// room cloud; [`OTHER_WAYS_BUDGET`] by default).
    pub fn set_other_ways_budget(&mut self, budget: Duration) {
        self.other_ways_budget = budget;
    }

    /// When the last move sent went another way than the planned one (whose way would have met
    /// the room): the planned way, in the panel's words.
    pub fn went_another_way(&self) -> Option<&str> {
        self.went_another_way.as_deref()
    }

    /// While "Move to target"'s check runs: how many of the other ways have been checked (the
    /// one being checked counted) and how many there are, once the planned way was refused.
    pub fn other_ways_checked(&self) -> Option<(usize, usize)> {
        let c = self.checking.as_ref()?;
        let (k, n) = (
            c.progress.tried.load(Ordering::Relaxed),
            c.progress.of.load(Ordering::Relaxed),
        );
        (n > 0).then_some((k, n))
    }
}

/// The driver's motion for a route: one move when all joints go together, else a trajectory
/// through the route's waypoints, each leg at a share of the joints' speeds (`velocity`, in the
/// suite's order).
fn motion_for(suite: &Suite, velocity: &[f64], order: Order, route: &[SuiteState]) -> Motion {
    let names = suite.joint_names();
    if order == Order::Together {
        let to = route.last().map(|s| suite.flatten(s)).unwrap_or_default();
        return Motion::Move(MoveRequest {
            targets: names.into_iter().zip(to).collect(),
            override_collision: false,
            accepted_m: Vec::new(),
        });
    }
    let times = approach::leg_times(route, velocity, approach::LEG_VELOCITY_SHARE);
    Motion::Trajectory(TrajectoryRequest {
        times_s: times[1..].to_vec(),
        waypoints: route[1..]
            .iter()
            .map(|s| names.iter().cloned().zip(suite.flatten(s)).collect())
            .collect(),
        override_collision: false,
        accepted_m: Vec::new(),
    })
}

/// What the check needs to look for another way to the target when the planned one is refused.
struct Search {
    suite: Arc<Suite>,
    clearance: Arc<TableClearance>,
    /// The target, in the room frame with the table where it stands.
    target: Point3<f64>,
    protocol: Protocol,
    preparer: Preparer,
    velocity: Vec<f64>,
    /// No other way is begun after the first once this much time has passed since the search
    /// began.
    budget: Duration,
}

impl Search {
    /// Checks the other ways to the target in turn; the first the check clears, with how many
    /// were checked, or `None` with how many there were. Stops early when `cancelled`, and
    /// begins no way after the first once the budget is spent.
    fn run(
        &self,
        planned: &ClearPlan,
        progress: &Progress,
    ) -> (Option<(ClearPlan, CheckedMotion)>, Tried) {
        let began = Instant::now();
        let from = self.suite.unflatten(self.preparer.start());
        let ways = approach::other_ways(
            &self.suite,
            &self.clearance,
            &from,
            self.target,
            &self.protocol,
            &PlanOptions::default(),
            planned,
        );
        let mut tried = Tried {
            checked: 0,
            of: ways.len(),
            stopped_after: None,
        };
        progress.of.store(ways.len(), Ordering::Relaxed);
        for (k, way) in ways.into_iter().enumerate() {
            if progress.cancelled.load(Ordering::Relaxed) {
                return (None, tried);
            }
            if k > 0 && began.elapsed() > self.budget {
                tried.stopped_after = Some(self.budget);
                return (None, tried);
            }
            tried.checked = k + 1;
            progress.tried.store(k + 1, Ordering::Relaxed);
            let motion = motion_for(&self.suite, &self.velocity, way.order, &way.route);
            let Ok(pending) = self.preparer.prepare(motion) else {
                continue;
            };
            let checked = pending.run();
            if checked.refusal().is_none() {
                return (Some((way, checked)), tried);
            }
        }
        (None, tried)
    }
}

/// How long the search for another way may go on: no way after the first is begun once this
/// much time has passed since the search began. On a 2-core machine the evaluation's searches
/// took at most 3.8 s (release build, nothing else running); in the console the perception
/// pipeline shares the cores, and a test build under load took more than 8 s for 4 ways; the
/// release console took about 9 s for the planned way and 5 others (draped, none clear, the
/// pipeline running and the 3D view drawn on the CPU). A slower machine or a denser cloud is
/// told how many ways were left unchecked rather than kept waiting.
pub const OTHER_WAYS_BUDGET: Duration = Duration::from_secs(15);

/// How far the search for another way went.
#[derive(Clone, Debug, Default)]
pub(super) struct Tried {
    /// How many other ways were checked.
    pub checked: usize,
    /// How many other ways there were.
    pub of: usize,
    /// Set when the search stopped at its time budget, before it had checked them all.
    pub stopped_after: Option<Duration>,
}

impl Tried {
    /// What a refusal adds about the other ways (nothing when none was checked).
    fn words(&self) -> String {
        match (self.checked, self.stopped_after) {
            (0, _) => String::new(),
            (k, Some(budget)) => format!(
                " {k} of the {} other ways to this target (other approaches, other orders of motion) {} checked and none is clear; {}, since the search stops after {} s.",
                self.of,
                if k == 1 { "was" } else { "were" },
                match self.of - k {
                    1 => "the last one was not checked".to_owned(),
                    left => format!("the other {left} were not checked"),
                },
                seconds(budget)
            ),
            (k, None) => format!(
                " None of the {k} other ways to this target (other approaches, other orders of motion) is clear either."
            ),
        }
    }
}

/// A duration in seconds as the panel says it: whole seconds without a decimal ("8"), else
/// to a tenth ("0.2").
fn seconds(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s.fract() == 0.0 {
        format!("{s:.0}")
    } else {
        format!("{s:.1}")
    }
}

/// A route check's outcome: the motion to send (or the planned one's refusal), and the way
/// taken when it is not the planned one.
pub(super) struct Checked {
    /// The checked motion: the way taken, or the planned way when none is clear.
    pub motion: CheckedMotion,
    /// The other way taken, when the planned one was refused and this one is clear.
    pub taken: Option<ClearPlan>,
    /// How far the search for another way went.
    pub others: Tried,
}

/// How far the search for another way has come, shared with its thread.
#[derive(Default)]
struct Progress {
    tried: AtomicUsize,
    of: AtomicUsize,
    cancelled: AtomicBool,
}

/// A route being checked, with what the panel needs to send it.
pub(super) struct RouteCheck {
    job: Job<Checked>,
    progress: Arc<Progress>,
    /// The planned way.
    pub planned: ClearPlan,
    /// The isocenter's distance from the target when "Move to target" was pressed, metres.
    pub start_distance_m: f64,
}

impl RouteCheck {
    /// Starts the check of `pending` (the planned way) on its own thread, and when the room
    /// refuses it (a collision, located), the other ways `search` finds.
    fn spawn(
        pending: PendingCheck,
        planned: ClearPlan,
        search: Option<Search>,
        start_distance_m: f64,
    ) -> Result<Self, String> {
        let progress = Arc::new(Progress::default());
        let (shared, way) = (progress.clone(), planned.clone());
        let job = Job::spawn("route-check", move || {
            let motion = pending.run();
            let collides = motion.refusal().is_some_and(|r| !r.cells_m.is_empty());
            match search.filter(|_| collides) {
                Some(search) => match search.run(&way, &shared) {
                    (Some((taken, checked)), others) => Checked {
                        motion: checked,
                        taken: Some(taken),
                        others,
                    },
                    (None, others) => Checked {
                        motion,
                        taken: None,
                        others,
                    },
                },
                None => Checked {
                    motion,
                    taken: None,
                    others: Tried::default(),
                },
            }
        })
        .map_err(|e| format!("the route check could not be started: {e}"))?;
        Ok(Self {
            job,
            progress,
            planned,
            start_distance_m,
        })
    }

    /// True once the check is done (its outcome is kept for [`Self::poll`]).
    pub fn ready(&mut self) -> bool {
        self.job.ready()
    }

    /// The outcome, once the check is done.
    pub fn poll(&mut self) -> Option<Result<Checked, String>> {
        Some(self.job.take()?.map_err(|_| ENDED.into()))
    }

    /// Waits for the outcome.
    pub fn wait(&mut self) -> Result<Checked, String> {
        self.job.wait().map_err(|_| ENDED.into())
    }
}

impl Drop for RouteCheck {
    /// A check dropped (Stop pressed, the panel reset) checks no further ways.
    fn drop(&mut self) {
        self.progress.cancelled.store(true, Ordering::Relaxed);
    }
}

/// What the panel says when the check's thread ended without a verdict (it panicked).
const ENDED: &str = "Not sent: the collision check of the route ended without a verdict";
