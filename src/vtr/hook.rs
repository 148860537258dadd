//! The driver's collision hook backed by the virtual test run: a move, or a scan run, whose path
//! comes within the margin of the room as last seen is refused (unless overridden).
//!
//! A move may carry the table, and the patient with it, while the C-arm moves. The cloud was
//! captured with the table where it is now, so the path is checked in pieces over which the
//! table travels at most [`TABLE_PIECE_M`]: for each, the part of the cloud that rides on the
//! table (the top, the mattress, the patient, arm boards: a box over the patient surface) and
//! the table's model go where the table is at the piece's middle, and the C-arm's piece of the
//! path is checked against them and the rest of the room. Points close to the C-arm at the
//! start stay where they are, so the C-arm's own surface is still subtracted.

use std::sync::{Arc, RwLock};

use rayon::prelude::*;

pub use super::ride::{HANGING_BELOW_TOP_M, HANGING_REACH_M, TOP_HALF_WIDTH_M, ride_with_table};
use super::ride::{farthest_carried_m, ride};
use super::run::{Verdict, VtrConfig, VtrError, VtrResult, run, run_subtracted};
use super::zone::CArmZone;
use crate::carm::driver::{CollisionHook, Refusal};
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// Where a [`VtrHook`]'s room cloud is kept: the caller writes the newest cloud into it.
pub type CloudSlot = Arc<RwLock<Option<Arc<PointCloud>>>>;

/// Checks paths against the latest room cloud.
pub struct VtrHook {
    suite: Arc<Suite>,
    cloud: CloudSlot,
    config: VtrConfig,
}

impl VtrHook {
    /// A hook for a suite; the cloud is updated by the caller (the perception pipeline).
    pub fn new(suite: Arc<Suite>, config: VtrConfig) -> (Self, CloudSlot) {
        let cloud = Arc::new(RwLock::new(None));
        (
            Self {
                suite,
                cloud: cloud.clone(),
                config,
            },
            cloud,
        )
    }
}

impl CollisionHook for VtrHook {
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String> {
        self.check_trajectory(&[from.to_vec(), to.to_vec()])
    }

    fn check_trajectory(&self, waypoints: &[Vec<f64>]) -> Result<(), String> {
        self.check_trajectory_located(waypoints)
            .map_err(|r| r.reason)
    }

    fn check_trajectory_located(&self, waypoints: &[Vec<f64>]) -> Result<(), Refusal> {
        let Some(cloud) = self.cloud.read().ok().and_then(|c| c.clone()) else {
            return Err(Refusal::because(
                "no room cloud yet: the path cannot be checked".into(),
            ));
        };
        let waypoints: Vec<SuiteState> =
            waypoints.iter().map(|w| self.suite.unflatten(w)).collect();
        let r = check_path(&cloud, &self.suite, &waypoints, &self.config)
            .map_err(|e| Refusal::because(format!("the path cannot be checked: {e}")))?;
        match r.verdict {
            Verdict::Clear => Ok(()),
            Verdict::Collision => Err(located(&r, "the way would meet the room. ")),
        }
    }
}

/// How the test run's advice ends, and how a refused or stopped motion's ends instead: the
/// operator goes on with "Move to target", which checks the way again (and the test runs again
/// on arrival).
const TEST_RUN_AGAIN: (&str, &str) = (
    ", then run the test again.",
    ", then press Move to target again.",
);

/// A colliding result as a refusal: `lead` and the advice of the region met first, the cells
/// met, and the joints at the step where that region is first met (so the advice and the pose
/// shown are of the same contact).
pub(crate) fn located(r: &VtrResult, lead: &str) -> Refusal {
    // Where the first region is first met (its cells came within the sweep's reach earlier).
    let first_step = r
        .first_collision
        .and_then(|(t, _)| r.steps.iter().position(|s| s.t_s >= t))
        .or_else(|| r.hit_voxels.iter().map(|(_, s)| *s).min());
    let advice = r
        .regions
        .first()
        .map(|g| g.suggestion.replace(TEST_RUN_AGAIN.0, TEST_RUN_AGAIN.1))
        .unwrap_or_default();
    Refusal {
        reason: format!("{lead}{advice}"),
        cells_m: r.hit_voxels.iter().map(|(c, _)| *c).collect(),
        cell_m: r.voxel_m,
        contact: first_step
            .and_then(|s| r.steps.get(s))
            .map(|s| s.joints.clone()),
        regions_m: r
            .regions
            .iter()
            .filter(|g| g.confirmed)
            .flat_map(|g| g.piece_boxes())
            .collect(),
    }
}

/// How far the table may travel within one piece of a checked path, metres (or radians, for a
/// table joint that turns): each piece is checked with the table where it is at the piece's
/// middle, so the table's place is off by at most half of this.
pub const TABLE_PIECE_M: f64 = 0.02;

