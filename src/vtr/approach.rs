//! The move's approach: which way the C comes in to a target, and in what order the joints move
//! there, chosen so that the C-arm stays clear of the table ([`TableClearance`]).
//!
//! From the table's head end, the floor C-arm's C (0.9 m in radius, held at its back toward
//! the stand) reaches only so far along the table: for a target at the groin or the wrist, the
//! planner slides the table toward the stand until its head end is in the C. Turned by 15–50°
//! about the vertical, the C's back stands beside the table instead, and the table slides
//! through the C (turned, the C's axes are turned with it: a run's projections are about a
//! turned axis). And moved all at once, the joints can sweep the C through the table's head end
//! on the way to a pose that is itself clear: the C-arm first, then the table, goes round it.
//!
//! [`plan_clear`] keeps the head-end plan when its pose and some order of motion to it
//! ([`clear_route`]) are clear of the table; otherwise it tries the approaches in
//! [`APPROACH_YAWS_DEG`] and, of those whose pose and whole way are clear, keeps the one that
//! stays farthest from the table (stopping at the first that keeps 8 cm). Neither
//! sees the patient, the drapes or the room: the collision hook checks the route against the
//! room as the cameras see it before it is sent, and refuses it if it must.

use nalgebra::Point3;

use super::clearance::TableClearance;
use crate::carm::plan::{Plan, PlanError, PlanOptions, plan};
use crate::carm::protocol::Protocol;
use crate::carm::system::{Suite, SuiteState};

/// The approaches tried when the one from the table's head end is not clear: the C's
/// orientation turned about the vertical from home, degrees. Measured on the lab and staff
/// scenarios, 20–35° toward +X clears the C's back from the table's head end for the wrist and
/// the groin; the other side needs 40–50°.
pub const APPROACH_YAWS_DEG: [f64; 10] = [
    15.0, 20.0, 25.0, 30.0, 35.0, 40.0, -30.0, -40.0, -45.0, -50.0,
];

/// A turned approach whose route keeps this far from the table ends the search, metres.
const GOOD_ENOUGH_M: f64 = 0.08;

/// How close the model check lets the C-arm come to the table, metres: the collision hook's
/// margin (2 cm) and one voxel of the hook's grid (1 cm), so that a route the model clears is
/// not refused for the table alone.
pub const TABLE_CLEARANCE_M: f64 = 0.03;

/// The share of each joint's velocity limit a staged route's legs are timed for.
pub const LEG_VELOCITY_SHARE: f64 = 0.8;

/// A plan with the approach it was made for and the route to it.
#[derive(Clone, Debug, PartialEq)]
pub struct ClearPlan {
    /// The plan.
    pub plan: Plan,
    /// The approach, radians about the vertical from home.
    pub approach_yaw_rad: f64,
    /// The order of motion.
    pub order: Order,
    /// The route's waypoints, from the state planned from to the plan's.
    pub route: Vec<SuiteState>,
    /// Whether the route keeps the C-arm clear of the table's model all the way (false when no
    /// approach and order does: the plan from the head end is kept, all joints together, and
    /// the collision hook will refuse it).
    pub clear_of_table: bool,
}

/// Plans the move to `target` from the table's head end and, when that pose or every way to it
/// comes within [`TABLE_CLEARANCE_M`] of the table, from each approach in
/// [`APPROACH_YAWS_DEG`]: of those whose pose and route stay clear, the one that keeps the
/// C-arm farthest from the table (the model lacks the patient and the drapes; the margin is
/// for them). The head-end plan's error is returned when that plan fails: an approach cannot
/// make an unreachable target reachable, and the limit it names is the one the technologist
/// can act on.
pub fn plan_clear(
    suite: &Suite,
    clearance: &TableClearance,
    current: &SuiteState,
    target: Point3<f64>,
    protocol: &Protocol,
    opts: &PlanOptions,
) -> Result<ClearPlan, PlanError> {
    let head = plan(suite, current, target, protocol, opts)?;
    let pose_clear = |p: &Plan| {
        clearance
            .distance_m(suite, &p.state, TABLE_CLEARANCE_M)
            .is_none_or(|d| d > TABLE_CLEARANCE_M)
    };
    if pose_clear(&head)
        && let Some((order, route)) = clear_route(suite, clearance, current, &head.state)
    {
        return Ok(ClearPlan {
            plan: head,
            approach_yaw_rad: 0.0,
            order,
            route,
            clear_of_table: true,
        });
    }
    let ways = clear_ways(
        (suite, clearance, current, target, protocol, opts),
        APPROACH_YAWS_DEG.iter().map(|d| d.to_radians()),
        TABLE_CLEARANCE_M,
        |ways| ways.iter().any(|(d, _)| *d >= GOOD_ENOUGH_M),
    );
    // The farthest from the table; among equals, the first tried.
    let best = ways
        .into_iter()
        .fold(None, |best: Option<(f64, ClearPlan)>, w| match best {
            Some(b) if b.0 >= w.0 => Some(b),
            _ => Some(w),
        });
    Ok(best.map(|(_, c)| c).unwrap_or_else(|| ClearPlan {
        route: Order::Together.waypoints(current, &head.state),
        plan: head,
        approach_yaw_rad: 0.0,
        order: Order::Together,
        clear_of_table: false,
    }))
}

