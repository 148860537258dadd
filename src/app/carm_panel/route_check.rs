//! "Move to target"'s collision check, on a named background thread: the check of a route
//! through a dense room cloud takes a few hundred milliseconds, and the console keeps drawing
//! the cameras and the room meanwhile, with "Checking the route" under the button. The driver's
//! interlocks decide whether the check still stands when it comes back
//! ([`crate::carm::driver::interlock`]); the panel only carries it there.

use std::sync::mpsc::{Receiver, TryRecvError, sync_channel};

use crate::carm::SuiteState;
use crate::carm::driver::{CheckedMotion, PendingCheck};
use crate::vtr::approach::Order;

/// A route being checked, with what the panel needs to send it.
pub(super) struct RouteCheck {
    rx: Receiver<CheckedMotion>,
    /// The check's outcome, once taken from the thread and not yet sent.
    done: Option<Result<CheckedMotion, String>>,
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
        let (tx, rx) = sync_channel(1);
        std::thread::Builder::new()
            .name("route-check".into())
            .spawn(move || {
                // The panel may have dropped the check (Stop, a new target): nobody waits.
                let _ = tx.send(pending.run());
            })
            .map_err(|e| format!("the route check could not be started: {e}"))?;
        Ok(Self {
            rx,
            done: None,
            order,
            route,
            start_distance_m,
        })
    }

    /// True once the check is done (its outcome is kept for [`Self::poll`]).
    pub fn ready(&mut self) -> bool {
        if self.done.is_none() {
            self.done = match self.rx.try_recv() {
                Ok(c) => Some(Ok(c)),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => Some(Err(ENDED.into())),
            };
        }
        self.done.is_some()
    }

    /// The checked motion, once the check is done.
    pub fn poll(&mut self) -> Option<Result<CheckedMotion, String>> {
        self.ready();
        self.done.take()
    }

    /// Waits for the checked motion.
    pub fn wait(&mut self) -> Result<CheckedMotion, String> {
        match self.done.take() {
            Some(d) => d,
            None => self.rx.recv().map_err(|_| ENDED.into()),
        }
    }
}

/// What the panel says when the check's thread ended without a verdict (it panicked).
const ENDED: &str = "Not sent: the collision check of the route ended without a verdict";
