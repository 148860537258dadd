//! Watching the way while the C-arm moves. The move was checked against the room before it
//! was sent; the room can change while it runs (someone wheels a pole back in, a person steps
//! into the C's sweep). So every new frameset's room cloud, captured with the C-arm and the
//! table where they were then, is checked against what remains of the route, on a named
//! background thread, one check at a time; a collision on the way stops the motion, and says
//! what and where. Each check covers the next [`HORIZON_S`] of the way (at the joints' full
//! speeds, so no less than that much of the motion), which keeps it short: the whole of a
//! route that carries the table took half a second to check, too slow to stop for what came
//! into the way right ahead.
//!
//! The same watch runs over a scan run (the spin the virtual test run cleared): a person who
//! steps into the C's sweep during the spin stops it. A scan run the operator sent over the
//! test run's warning is stopped only for what meets none of the regions they accepted
//! ([`all_accepted`]), piece by piece ([`regions_accepted`]); what touches one of them counts
//! as it, a limit of any override.
//!
//! A watch that sees nothing cannot vouch for the way: when no new frameset has come for
//! [`BLIND_S`] while the C-arm moves (real seconds, summed over the console's frames) (the cameras went silent, the feed
//! froze, the source was paused), the motion is stopped and says why. [`BLIND_S`] is the
//! horizon of one check: by then the C-arm may be on a part of the way no check has seen since
//! the room last changed.
//!
//! Nor can a watch that sees less than it did: a camera that stops contributing to the room
//! cloud while the C-arm moves (the calibration watch found it moved and left it out, or its
//! images stopped coming) stops the motion too ([`MoveWatch::lost`]), since what only that
//! camera saw of the way is no longer watched. A camera already out when the motion began
//! does not: the check before it, and the test run, were made without it, and said so.
//!
//! A check takes a few hundred milliseconds after the frameset's own latency, and the C-arm
//! keeps moving meanwhile: the watch catches what comes into the way ahead of the C-arm, not
//! what is struck the moment it appears. It is a second line behind the staff's eyes and the
//! controller's own sensors, not a replacement for them.

use std::sync::Arc;

use crate::carm::driver::Refusal;
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;
use crate::util::job::Job;
use crate::vtr::{Verdict, VtrConfig};

/// How a stop's reason begins when the watch found something in the way.
const WAY_AHEAD_CLOSED: &str = "the cameras saw the way ahead close: ";

/// How far ahead each check looks: what the joints can cover in this long at their full speeds.
pub const HORIZON_S: f64 = 2.0;

/// How long the C-arm may move without a new frameset before it is stopped, real seconds
/// summed over the console's frames: one check's horizon.
pub const BLIND_S: f64 = HORIZON_S;

pub use crate::carm::driver::accepted::{ACCEPTED_GAP_M, Box3, all_accepted};

/// True when every piece of the confirmed `regions` (a check's) meets one of the `accepted`
/// boxes ([`all_accepted`]). Piece by piece: something new beside an accepted object is joined
/// with it into one region (see [`crate::vtr::contact`]), whose box then covers both, but it
/// stays a piece of its own.
pub fn regions_accepted(regions: &[crate::vtr::Region], accepted: &[Box3]) -> bool {
    all_accepted(
        regions
            .iter()
            .filter(|g| g.confirmed)
            .flat_map(|g| g.piece_boxes()),
        accepted,
    )
}

/// The watch over one move at a time.
#[derive(Default)]
pub struct MoveWatch {
    /// The check running (or done and not yet polled), with the move it is for.
    job: Option<(u64, Job<Result<(), Refusal>>)>,
    /// The frameset last checked, for the move it was checked for.
    last: Option<(u64, u64)>,
    /// Checks finished for the move watched (the panel's figure).
    pub checks: usize,
    watched: Option<u64>,
    /// The newest frameset seen during the move watched, and the console's seconds since.
    heard: Option<(u64, f64)>,
    /// The cameras in the room cloud when the move watched began.
    cameras: Option<Vec<String>>,
}