/// How many other ways to a target "Move to target" checks against the room when the planned
/// way is refused: each check takes a few hundred milliseconds.
pub const MAX_OTHER_WAYS: usize = 6;

/// How close to the table's model another way may bring the C-arm to be worth checking,
/// metres: the collision hook's margin. The hook checks the table's model too, so a way nearer
/// than that would be refused anyway; a way between this and [`TABLE_CLEARANCE_M`] (which the
/// planned way keeps, for the patient and the drapes the model lacks) is left to the hook,
/// which sees them.
pub const OTHER_WAY_TABLE_CLEARANCE_M: f64 = 0.02;

/// The other ways to `target` than `planned`, for when the room as the cameras see it refuses
/// that one: each approach (from the table's head end and those of [`APPROACH_YAWS_DEG`]) and
/// order of motion whose pose and whole route keep the C-arm more than
/// [`OTHER_WAY_TABLE_CLEARANCE_M`] from the table's model, the ones that keep it farthest first
/// (up to 8 cm; then in the order tried), at most [`MAX_OTHER_WAYS`]. Like the planned way, none
/// of them knows the patient, the drapes or the room: the collision hook checks each before it
/// is taken.
pub fn other_ways(
    suite: &Suite,
    clearance: &TableClearance,
    current: &SuiteState,
    target: Point3<f64>,
    protocol: &Protocol,
    opts: &PlanOptions,
    planned: &ClearPlan,
) -> Vec<ClearPlan> {
    let yaws = std::iter::once(0.0).chain(APPROACH_YAWS_DEG.iter().map(|d| d.to_radians()));
    let mut ways = clear_ways(
        (suite, clearance, current, target, protocol, opts),
        yaws,
        OTHER_WAY_TABLE_CLEARANCE_M,
        |_| false,
    );
    ways.retain(|(_, w)| {
        !(w.approach_yaw_rad == planned.approach_yaw_rad && w.order == planned.order)
    });
    // Stable: among equals, the order tried.
    ways.sort_by(|a, b| b.0.total_cmp(&a.0));
    ways.into_iter()
        .take(MAX_OTHER_WAYS)
        .map(|(_, w)| w)
        .collect()
}

/// What a way is planned from: the suite, the table's model, the state now, the target, the
/// protocol and the planner's options.
type WayInputs<'a> = (
    &'a Suite,
    &'a TableClearance,
    &'a SuiteState,
    Point3<f64>,
    &'a Protocol,
    &'a PlanOptions,
);

/// The ways to the target for each approach of `yaws_rad` in turn and each order of motion
/// whose pose and whole route keep the C-arm more than `min_m` from the table's model, each
/// with its route's distance from the model (measured up to [`GOOD_ENOUGH_M`]), in the order
/// tried. After each approach, `enough` is asked with the ways so far: true ends the search.
/// [`plan_clear`] and [`other_ways`] differ only in what they keep of these.
fn clear_ways(
    (suite, clearance, current, target, protocol, opts): WayInputs<'_>,
    yaws_rad: impl IntoIterator<Item = f64>,
    min_m: f64,
    enough: impl Fn(&[(f64, ClearPlan)]) -> bool,
) -> Vec<(f64, ClearPlan)> {
    let mut ways = Vec::new();
    for yaw in yaws_rad {
        let opts = PlanOptions {
            approach_yaw_rad: yaw,
            ..opts.clone()
        };
        let Ok(p) = plan(suite, current, target, protocol, &opts) else {
            continue;
        };
        if clearance
            .distance_m(suite, &p.state, min_m)
            .is_some_and(|d| d <= min_m)
        {
            continue;
        }
        for order in ORDERS {
            let route = order.waypoints(current, &p.state);
            let d = clearance
                .route_distance_m(suite, &route, GOOD_ENOUGH_M)
                .unwrap_or(GOOD_ENOUGH_M);
            if d > min_m {
                ways.push((
                    d,
                    ClearPlan {
                        plan: p.clone(),
                        approach_yaw_rad: yaw,
                        order,
                        route,
                        clear_of_table: true,
                    },
                ));
            }
        }
        if enough(&ways) {
            break;
        }
    }
    ways
}

