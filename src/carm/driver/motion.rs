//! The simulated controller's motion: per-joint velocity and acceleration limits, point-to-point
//! moves that arrive together, timed trajectories, and controlled stops. Deterministic: it advances
//! only when stepped.

use super::{CArmState, DriverError, JointLimit};

enum Motion {
    Idle,
    Point {
        id: u64,
        goal: Vec<f64>,
        duration: f64,
        start: Vec<f64>,
        t: f64,
    },
    Trajectory {
        id: u64,
        times: Vec<f64>,
        points: Vec<Vec<f64>>,
        t: f64,
    },
    Stopping,
}

/// The simulated joints.
pub struct MotionSim {
    limits: Vec<JointLimit>,
    q: Vec<f64>,
    v: Vec<f64>,
    motion: Motion,
    next_id: u64,
    t: f64,
    seq: u64,
    arrived: Option<u64>,
    fault: Option<String>,
}

/// The duration of a rest-to-rest move of distance `d` with limits `v`, `a` (trapezoid).
fn trapezoid_time(d: f64, v: f64, a: f64) -> f64 {
    let d = d.abs();
    if d < 1e-12 {
        return 0.0;
    }
    if d <= v * v / a {
        2.0 * (d / a).sqrt()
    } else {
        d / v + v / a
    }
}

/// Position fraction at time `t` of a trapezoid scaled to last `total` (same accel fraction).
fn trapezoid_fraction(t: f64, total: f64) -> f64 {
    if total <= 0.0 {
        return 1.0;
    }
    // A symmetric profile with accel phase = 1/4 of the time: s(τ) piecewise.
    let tau = (t / total).clamp(0.0, 1.0);
    let ta = 0.25;
    let vmax = 1.0 / (1.0 - ta);
    if tau < ta {
        0.5 * vmax / ta * tau * tau
    } else if tau > 1.0 - ta {
        1.0 - 0.5 * vmax / ta * (1.0 - tau) * (1.0 - tau)
    } else {
        0.5 * vmax * ta + vmax * (tau - ta)
    }
}

impl MotionSim {
    /// Joints at the given positions, at rest.
    pub fn new(limits: Vec<JointLimit>, start: Vec<f64>) -> Self {
        let n = limits.len();
        let mut q = start;
        q.resize(n, 0.0);
        Self {
            limits,
            q,
            v: vec![0.0; n],
            motion: Motion::Idle,
            next_id: 1,
            t: 0.0,
            seq: 0,
            arrived: None,
            fault: None,
        }
    }

    /// The joints.
    pub fn limits(&self) -> &[JointLimit] {
        &self.limits
    }

