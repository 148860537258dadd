//! Positioning: the joint values that put the isocenter on a target, within the limits.
//!
//! The target is a point on the patient, who lies on the table: moving the table moves the target
//! with it. The planner sets the protocol's joints (propeller, roll, SID) to the protocol's start,
//! keeps the C-arm's `orientation_link` as at home (so the propeller axis stays along the table),
//! and solves for the positioning joints of the C-arm and the table with damped least squares
//! (Levenberg–Marquardt) inside the joint limits. Table motion costs more than C-arm motion: the
//! patient moves only when the C-arm alone cannot reach.
//!
//! A target that cannot be reached is refused with the limiting joint and by how much: the solve
//! is repeated with the limits opened, and the joint that then leaves its range furthest names the
//! limit ("table_height: 0.040 m below its lower limit").

use nalgebra::{DMatrix, DVector, Isometry3, Point3, UnitQuaternion};

use super::protocol::Protocol;
use super::system::{Suite, SuiteState};

/// The planner's tolerances and weights.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    /// The largest isocenter error accepted, metres.
    pub tolerance_m: f64,
    /// The cost of moving the table relative to moving the C-arm (per unit).
    pub table_weight: f64,
    /// Whether the table may move at all.
    pub allow_table: bool,
    /// Whether the C-arm's positioning joints may move.
    pub allow_carm: bool,
    /// The C's orientation turned about the vertical from its home orientation, radians: 0
    /// keeps the C's back toward the stand (the approach from the table's head end), ±90°
    /// brings the C in from the patient's side.
    pub approach_yaw_rad: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            tolerance_m: 5e-4,
            table_weight: 3.0,
            allow_table: true,
            allow_carm: true,
            approach_yaw_rad: 0.0,
        }
    }
}

/// Why a target was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A joint would have to leave its range.
    #[error(
        "target unreachable: {joint} would need {amount} {direction} its {which} limit ({limit})"
    )]
    Limit {
        /// The limiting joint.
        joint: String,
        /// How far past the limit, with its unit.
        amount: String,
        /// "below" or "above".
        direction: &'static str,
        /// "lower" or "upper".
        which: &'static str,
        /// The limit value, with its unit.
        limit: String,
        /// How far past, SI units (positive).
        excess: f64,
    },
    /// No joint configuration reaches the target even with the limits opened.
    #[error("target unreachable: out of the system's reach by {distance_m:.3} m")]
    OutOfReach {
        /// Remaining distance.
        distance_m: f64,
    },
    /// The protocol names a joint the system does not have.
    #[error("protocol '{protocol}' moves joint '{joint}', which this system does not have")]
    UnknownJoint {
        /// The protocol.
        protocol: String,
        /// The joint.
        joint: String,
    },
    /// The protocol's trajectory leaves a joint's range.
    #[error("protocol '{protocol}' takes {joint} to {value}, outside its range {range}")]
    ProtocolOutOfRange {
        /// The protocol.
        protocol: String,
        /// The joint.
        joint: String,
        /// The value.
        value: String,
        /// The range.
        range: String,
    },
}

/// A planned position.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The joint values to move to.
    pub state: SuiteState,
    /// The remaining isocenter error, metres.
    pub error_m: f64,
    /// The target's room position after the move (it moves with the table).
    pub target_after: Point3<f64>,
}

struct Var {
    table: bool,
    slot: usize,
    lo: f64,
    hi: f64,
    weight: f64,
}

fn fmt_value(angular: bool, v: f64) -> String {
    if angular {
        format!("{:.1}°", v.to_degrees())
    } else {
        format!("{v:.3} m")
    }
}

/// Applies the protocol's start values and checks its whole trajectory against the limits.
pub fn apply_protocol_start(
    suite: &Suite,
    state: &mut SuiteState,
    protocol: &Protocol,
) -> Result<(), PlanError> {
    for (joint, values) in &protocol.joints {
        let j = suite.joint(joint).ok_or_else(|| PlanError::UnknownJoint {
            protocol: protocol.name.clone(),
            joint: joint.clone(),
        })?;
        for v in values {
            if j.clamp(*v) != *v {
                return Err(PlanError::ProtocolOutOfRange {
                    protocol: protocol.name.clone(),
                    joint: joint.clone(),
                    value: fmt_value(j.is_angular(), *v),
                    range: format!(
                        "{} to {}",
                        fmt_value(j.is_angular(), j.lower),
                        fmt_value(j.is_angular(), j.upper)
                    ),
                });
            }
        }
        suite.set(state, joint, values[0]);
    }
    Ok(())
}