/// Why the motion stops when cameras stopped watching the way: each camera lost with whether
/// it was left out as moved since calibration (otherwise its images stopped coming).
pub fn cameras_lost_reason(lost: &[(String, bool)]) -> String {
    let names: Vec<&str> = lost.iter().map(|(n, _)| n.as_str()).collect();
    let why: Vec<String> = lost
        .iter()
        .map(|(n, moved)| {
            let what = if *moved {
                "moved since calibration and was left out"
            } else {
                "sent no images"
            };
            if lost.len() == 1 {
                format!("it {what}")
            } else {
                format!("{n} {what}")
            }
        })
        .collect();
    let (list, pronoun) = match names.split_last() {
        Some((last, [])) => ((*last).to_owned(), "it"),
        Some((last, rest)) => (format!("{} and {last}", rest.join(", ")), "they"),
        None => (String::from("no camera"), "it"),
    };
    format!(
        "{list} stopped watching the way ({}), so what only {pronoun} saw of the way ahead was no longer watched: check that part of the room, then press Move to target again to go on with the cameras left",
        why.join("; ")
    )
}

impl MoveWatch {
    /// Offers the frameset `index`'s room cloud, captured at `captured`, while the move
    /// `move_id` runs along `route` (its waypoints from where it started). Starts a check of the
    /// rest of the route when none runs and this frameset was not checked yet. What meets only
    /// the `accepted` regions (an overridden scan run's) does not stop the motion.
    #[allow(clippy::too_many_arguments)]
    pub fn offer(
        &mut self,
        move_id: u64,
        index: u64,
        cloud: Arc<PointCloud>,
        captured: &SuiteState,
        route: &[SuiteState],
        suite: Arc<Suite>,
        config: VtrConfig,
        accepted: Arc<Vec<Box3>>,
    ) {
        self.watch(move_id);
        if self.job.is_some() || self.last == Some((move_id, index)) {
            return;
        }
        self.last = Some((move_id, index));
        let velocity: Vec<f64> = crate::carm::driver::JointLimit::of_suite(&suite)
            .iter()
            .map(|l| l.velocity)
            .collect();
        let waypoints = within(&remaining(route, captured), &velocity, HORIZON_S);
        let spawned = Job::spawn("move-watch", move || {
            match crate::vtr::hook::check_path(&cloud, &suite, &waypoints, &config) {
                Ok(r) if r.verdict == Verdict::Clear || regions_accepted(&r.regions, &accepted) => {
                    Ok(())
                }
                Ok(r) => Err(crate::vtr::hook::located(&r, WAY_AHEAD_CLOSED)),
                Err(e) => Err(Refusal::because(format!(
                    "the way ahead cannot be checked: {e}"
                ))),
            }
        });
        match spawned {
            Ok(job) => self.job = Some((move_id, job)),
            Err(e) => log::error!("the move watch could not start a check: {e}"),
        }
    }

    /// Starts watching `move_id` when it is not the move watched: its checks and its silence
    /// count from now.
    fn watch(&mut self, move_id: u64) {
        if self.watched != Some(move_id) {
            self.watched = Some(move_id);
            self.checks = 0;
            self.job = None;
            self.heard = None;
            self.cameras = None;
        }
    }

    /// The cameras in the room cloud when the move `move_id` began that are no longer, given
    /// those in the newest frameset's cloud (`watching`); the first call of a move notes them
    /// and returns none.
    pub fn lost(&mut self, move_id: u64, watching: &[String]) -> Vec<String> {
        self.watch(move_id);
        let began = self.cameras.get_or_insert_with(|| watching.to_vec());
        began
            .iter()
            .filter(|c| !watching.contains(c))
            .cloned()
            .collect()
    }