/// The test run of a path through `waypoints` (the controller's straight lines in joint space)
/// against `cloud`, captured with the table as in the first waypoint. What the hook decides a
/// move by, and what the evaluation measures it by.
///
/// Where the table moves, the path is cut into pieces over which it travels at most
/// [`TABLE_PIECE_M`], and each piece is checked with the table where it is at the piece's middle:
/// its model, and the part of the cloud that rides on it ([`ride_with_table`]), the C-arm's own
/// surface as seen at the start taken out of the cloud first. The C-arm and the table move
/// together: a path checked against the table where the move ends let through moves whose
/// C-arm met the table on the way (in the clinical evaluation, the C-arc against the table top
/// two thirds of the way along a 19 cm table travel).
pub fn check_path(
    cloud: &Arc<PointCloud>,
    suite: &Suite,
    waypoints: &[SuiteState],
    config: &VtrConfig,
) -> Result<VtrResult, VtrError> {
    let Some(first) = waypoints.first() else {
        return Err(VtrError::NoTrajectory);
    };
    if waypoints.iter().all(|w| w.table == first.table) {
        let traj: Vec<(f64, SuiteState)> = waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| (i as f64, w.clone()))
            .collect();
        return run(cloud, suite, &traj, config);
    }
    super::run::check_units(cloud)?;
    // The pieces: over each the table travels at most TABLE_PIECE_M, and it stands where it is
    // at the piece's middle.
    let mut pieces: Vec<([(f64, SuiteState); 2], SuiteState)> = Vec::new();
    for w in waypoints.windows(2) {
        let travel = w[0]
            .table
            .iter()
            .zip(&w[1].table)
            .map(|(a, b)| (b - a).abs())
            .fold(0.0, f64::max);
        let n = ((travel / TABLE_PIECE_M).ceil() as usize).max(1);
        for k in 0..n {
            let at = |f: f64| super::trajectory::interpolate(&w[0], &w[1], f);
            let (f0, f1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            let middle = at(0.5 * (f0 + f1));
            let with_table_at_middle = |mut s: SuiteState| {
                s.table.clone_from(&middle.table);
                s
            };
            let traj = [
                (0.0, with_table_at_middle(at(f0))),
                (1.0, with_table_at_middle(at(f1))),
            ];
            pieces.push((traj, middle));
        }
    }
    // What no piece can reach is dropped once, here: a point outside a piece's box, grown by the
    // farthest the table carries anything there, stays outside that box wherever the table
    // takes it; outside the union of those, it is outside every piece's.
    let reach: Vec<(glam::Vec3, glam::Vec3)> = pieces
        .par_iter()
        .map(|(traj, middle)| {
            let (a, b) = super::workspace::Workspace::new(suite, traj, config).crop_box();
            let grow = glam::Vec3::splat((farthest_carried_m(suite, first, middle) + 0.01) as f32);
            (a - grow, b + grow)
        })
        .collect();
    let (lo, hi) = reach.iter().fold(
        (glam::Vec3::splat(f32::MAX), glam::Vec3::splat(f32::MIN)),
        |(lo, hi), (a, b)| (lo.min(*a), hi.max(*b)),
    );
    let (near, bad) = crop_to(cloud, lo, hi);
    if bad * 2 > cloud.len() {
        return Err(VtrError::NonFinite {
            bad,
            total: cloud.len(),
        });
    }
    // The C-arm's own surface as the cameras saw it, taken out once, here; the pieces subtract
    // nothing more. (Where a piece starts the C-arm has moved: subtracting there took out what
    // it had come near, and a drape hanging at the table's side was swept through unseen.)
    let seen = CArmZone::new(suite, first, config.subtract_margin_m).remove_from(&near);
    // The pieces are independent: all are run, two at a time on two cores, and the first that
    // collides, in the path's order, is the answer, with the regions every other colliding
    // piece met (an override covers only what the operator accepted, so none may go unsaid).
    let results: Vec<VtrResult> = pieces
        .par_iter()
        .map(|(traj, middle)| {
            let ridden = ride(&seen, suite, first, middle, None);
            run_subtracted(&ridden, suite, traj, config)
        })
        .collect::<Result<_, _>>()?;
    let first_hit = results.iter().position(|r| r.verdict == Verdict::Collision);
    let mut results = results;
    match first_hit {
        Some(i) => {
            let later: Vec<_> = results
                .iter()
                .enumerate()
                .filter(|(k, r)| *k != i && r.verdict == Verdict::Collision)
                .flat_map(|(_, r)| r.regions.iter().cloned())
                .collect();
            let mut hit = results.swap_remove(i);
            hit.regions.extend(later);
            Ok(hit)
        }
        None => results.pop().ok_or(VtrError::NoTrajectory),
    }
}

/// The points of `cloud` inside the box from `lo` to `hi` (their colours with them), and how
/// many points were not finite.
fn crop_to(cloud: &PointCloud, lo: glam::Vec3, hi: glam::Vec3) -> (PointCloud, usize) {
    let colored = cloud.colors.len() == cloud.positions_m.len();
    let mut out = PointCloud::default();
    let mut bad = 0;
    for (i, p) in cloud.positions_m.iter().enumerate() {
        let v = glam::Vec3::from(*p);
        if !v.is_finite() {
            bad += 1;
        } else if v.cmpge(lo).all() && v.cmple(hi).all() {
            out.positions_m.push(*p);
            if colored {
                out.colors.push(cloud.colors[i]);
            }
        }
    }
    (out, bad)
}

#[cfg(test)]
mod tests;
