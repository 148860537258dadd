//! The move's collision check against the truth of its path, run by run.
//!
//! For each target the evaluation positions the C-arm on, the check that the console's
//! collision hook makes of the move from the start ([`autocbct::vtr::hook::check_path`], on the
//! room cloud the cameras saw at the start, the table's part of it carried along the way in
//! pieces of at most 2 cm of table travel) is set beside the truth of the same path
//! ([`autocbct::sim::truth::collisions_along`]: exact, on the meshes, the table and the patient
//! carried along). The paper has no such interlock, so there is no figure of its to compare. A
//! move refused while its path is clear costs the technologist a detour; a move let through
//! while its path collides is the error that matters. The report's section on these checks is
//! [`super::eval_moves_report`].

use std::sync::Arc;

use autocbct::carm::system::SuiteState;
use autocbct::cloud::PointCloud;
use autocbct::sim::SimulatedSuite;
use autocbct::sim::world::ObjectKind;
use autocbct::vtr::approach::ClearPlan;
use autocbct::vtr::{Obstruction, Verdict, VtrConfig};

/// One move's check and its truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MoveCheck {
    /// The hook refused the move (its path comes within the margin of the room as seen).
    pub refused: bool,
    /// The truth has the C-arm within the margin of an obstacle somewhere on the path.
    pub truly_hit: bool,
    /// The move goes by a staged route (the C-arm first, or the table first), not all joints
    /// together.
    pub staged: bool,
    /// When refused, what the reason the technologist reads names as in the way (its first
    /// region's kind).
    pub said: Option<Obstruction>,
    /// The first obstacle the truth has the C-arm meet on the path.
    pub first: Option<Met>,
    /// The hook refused the planned way and cleared another way to the target, which the move
    /// took (the truth is then that way's).
    pub other_way: bool,
    /// The truth's smallest distance from the C-arm to any obstacle over the way taken, metres;
    /// `None` when nothing comes within the margin plus 10 cm (farther pairs are not measured).
    /// For a colliding way, the smallest over its legs up to the first that collides.
    pub truth_clearance_m: Option<f64>,
    /// How long the search for another way took, when the hook refused the planned way.
    pub search: Option<SearchTime>,
    /// A member of the staff, standing where they stood when the room cloud of the check was
    /// taken, comes within the margin of the way (over the same legs as the truth above, which
    /// leaves the staff out since they move): what the check could know of them.
    pub staff_in_way: bool,
    /// When refused: how near the check found the C-arm's mesh to the cloud's points of the
    /// regions it refused for, metres (the nearest found; once a pair is within the margin the
    /// check stops, so then a distance within it, not the least).
    pub seen_clearance_m: Option<f64>,
}

/// The time the search for another way took on this machine, measured as the console makes it
/// (the ways planned, then checked one after another), to set beside the console's time budget
/// ([`autocbct::app::carm_panel::OTHER_WAYS_BUDGET`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SearchTime {
    /// From the planning of the other ways to the end of the last check, seconds.
    pub total_s: f64,
    /// When the check of the way taken began, seconds from the search's start; 0 for the first
    /// other way, which the console checks whatever its budget.
    pub taken_begun_s: Option<f64>,
}

/// What the truth has the C-arm meet first on a path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Met {
    /// A drape (over the patient or hanging from the table).
    Drape,
    /// The patient.
    Patient,
    /// The table (its top, mattress or column).
    Table,
    /// Equipment, staff, the room.
    Other,
}

impl Met {
    fn of(name: &str) -> Self {
        if name.starts_with("drape") {
            Self::Drape
        } else if name == "patient" {
            Self::Patient
        } else if name.starts_with("table") {
            Self::Table
        } else {
            Self::Other
        }
    }
}

/// Checks the move along `route` (its waypoints from the start, as the console sends it) as the
/// hook does, and when the hook refuses it, the `others` ways in turn, as the console does (the
/// first the hook clears is the move made); then the truth of the way taken (or of the planned
/// one, refused), leg by leg, at the test run's margin, with the staff where they stood at
/// scenario time `cloud_at_s` (when the cloud was taken) told apart. Returns the other way
/// taken, if one was.
pub fn check(
    sim: &SimulatedSuite,
    cloud: &Arc<PointCloud>,
    cloud_at_s: f64,
    route: &[SuiteState],
    others: impl FnOnce() -> Vec<ClearPlan>,
) -> anyhow::Result<(MoveCheck, Option<ClearPlan>)> {
    let config = VtrConfig::default();
    let seen = autocbct::vtr::hook::check_path(cloud, &sim.suite, route, &config)?;
    let mut taken = None;
    let mut search = None;
    if seen.verdict == Verdict::Collision {
        let began = std::time::Instant::now();
        let mut taken_begun_s = None;
        for (k, way) in others().into_iter().enumerate() {
            let at_s = if k == 0 {
                0.0
            } else {
                began.elapsed().as_secs_f64()
            };
            let r = autocbct::vtr::hook::check_path(cloud, &sim.suite, &way.route, &config)?;
            if r.verdict == Verdict::Clear {
                taken = Some(way);
                taken_begun_s = Some(at_s);
                break;
            }
        }
        search = Some(SearchTime {
            total_s: began.elapsed().as_secs_f64(),
            taken_begun_s,
        });
    }
    let made = taken.as_ref().map_or(route, |w| w.route.as_slice());
    // The truth leg by leg; the first obstacle met is the earliest hit of the first leg that
    // hits anything.
    let mut first_hit: Option<String> = None;
    let mut truth_clearance_m: Option<f64> = None;
    let mut staff_in_way = false;
    for w in made.windows(2) {
        let path = autocbct::sim::truth::path_states(&w[0], &w[1]);
        let mut truth = autocbct::sim::truth::collisions_along_with_staff(
            sim,
            &path,
            f64::from(config.margin_m),
            cloud_at_s,
        );
        let (staff, room): (Vec<_>, Vec<_>) = truth
            .obstacles
            .drain(..)
            .partition(|o| matches!(o.kind, ObjectKind::Staff(_)));
        staff_in_way |= staff.iter().any(|o| o.hit);
        for d in room.iter().filter_map(|o| o.min_distance_m) {
            truth_clearance_m = Some(truth_clearance_m.map_or(d, |m| m.min(d)));
        }
        first_hit = room
            .iter()
            .filter(|o| o.hit)
            .min_by(|a, b| {
                let t = |o: &autocbct::sim::truth::ObstacleHit| o.first_hit_s.unwrap_or(0.0);
                t(a).total_cmp(&t(b))
            })
            .map(|o| o.name.clone());
        if first_hit.is_some() {
            break;
        }
    }
    let refused = seen.verdict == Verdict::Collision && taken.is_none();
    let check = MoveCheck {
        refused,
        truly_hit: first_hit.is_some(),
        staged: made.len() > 2,
        // What the hook's refusal says: its first region's suggestion.
        said: seen.regions.first().filter(|_| refused).map(|g| g.what),
        first: first_hit.as_deref().map(Met::of),
        other_way: taken.is_some(),
        truth_clearance_m,
        search,
        staff_in_way,
        seen_clearance_m: seen
            .regions
            .iter()
            .filter(|g| refused && g.confirmed)
            .map(|g| f64::from(g.exact_distance_m))
            .reduce(f64::min),
    };
    Ok((check, taken))
}