    /// Counts `dt_s`, the real seconds since the console's last frame, while the move
    /// `move_id` runs, with the newest frameset's index (`None`: none yet). `before_s` is how
    /// long the newest frameset had been the newest when the move's first frame came: the
    /// silence counts from it, not from the move's start (a move begun on a frameset 1.9 s
    /// old is blind 0.1 s later). Returns how long no new frameset has come, once that
    /// exceeds [`BLIND_S`]: the watch is blind and the motion must stop.
    pub fn blind(
        &mut self,
        move_id: u64,
        newest: Option<u64>,
        dt_s: f64,
        before_s: f64,
    ) -> Option<f64> {
        self.watch(move_id);
        let silent_s = match (self.heard, newest) {
            // The first frame of the move: the frameset it started with is the last heard.
            (None, _) => before_s.max(0.0),
            (Some((seen, _)), Some(index)) if index != seen => 0.0,
            (Some((_, s)), _) => s + dt_s,
        };
        self.heard = Some((newest.unwrap_or(u64::MAX), silent_s));
        (silent_s > BLIND_S).then_some(silent_s)
    }

    /// A finished check: the move it was for and its verdict.
    pub fn poll(&mut self) -> Option<(u64, Result<(), Refusal>)> {
        let (id, job) = self.job.as_mut()?;
        let verdict = job.take()?.unwrap_or_else(|_| {
            Err(Refusal::because(
                "the check of the way ahead ended without a verdict".into(),
            ))
        });
        let id = *id;
        self.job = None;
        self.checks += 1;
        Some((id, verdict))
    }

    /// Stops watching (the move ended); a check still running is dropped.
    pub fn reset(&mut self) {
        self.job = None;
        self.watched = None;
        self.heard = None;
        self.cameras = None;
    }

    /// True while a check runs (a finished one's verdict waits for [`Self::poll`]).
    pub fn running(&mut self) -> bool {
        self.job.as_mut().is_some_and(|(_, job)| !job.ready())
    }
}