/// How the console says a way: its approach and its order of motion.
pub fn describe_way(way: &ClearPlan) -> String {
    let yaw = way.approach_yaw_rad.to_degrees();
    let approach = if yaw.abs() < 0.5 {
        "from the table's head end".to_owned()
    } else {
        format!("turned {:.0}° from the table's head end", yaw.abs())
    };
    format!("{approach}, {}", way.order.describe())
}

/// The orders of motion, in the order they are preferred.
const ORDERS: [Order; 3] = [Order::Together, Order::CArmFirst, Order::TableFirst];

/// In what order the joints move to a planned pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// All joints together, on straight lines in joint space (a plain move).
    Together,
    /// The C-arm to its pose first, the table still; then the table.
    CArmFirst,
    /// The table first, the C-arm still; then the C-arm.
    TableFirst,
}

impl Order {
    /// How the console says it.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Together => "all joints together",
            Self::CArmFirst => "the C-arm first, then the table",
            Self::TableFirst => "the table first, then the C-arm",
        }
    }

    /// The route's waypoints from `from` to `to`, both included.
    pub fn waypoints(self, from: &SuiteState, to: &SuiteState) -> Vec<SuiteState> {
        let mut via = from.clone();
        match self {
            Self::Together => return vec![from.clone(), to.clone()],
            Self::CArmFirst => via.carm.clone_from(&to.carm),
            Self::TableFirst => via.table.clone_from(&to.table),
        }
        vec![from.clone(), via, to.clone()]
    }
}

/// The first order of motion whose whole way keeps the C-arm more than [`TABLE_CLEARANCE_M`]
/// from the table, with its waypoints; `None` when none does.
pub fn clear_route(
    suite: &Suite,
    clearance: &TableClearance,
    from: &SuiteState,
    to: &SuiteState,
) -> Option<(Order, Vec<SuiteState>)> {
    ORDERS
        .into_iter()
        .map(|order| (order, order.waypoints(from, to)))
        .find(|(_, w)| clearance.route_clear(suite, w, TABLE_CLEARANCE_M))
}

/// The times at which a route's waypoints are reached, seconds from the start (the first is 0):
/// each leg takes what its slowest joint needs at `share` of its velocity limit, at least 1 s.
pub fn leg_times(route: &[SuiteState], velocity: &[f64], share: f64) -> Vec<f64> {
    let mut t = 0.0;
    let mut out = vec![0.0];
    for w in route.windows(2) {
        let leg = w[0]
            .joints()
            .zip(w[1].joints())
            .zip(velocity)
            .map(|((p, q), v)| (q - p).abs() / (v * share).max(1e-9))
            .fold(1.0, f64::max);
        t += leg;
        out.push(t);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_orders_make_their_waypoints_and_the_legs_respect_the_limits() {
        let from = SuiteState {
            carm: vec![0.0, 0.0],
            table: vec![0.0],
        };
        let to = SuiteState {
            carm: vec![0.2, -0.1],
            table: vec![0.3],
        };
        let w = Order::CArmFirst.waypoints(&from, &to);
        assert_eq!(w.len(), 3);
        assert_eq!(w[1].carm, to.carm);
        assert_eq!(w[1].table, from.table);
        let w = Order::TableFirst.waypoints(&from, &to);
        assert_eq!(
            (w[1].carm.clone(), w[1].table.clone()),
            (from.carm.clone(), to.table.clone())
        );
        assert_eq!(Order::Together.waypoints(&from, &to).len(), 2);
        // Joint velocities 0.1, 0.1 and 0.05 per second, at 80 %: the C-arm's leg takes
        // 0.2 / 0.08 = 2.5 s, the table's 0.3 / 0.04 = 7.5 s.
        let t = leg_times(
            &Order::CArmFirst.waypoints(&from, &to),
            &[0.1, 0.1, 0.05],
            0.8,
        );
        assert_eq!(t.len(), 3);
        assert!(
            (t[1] - 2.5).abs() < 1e-9 && (t[2] - 10.0).abs() < 1e-9,
            "{t:?}"
        );
    }
}
