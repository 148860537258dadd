//! "Move to target": the plan's motion for the driver, and its collision check, on a named
//! background thread: the check of a route through a dense room cloud takes a few hundred
//! milliseconds, and the console keeps drawing the cameras and the room meanwhile, with
//! "Checking the route" under the button. The driver's interlocks decide whether the check still
//! stands when it comes back ([`crate::carm::driver::interlock`]); the panel only carries it
//! there, and sends it unless a hold came up meanwhile.

use super::{CArmPanel, MoveStatus};
use crate::carm::SuiteState;
use crate::carm::driver::{
    CArmDriver, CheckedMotion, JointLimit, Motion, MoveRequest, PendingCheck, TrajectoryRequest,
};
use crate::util::job::Job;
use crate::vtr::approach::{self, Order};

impl CArmPanel {
    /// Starts the move to the planned position: plans it, and checks its route against the room
    /// on a background thread ([`MoveStatus::Checking`]); [`Self::tick`] sends it when the
    /// check is done ([`Self::finish_route_check`] waits for it instead).
    pub fn move_to_target(&mut self) {
        if self.checking.is_some() {
            return;
        }
        self.replan();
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
        // The order of motion that keeps the C-arm clear of the table; the collision hook
        // checks the route against the room before the driver takes it.
        let approach::ClearPlan {
            plan, order, route, ..
        } = planned;
        let motion = self.motion_for(&plan.state, order, &route);
        let started = self
            .driver
            .prepare(motion)
            .map_err(|e| e.to_string())
            .and_then(|p| RouteCheck::spawn(p, order, route.clone(), start_distance_m));
        match started {
            Ok(check) => {
                self.checking = Some(check);
                self.status = MoveStatus::Checking;
            }
            Err(why) => {
                self.last_route = Some((order, route));
                self.status = MoveStatus::Refused(why);
            }
        }
    }

    /// The driver's motion for a planned route: one move when all joints go together, else a
    /// trajectory through the route's waypoints, each leg at a share of the joints' speeds.
    fn motion_for(&self, to: &SuiteState, order: Order, route: &[SuiteState]) -> Motion {
        let names = self.suite.joint_names();
        if order == Order::Together {
            let targets = names.into_iter().zip(self.suite.flatten(to)).collect();
            return Motion::Move(MoveRequest {
                targets,
                override_collision: false,
            });
        }
        // Each joint's velocity limit as the driver states it (the suite's where it names none),
        // in the suite's order.
        let own = JointLimit::of_suite(&self.suite);
        let velocity: Vec<f64> = own
            .iter()
            .map(|o| {
                let stated = self.driver.joints().iter().find(|j| j.name == o.name);
                stated.map_or(o.velocity, |j| j.velocity)
            })
            .collect();
        let times = approach::leg_times(route, &velocity, approach::LEG_VELOCITY_SHARE);
        Motion::Trajectory(TrajectoryRequest {
            times_s: times[1..].to_vec(),
            waypoints: route[1..]
                .iter()
                .map(|s| names.iter().cloned().zip(self.suite.flatten(s)).collect())
                .collect(),
            override_collision: false,
        })
    }

    /// True while "Move to target"'s route is being checked.
    pub fn is_checking(&self) -> bool {
        self.checking.is_some()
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

    /// Sends a checked route through the interlocks (unless a hold came up meanwhile).
    pub(super) fn send_route(&mut self, check: RouteCheck, done: Result<CheckedMotion, String>) {
        let RouteCheck {
            order,
            route,
            start_distance_m,
            ..
        } = check;
        self.last_route = Some((order, route));
        if let Some(why) = &self.hold {
            self.status = MoveStatus::Refused(format!("Not sent: {why}"));
            return;
        }
        let refusal = done.as_ref().ok().and_then(|c| c.refusal().cloned());
        let sent = done.and_then(|c| self.driver.send_checked(c).map_err(|e| e.to_string()));
        match sent {
            Ok(id) => {
                self.console_stop = false;
                self.status = MoveStatus::Moving {
                    id,
                    start_distance_m,
                };
                self.move_sent_at = Some(std::time::Instant::now());
                self.moved_s = 0.0;
            }
            Err(why) => {
                // Shown only when the refusal stands as checked (the driver may have checked
                // again).
                let located = refusal.filter(|r| why.ends_with(&r.reason));
                self.status = MoveStatus::Refused(why);
                self.show_where(located);
            }
        }
    }
}

/// A route being checked, with what the panel needs to send it.
pub(super) struct RouteCheck {
    job: Job<CheckedMotion>,
    /// The route's order of motion.
    pub order: Order,
    /// Its waypoints, from the state it starts at.
    pub route: Vec<SuiteState>,
    /// The isocenter's distance from the target when "Move to target" was pressed, metres.
    pub start_distance_m: f64,
}

impl RouteCheck {
    /// Starts the check of `pending` on its own thread.
    pub fn spawn(
        pending: PendingCheck,
        order: Order,
        route: Vec<SuiteState>,
        start_distance_m: f64,
    ) -> Result<Self, String> {
        let job = Job::spawn("route-check", move || pending.run())
            .map_err(|e| format!("the route check could not be started: {e}"))?;
        Ok(Self {
            job,
            order,
            route,
            start_distance_m,
        })
    }

    /// True once the check is done (its outcome is kept for [`Self::poll`]).
    pub fn ready(&mut self) -> bool {
        self.job.ready()
    }

    /// The checked motion, once the check is done.
    pub fn poll(&mut self) -> Option<Result<CheckedMotion, String>> {
        Some(self.job.take()?.map_err(|_| ENDED.into()))
    }

    /// Waits for the checked motion.
    pub fn wait(&mut self) -> Result<CheckedMotion, String> {
        self.job.wait().map_err(|_| ENDED.into())
    }
}

/// What the panel says when the check's thread ended without a verdict (it panicked).
const ENDED: &str = "Not sent: the collision check of the route ended without a verdict";