    /// Starts a point-to-point move (all joints arrive together). Targets must be checked.
    pub fn start_move(&mut self, goal: Vec<f64>) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        // The slowest joint sets the duration; the profile shape keeps each joint within its limits
        // (the shape's peak velocity is 4/3 of the mean, its acceleration within 16/3 d / T²).
        let mut duration: f64 = 0.0;
        for (i, l) in self.limits.iter().enumerate() {
            let d = (goal[i] - self.q[i]).abs();
            let t_v = d * (4.0 / 3.0) / l.velocity.max(1e-9);
            let t_a = (d * 16.0 / 3.0 / l.acceleration.max(1e-9)).sqrt();
            duration = duration
                .max(trapezoid_time(d, l.velocity, l.acceleration))
                .max(t_v)
                .max(t_a);
        }
        self.fault = None;
        self.motion = Motion::Point {
            id,
            goal,
            duration,
            start: self.q.clone(),
            t: 0.0,
        };
        id
    }

    /// Starts a timed trajectory; refuses one that would exceed a velocity limit.
    pub fn start_trajectory(
        &mut self,
        times: Vec<f64>,
        points: Vec<Vec<f64>>,
    ) -> Result<u64, DriverError> {
        if times.len() != points.len() || times.is_empty() {
            return Err(DriverError::BadRequest(
                "a trajectory needs one waypoint per time".into(),
            ));
        }
        if times[0] < 0.0 || times.windows(2).any(|w| w[1] <= w[0]) {
            return Err(DriverError::BadRequest(
                "trajectory times must be non-negative and increasing".into(),
            ));
        }
        let mut prev = (0.0, self.q.clone());
        for (t, p) in times.iter().zip(&points) {
            let dt = t - prev.0;
            for (i, l) in self.limits.iter().enumerate() {
                let d = (p[i] - prev.1[i]).abs();
                if dt <= 0.0 && d > 1e-9 {
                    return Err(DriverError::BadRequest(format!(
                        "{} must move at t = 0",
                        l.name
                    )));
                }
                if dt > 0.0 && d / dt > l.velocity * 1.0001 {
                    return Err(DriverError::BadRequest(format!(
                        "{} would move at {:.3}/s, above its limit {:.3}/s",
                        l.name,
                        d / dt,
                        l.velocity
                    )));
                }
            }
            prev = (*t, p.clone());
        }
        let id = self.next_id;
        self.next_id += 1;
        self.fault = None;
        // The trajectory starts from where the joints are now.
        let mut all_times = vec![0.0];
        let mut all_points = vec![self.q.clone()];
        for (t, p) in times.into_iter().zip(points) {
            if t > 0.0 {
                all_times.push(t);
                all_points.push(p);
            }
        }
        self.motion = Motion::Trajectory {
            id,
            times: all_times,
            points: all_points,
            t: 0.0,
        };
        Ok(id)
    }

    /// A controlled stop; `reason` is reported as the fault.
    pub fn stop(&mut self, reason: &str) {
        if !matches!(self.motion, Motion::Idle) {
            self.motion = Motion::Stopping;
            self.fault = Some(reason.to_owned());
        }
    }

    /// Advances by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        self.t += dt;
        self.seq += 1;
        let prev = self.q.clone();
        match &mut self.motion {
            Motion::Idle => {}
            Motion::Point {
                id,
                goal,
                duration,
                start,
                t,
            } => {
                *t += dt;
                let f = trapezoid_fraction(*t, *duration);
                for i in 0..self.q.len() {
                    self.q[i] = start[i] + (goal[i] - start[i]) * f;
                }
                if *t >= *duration {
                    self.q.clone_from(goal);
                    self.arrived = Some(*id);
                    self.motion = Motion::Idle;
                }
            }
            Motion::Trajectory {
                id,
                times,
                points,
                t,
            } => {
                *t += dt;
                let end = *times.last().unwrap_or(&0.0);
                let k = times
                    .iter()
                    .rposition(|x| *x <= *t)
                    .unwrap_or(0)
                    .min(times.len() - 1);
                let next = (k + 1).min(times.len() - 1);
                let span = times[next] - times[k];
                let a = if span > 0.0 {
                    ((*t - times[k]) / span).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                for (q, (p0, p1)) in self.q.iter_mut().zip(points[k].iter().zip(&points[next])) {
                    *q = p0 + (p1 - p0) * a;
                }
                if *t >= end {
                    self.arrived = Some(*id);
                    self.motion = Motion::Idle;
                }
            }
            Motion::Stopping => {
                let mut all_stopped = true;
                for (i, l) in self.limits.iter().enumerate() {
                    let v = self.v[i];
                    let dv = l.acceleration * dt;
                    let nv = if v.abs() <= dv {
                        0.0
                    } else {
                        v - dv * v.signum()
                    };
                    self.q[i] += 0.5 * (v + nv) * dt;
                    self.v[i] = nv;
                    if nv != 0.0 {
                        all_stopped = false;
                    }
                }
                if all_stopped {
                    self.motion = Motion::Idle;
                }
            }
        }
        if !matches!(self.motion, Motion::Stopping) && dt > 0.0 {
            for (v, (q, p)) in self.v.iter_mut().zip(self.q.iter().zip(&prev)) {
                *v = (q - p) / dt;
            }
        }
        for (q, l) in self.q.iter_mut().zip(&self.limits) {
            *q = q.clamp(l.lower, l.upper);
        }
    }

    /// The state now.
    pub fn state(&self) -> CArmState {
        let move_id = match &self.motion {
            Motion::Point { id, .. } | Motion::Trajectory { id, .. } => Some(*id),
            _ => None,
        };
        CArmState {
            seq: self.seq,
            t_s: self.t,
            positions: self.q.clone(),
            moving: !matches!(self.motion, Motion::Idle),
            move_id,
            arrived: self.arrived,
            fault: self.fault.clone(),
        }
    }

    /// Current velocities.
    pub fn velocities(&self) -> &[f64] {
        &self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Vec<JointLimit> {
        vec![
            JointLimit {
                name: "a".into(),
                lower: -3.0,
                upper: 3.0,
                velocity: 0.25,
                acceleration: 0.5,
            },
            JointLimit {
                name: "b".into(),
                lower: 0.0,
                upper: 1.0,
                velocity: 0.1,
                acceleration: 0.2,
            },
        ]
    }

    #[test]
    fn a_move_takes_real_time_respects_limits_and_arrives() {
        let mut m = MotionSim::new(limits(), vec![0.0, 0.5]);
        let id = m.start_move(vec![1.0, 0.6]);
        let dt = 0.01;
        let mut t = 0.0;
        let mut max_v: f64 = 0.0;
        while m.state().moving {
            m.step(dt);
            t += dt;
            max_v = max_v.max(m.velocities()[0].abs());
            assert!(t < 100.0);
        }
        assert_eq!(m.state().arrived, Some(id));
        assert!((m.state().positions[0] - 1.0).abs() < 1e-9);
        assert!(t >= 1.0 / 0.25, "1 rad at 0.25 rad/s took only {t} s");
        assert!(max_v <= 0.25 * 1.01, "peak velocity {max_v}");
    }

    #[test]
    fn stop_decelerates_and_reports() {
        let mut m = MotionSim::new(limits(), vec![0.0, 0.5]);
        m.start_move(vec![2.0, 0.5]);
        for _ in 0..300 {
            m.step(0.01);
        }
        m.stop("stopped by the operator");
        for _ in 0..200 {
            m.step(0.01);
        }
        let s = m.state();
        assert!(!s.moving);
        assert_eq!(s.fault.as_deref(), Some("stopped by the operator"));
        assert!(s.positions[0] < 2.0);
    }

    #[test]
    fn a_too_fast_trajectory_is_refused() {
        let mut m = MotionSim::new(limits(), vec![0.0, 0.5]);
        let err = m
            .start_trajectory(vec![1.0], vec![vec![1.0, 0.5]])
            .unwrap_err();
        assert!(err.to_string().contains("above its limit"), "{err}");
        assert!(m.start_trajectory(vec![5.0], vec![vec![1.0, 0.5]]).is_ok());
    }
}
