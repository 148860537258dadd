//! The in-process simulated controller as a [`CArmDriver`]: [`MotionSim`] advanced by a named
//! thread in real time (optionally sped up), publishing states to bounded subscriber channels.
//! For deterministic use (tests, the console's scripted runs) step it by hand with
//! [`SimDriver::manual`] and [`SimDriver::advance`].

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::motion::MotionSim;
use super::{
    CArmDriver, CArmState, DriverError, JointLimit, MoveRequest, TrajectoryRequest, resolve_targets,
};

struct Shared {
    sim: MotionSim,
    subscribers: Vec<SyncSender<CArmState>>,
    running: bool,
}

impl Shared {
    fn publish(&mut self) {
        let s = self.sim.state();
        self.subscribers.retain(|tx| {
            !matches!(
                tx.try_send(s.clone()),
                Err(std::sync::mpsc::TrySendError::Disconnected(_))
            )
        });
    }
}

/// Advances a manual [`SimDriver`] from another owner.
#[derive(Clone)]
pub struct SimClock {
    shared: Arc<Mutex<Shared>>,
}

impl SimClock {
    /// Advances the simulator by `dt` seconds (in steps of at most 10 ms) and publishes a state.
    pub fn advance(&self, dt: f64) {
        if let Ok(mut s) = self.shared.lock() {
            let mut left = dt;
            while left > 1e-12 {
                let h = left.min(0.01);
                s.sim.step(h);
                left -= h;
            }
            s.publish();
        }
    }
}

/// The simulated controller.
pub struct SimDriver {
    shared: Arc<Mutex<Shared>>,
    limits: Vec<JointLimit>,
    thread: Option<std::thread::JoinHandle<()>>,
    label: String,
}

impl SimDriver {
    /// A simulator stepped by its own thread, `time_scale` times faster than real time.
    pub fn threaded(limits: Vec<JointLimit>, start: Vec<f64>, time_scale: f64) -> Self {
        let mut d = Self::manual(limits, start);
        d.label = if time_scale == 1.0 {
            "simulator".into()
        } else {
            format!("simulator ({time_scale}x)")
        };
        let shared = d.shared.clone();
        let handle = std::thread::Builder::new()
            .name("carm-sim".into())
            .spawn(move || {
                let period = Duration::from_millis(10);
                let mut last = Instant::now();
                loop {
                    std::thread::sleep(period);
                    let now = Instant::now();
                    let dt = (now - last).as_secs_f64() * time_scale;
                    last = now;
                    let Ok(mut s) = shared.lock() else { return };
                    if !s.running {
                        return;
                    }
                    s.sim.step(dt);
                    s.publish();
                }
            })
            .ok();
        d.thread = handle;
        d
    }

    /// A simulator that moves only when [`SimDriver::advance`] is called.
    pub fn manual(limits: Vec<JointLimit>, start: Vec<f64>) -> Self {
        let sim = MotionSim::new(limits.clone(), start);
        Self {
            shared: Arc::new(Mutex::new(Shared {
                sim,
                subscribers: Vec::new(),
                running: true,
            })),
            limits,
            thread: None,
            label: "simulator".into(),
        }
    }

    /// A handle that advances this simulator from elsewhere (e.g. the UI's clock).
    pub fn clock(&self) -> SimClock {
        SimClock {
            shared: self.shared.clone(),
        }
    }

    /// Advances a manual simulator by `dt` seconds (in steps of at most 10 ms).
    pub fn advance(&self, dt: f64) {
        self.clock().advance(dt);
    }

    /// A controlled stop with a reason (used by the TCP server's watchdog).
    pub fn stop_because(&self, reason: &str) {
        if let Ok(mut s) = self.shared.lock() {
            s.sim.stop(reason);
        }
    }

    fn with<R>(&self, f: impl FnOnce(&mut Shared) -> R) -> Result<R, DriverError> {
        self.shared
            .lock()
            .map(|mut s| f(&mut s))
            .map_err(|_| DriverError::Link("the simulator thread failed".into()))
    }
}

impl Drop for SimDriver {
    fn drop(&mut self) {
        if let Ok(mut s) = self.shared.lock() {
            s.running = false;
        }
        if let Some(h) = self.thread.take() {
            h.join().ok();
        }
    }
}

impl CArmDriver for SimDriver {
    fn describe(&self) -> String {
        self.label.clone()
    }

    fn joints(&self) -> &[JointLimit] {
        &self.limits
    }

    fn state(&self) -> CArmState {
        self.with(|s| s.sim.state()).unwrap_or_default()
    }

    fn move_to(&mut self, req: &MoveRequest) -> Result<u64, DriverError> {
        let limits = self.limits.clone();
        self.with(|s| {
            let goal = resolve_targets(&limits, &s.sim.state().positions, &req.targets)?;
            Ok(s.sim.start_move(goal))
        })?
    }

    fn run_trajectory(&mut self, req: &TrajectoryRequest) -> Result<u64, DriverError> {
        let limits = self.limits.clone();
        self.with(|s| {
            let mut prev = s.sim.state().positions;
            let mut points = Vec::new();
            for w in &req.waypoints {
                let p = resolve_targets(&limits, &prev, w)?;
                prev = p.clone();
                points.push(p);
            }
            s.sim.start_trajectory(req.times_s.clone(), points)
        })?
    }

    fn stop(&mut self) -> Result<(), DriverError> {
        self.with(|s| s.sim.stop("stopped by the operator"))
    }

    fn subscribe(&mut self) -> Receiver<CArmState> {
        let (tx, rx) = sync_channel(64);
        if let Ok(mut s) = self.shared.lock() {
            s.subscribers.push(tx);
        }
        rx
    }
}