/// Plans the move that puts the isocenter on `target` (room frame, at the `current` table state)
/// for `protocol`.
pub fn plan(
    suite: &Suite,
    current: &SuiteState,
    target: Point3<f64>,
    protocol: &Protocol,
    opts: &PlanOptions,
) -> Result<Plan, PlanError> {
    let mut start = current.clone();
    apply_protocol_start(suite, &mut start, protocol)?;
    let mut vars = Vec::new();
    if opts.allow_carm {
        for &slot in &suite.carm.positioning {
            let j = suite.carm.robot.movable_joint(slot);
            vars.push(Var {
                table: false,
                slot,
                lo: j.lower,
                hi: j.upper,
                weight: 1.0,
            });
        }
    }
    if opts.allow_table {
        for &slot in &suite.table.positioning {
            let j = suite.table.robot.movable_joint(slot);
            vars.push(Var {
                table: true,
                slot,
                lo: j.lower,
                hi: j.upper,
                weight: opts.table_weight,
            });
        }
    }
    let home_pose = suite.pose(&suite.home());
    let home_orientation = suite.carm.orientation_link.map(|l| {
        UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), opts.approach_yaw_rad)
            * home_pose.carm[l].rotation
    });
    let now_pose = suite.pose(current);
    let surface_now = suite
        .patient_surface(&now_pose)
        .unwrap_or_else(Isometry3::identity);
    let target_on_table = surface_now.inverse() * target;

    let problem = Problem {
        suite,
        vars: &vars,
        home_orientation,
        target_on_table,
    };
    // Try from the current state and from home; keep the best.
    let mut best: Option<(SuiteState, f64)> = None;
    let mut seeds = vec![
        start.clone(),
        with_protocol(suite, &suite.home(), protocol, &start),
    ];
    if opts.approach_yaw_rad != 0.0 {
        // Turned from the base: the whole arm swings toward the side.
        for s in seeds.clone() {
            let mut turned = s;
            let yaw = suite.get(&turned, "base_yaw").unwrap_or(0.0) + opts.approach_yaw_rad;
            suite.set(&mut turned, "base_yaw", yaw);
            seeds.push(turned);
        }
    }
    for seed in seeds {
        let (s, err) = problem.solve(seed, false);
        if best.as_ref().is_none_or(|b| err < b.1) {
            best = Some((s, err));
        }
        if err < opts.tolerance_m {
            break;
        }
    }
    let (state, error_m) = best.unwrap_or((start.clone(), f64::INFINITY));
    if error_m < opts.tolerance_m {
        let target_after = problem.target_room(&state);
        return Ok(Plan {
            state,
            error_m,
            target_after,
        });
    }
    // Unreachable: find the limiting joint by solving with the limits opened.
    let (relaxed, relaxed_err) = problem.solve(start, true);
    let mut worst: Option<(usize, f64)> = None;
    for (i, v) in vars.iter().enumerate() {
        let q = problem.get(&relaxed, v);
        let excess = if q < v.lo {
            v.lo - q
        } else if q > v.hi {
            q - v.hi
        } else {
            0.0
        };
        let range = v.hi - v.lo;
        if excess > 1e-6 && worst.is_none_or(|(_, e)| excess / range > e) {
            worst = Some((i, excess / range));
        }
    }
    match (worst, relaxed_err < opts.tolerance_m * 4.0) {
        (Some((i, _)), true) => {
            let v = &vars[i];
            let robot = if v.table {
                &suite.table.robot
            } else {
                &suite.carm.robot
            };
            let j = robot.movable_joint(v.slot);
            let q = problem.get(&relaxed, v);
            let below = q < v.lo;
            let excess = if below { v.lo - q } else { q - v.hi };
            Err(PlanError::Limit {
                joint: j.name.clone(),
                amount: fmt_value(j.is_angular(), excess),
                direction: if below { "below" } else { "above" },
                which: if below { "lower" } else { "upper" },
                limit: fmt_value(j.is_angular(), if below { v.lo } else { v.hi }),
                excess,
            })
        }
        _ => Err(PlanError::OutOfReach {
            distance_m: error_m,
        }),
    }
}