/// What remains of `route` from `at`: `at`, then the waypoints after the leg it lies nearest
/// to (in joint space; at a waypoint, the leg that starts there).
pub fn remaining(route: &[SuiteState], at: &SuiteState) -> Vec<SuiteState> {
    let flat = |s: &SuiteState| -> Vec<f64> { s.joints().collect() };
    let p = flat(at);
    let mut best = (f64::INFINITY, route.len().saturating_sub(1));
    for (i, w) in route.windows(2).enumerate() {
        let (a, b) = (flat(&w[0]), flat(&w[1]));
        let ab: Vec<f64> = a.iter().zip(&b).map(|(x, y)| y - x).collect();
        let len2: f64 = ab.iter().map(|d| d * d).sum();
        let f = if len2 > 0.0 {
            let dot: f64 = p
                .iter()
                .zip(&a)
                .zip(&ab)
                .map(|((p, a), d)| (p - a) * d)
                .sum();
            (dot / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d2: f64 = p
            .iter()
            .zip(&a)
            .zip(&ab)
            .map(|((p, a), d)| (p - (a + f * d)).powi(2))
            .sum();
        // Ties go to the later leg: at a waypoint, the leg that starts there remains.
        if d2 <= best.0 + 1e-12 {
            best = (d2, i);
        }
    }
    let mut out = vec![at.clone()];
    out.extend(route.iter().skip(best.1 + 1).cloned());
    if out.len() < 2 {
        // At (or past) the end: what remains is to stay.
        out.push(at.clone());
    }
    out
}

/// The part of the way `ahead` (from where the C-arm is) its joints can cover within
/// `horizon_s` at `velocity_per_s` (the suite's joint order, the C-arm's then the table's): the
/// waypoints within reach, then the point on the next leg where the horizon ends.
pub fn within(ahead: &[SuiteState], velocity_per_s: &[f64], horizon_s: f64) -> Vec<SuiteState> {
    let mut out = ahead.iter().take(1).cloned().collect::<Vec<_>>();
    let mut left_s = horizon_s;
    for w in ahead.windows(2) {
        let leg_s = w[0]
            .joints()
            .zip(w[1].joints())
            .zip(velocity_per_s)
            .map(|((a, b), v)| (b - a).abs() / v.max(1e-9))
            .fold(0.0, f64::max);
        if leg_s <= left_s {
            out.push(w[1].clone());
            left_s -= leg_s;
        } else {
            out.push(crate::vtr::trajectory::interpolate(
                &w[0],
                &w[1],
                left_s / leg_s,
            ));
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_overridden_scan_is_stopped_only_for_what_meets_no_accepted_region() {
        let accepted = [([0.1, -0.05, -0.05], [0.2, 0.05, 0.05])];
        let inside = ([0.12, 0.0, 0.0], [0.15, 0.02, 0.02]);
        // More of the same object, seen once the C-arm moved out of the cameras' way.
        let grown = ([0.18, 0.0, 0.0], [0.4, 0.02, 0.02]);
        let near = ([0.22, 0.0, 0.0], [0.3, 0.02, 0.02]);
        let elsewhere = ([0.5, 0.0, 0.0], [0.6, 0.1, 0.1]);
        assert!(
            !all_accepted([inside], &[]),
            "nothing accepted: every stop stands"
        );
        assert!(all_accepted([inside, grown], &accepted));
        assert!(all_accepted([near], &accepted), "within the gap");
        assert!(
            !all_accepted([inside, elsewhere], &accepted),
            "something else in the way: the stop stands"
        );
    }

    #[test]
    fn something_new_beside_an_accepted_region_stops_the_scan_though_it_is_joined_with_it() {
        let accepted = [([0.1, -0.05, -0.05], [0.2, 0.05, 0.05])];
        // What was accepted, and a cart 8 cm beyond it, met at the same time: one region.
        let region = |boxes: Vec<Box3>| crate::vtr::Region {
            id: 0,
            centroid_m: [0.2, 0.0, 0.0],
            min_m: [0.12, 0.0, 0.0],
            max_m: [0.4, 0.02, 0.02],
            voxels: 40,
            time_range_s: [1.0, 2.0],
            angle_range_deg: None,
            links: vec!["c_arc".into()],
            confirmed: true,
            exact_distance_m: 0.01,
            suggestion: String::new(),
            what: Default::default(),
            piece_boxes_m: boxes,
        };
        let joined = region(vec![
            ([0.12, 0.0, 0.0], [0.15, 0.02, 0.02]),
            ([0.28, 0.0, 0.0], [0.4, 0.02, 0.02]),
        ]);
        assert!(
            all_accepted([(joined.min_m, joined.max_m)], &accepted),
            "the joined box alone would let the cart through"
        );
        assert!(!regions_accepted(&[joined], &accepted));
        // The accepted piece alone, or a region read from an older file (no pieces listed):
        // its own box.
        assert!(regions_accepted(
            &[region(vec![([0.12, 0.0, 0.0], [0.15, 0.02, 0.02])])],
            &accepted
        ));
        let mut old = region(Vec::new());
        old.max_m = [0.15, 0.02, 0.02];
        assert!(regions_accepted(&[old], &accepted));
    }

    #[test]
    fn the_watch_is_blind_once_no_new_frameset_came_for_its_horizon() {
        let mut w = MoveWatch::default();
        assert_eq!(w.blind(1, Some(10), 0.25, 0.0), None, "the move starts");
        // New framesets every frame: never blind, however long the move.
        for i in 11..40 {
            assert_eq!(w.blind(1, Some(i), 0.25, 0.0), None);
        }
        // The feed freezes on 39: blind once more than BLIND_S has passed.
        let mut frames = 0;
        let silent = loop {
            frames += 1;
            if let Some(s) = w.blind(1, Some(39), 0.25, 0.0) {
                break s;
            }
            assert!(frames < 100);
        };
        assert_eq!(frames, (BLIND_S / 0.25) as usize + 1);
        assert!(silent > BLIND_S && silent <= BLIND_S + 0.25, "{silent}");
        // A new frameset ends the silence; a new move starts counting afresh.
        assert_eq!(w.blind(1, Some(40), 0.25, 0.0), None);
        for _ in 0..4 {
            assert_eq!(
                w.blind(2, None, 0.25, 0.0),
                None,
                "no frameset yet is silence too"
            );
        }
        assert!(
            (0..8).any(|_| w.blind(2, None, 0.25, 0.0).is_some()),
            "and it ends in a stop"
        );
        // A move begun on a frameset already 1.9 s old: blind within the next 0.25 s.
        assert_eq!(w.blind(3, Some(41), 0.25, 1.9), None);
        assert!(w.blind(3, Some(41), 0.25, 1.9).is_some());
    }

    #[test]
    fn a_camera_that_stops_watching_during_the_move_is_lost_and_named() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let mut w = MoveWatch::default();
        // cam1 was already out when the move began: the check was made without it.
        assert!(w.lost(1, &names(&["cam0", "cam2"])).is_empty());
        assert!(w.lost(1, &names(&["cam0", "cam2"])).is_empty());
        // cam1 comes back and goes again: not lost, it was not watching when the move began.
        assert!(w.lost(1, &names(&["cam0", "cam1", "cam2"])).is_empty());
        assert!(w.lost(1, &names(&["cam0", "cam2"])).is_empty());
        assert_eq!(w.lost(1, &names(&["cam2"])), names(&["cam0"]));
        // A new move notes its own cameras.
        assert!(w.lost(2, &names(&["cam2"])).is_empty());
        assert_eq!(w.lost(2, &[]), names(&["cam2"]));
        w.reset();
        assert!(
            w.lost(2, &[]).is_empty(),
            "reset: the move is watched afresh"
        );

        let one = cameras_lost_reason(&[("cam1".into(), true)]);
        assert_eq!(
            one,
            "cam1 stopped watching the way (it moved since calibration and was left out), so what only it saw of the way ahead was no longer watched: check that part of the room, then press Move to target again to go on with the cameras left"
        );
        let two = cameras_lost_reason(&[("cam0".into(), false), ("cam1".into(), true)]);
        assert!(
            two.starts_with("cam0 and cam1 stopped watching the way (cam0 sent no images; cam1 moved since calibration and was left out), so what only they saw"),
            "{two}"
        );
    }

    fn s(c: f64, t: f64) -> SuiteState {
        SuiteState {
            carm: vec![c],
            table: vec![t],
        }
    }

    #[test]
    fn what_remains_of_a_route_starts_where_the_c_arm_was_seen() {
        // The C-arm first (0 -> 1), then the table (0 -> 1).
        let route = [s(0.0, 0.0), s(1.0, 0.0), s(1.0, 1.0)];
        assert_eq!(
            remaining(&route, &s(0.4, 0.0)),
            vec![s(0.4, 0.0), s(1.0, 0.0), s(1.0, 1.0)]
        );
        assert_eq!(
            remaining(&route, &s(1.0, 0.0)),
            vec![s(1.0, 0.0), s(1.0, 1.0)],
            "at the waypoint, the table's leg remains"
        );
        assert_eq!(
            remaining(&route, &s(1.0, 0.3)),
            vec![s(1.0, 0.3), s(1.0, 1.0)]
        );
        assert_eq!(
            remaining(&route, &s(1.0, 1.0)),
            vec![s(1.0, 1.0), s(1.0, 1.0)],
            "arrived: nothing left to sweep"
        );
        // Two joints at 0.5 and 0.25 per second: the C-arm's leg takes 2 s, the table's 4 s.
        let speeds = [0.5, 0.25];
        assert_eq!(within(&route, &speeds, 6.0), route.to_vec());
        assert_eq!(
            within(&route, &speeds, 3.0),
            vec![s(0.0, 0.0), s(1.0, 0.0), s(1.0, 0.25)],
            "the horizon ends a quarter of the way along the table's leg"
        );
        assert_eq!(within(&route, &speeds, 1.0), vec![s(0.0, 0.0), s(0.5, 0.0)]);
        // One leg, all joints together.
        let together = [s(0.0, 0.0), s(1.0, 1.0)];
        assert_eq!(
            remaining(&together, &s(0.5, 0.5)),
            vec![s(0.5, 0.5), s(1.0, 1.0)]
        );
    }
}