fn with_protocol(
    suite: &Suite,
    base: &SuiteState,
    protocol: &Protocol,
    fallback: &SuiteState,
) -> SuiteState {
    let mut s = base.clone();
    if apply_protocol_start(suite, &mut s, protocol).is_err() {
        return fallback.clone();
    }
    s
}

struct Problem<'a> {
    suite: &'a Suite,
    vars: &'a [Var],
    home_orientation: Option<UnitQuaternion<f64>>,
    target_on_table: Point3<f64>,
}

impl Problem<'_> {
    fn get(&self, s: &SuiteState, v: &Var) -> f64 {
        if v.table {
            s.table[v.slot]
        } else {
            s.carm[v.slot]
        }
    }

    fn set(&self, s: &mut SuiteState, v: &Var, q: f64) {
        if v.table {
            s.table[v.slot] = q;
        } else {
            s.carm[v.slot] = q;
        }
    }

    fn target_room(&self, s: &SuiteState) -> Point3<f64> {
        let pose = self.suite.pose(s);
        self.suite
            .patient_surface(&pose)
            .unwrap_or_else(Isometry3::identity)
            * self.target_on_table
    }

    /// Position error (3) and orientation error (3, scaled to metres at 0.5 m).
    fn residual(&self, s: &SuiteState) -> DVector<f64> {
        let pose = self.suite.pose(s);
        let iso = self
            .suite
            .beam(&pose)
            .map_or(Point3::origin(), |b| b.isocenter);
        let target = self
            .suite
            .patient_surface(&pose)
            .unwrap_or_else(Isometry3::identity)
            * self.target_on_table;
        let d = iso - target;
        let mut r = DVector::zeros(6);
        r[0] = d.x;
        r[1] = d.y;
        r[2] = d.z;
        if let (Some(home), Some(link)) = (self.home_orientation, self.suite.carm.orientation_link)
        {
            let err = (pose.carm[link].rotation * home.inverse()).scaled_axis() * 0.5;
            r[3] = err.x;
            r[4] = err.y;
            r[5] = err.z;
        }
        r
    }

    /// Levenberg–Marquardt with box constraints (or with them opened when `relaxed`).
    fn solve(&self, mut s: SuiteState, relaxed: bool) -> (SuiteState, f64) {
        let n = self.vars.len();
        if n == 0 {
            let r = self.residual(&s);
            return (s, r.rows(0, 3).norm());
        }
        let bounds = |v: &Var| {
            if relaxed {
                let w = (v.hi - v.lo).max(0.1);
                (v.lo - 2.0 * w, v.hi + 2.0 * w)
            } else {
                (v.lo, v.hi)
            }
        };
        let mut lambda = 1e-3;
        let mut r = self.residual(&s);
        let mut cost = r.norm_squared();
        for _ in 0..200 {
            let mut jac = DMatrix::zeros(6, n);
            for (i, v) in self.vars.iter().enumerate() {
                let q = self.get(&s, v);
                let h = 1e-6;
                let mut sp = s.clone();
                self.set(&mut sp, v, q + h);
                let rp = self.residual(&sp);
                // Column scaling by the weight: the step minimises the weighted joint motion.
                jac.set_column(i, &((rp - &r) / h / v.weight.sqrt()));
            }
            let jt = jac.transpose();
            let mut improved = false;
            for _ in 0..12 {
                let mut a = &jt * &jac;
                for k in 0..n {
                    a[(k, k)] += lambda * (1.0 + a[(k, k)]);
                }
                let Some(step) = a.lu().solve(&(-&jt * &r)) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut trial = s.clone();
                for (i, v) in self.vars.iter().enumerate() {
                    let (lo, hi) = bounds(v);
                    let q = self.get(&s, v) + step[i] / v.weight.sqrt();
                    self.set(&mut trial, v, q.clamp(lo, hi));
                }
                let rt = self.residual(&trial);
                let ct = rt.norm_squared();
                if ct < cost {
                    s = trial;
                    r = rt;
                    cost = ct;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved || cost < 1e-14 {
                break;
            }
        }
        let pos_err = r.rows(0, 3).norm();
        let ori_err = r.rows(3, 3).norm();
        (s, pos_err + ori_err)
    }
}
