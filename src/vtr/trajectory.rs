//! The trajectories the test run sweeps: a protocol's keyframes from the C-arm's pose now, and
//! their refinement into steps small enough that no part of the C-arm skips a voxel.

use glam::{Affine3A, Vec3};

use super::surface::LinkSamples;
use crate::carm::system::{Suite, SuiteState};

pub(super) fn link_pose(suite: &Suite, state: &SuiteState) -> Vec<Affine3A> {
    let pose = suite.pose(state);
    pose.carm
        .iter()
        .map(|iso| Affine3A::from_mat4(crate::geometry::iso_to_mat4(iso)))
        .collect()
}

/// The joint state a fraction `f` of the way from `a` to `b`, every joint on a straight line
/// (as the controller moves them).
pub fn interpolate(a: &SuiteState, b: &SuiteState, f: f64) -> SuiteState {
    let lerp = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p + (q - p) * f).collect();
    SuiteState {
        carm: lerp(&a.carm, &b.carm),
        table: lerp(&a.table, &b.table),
    }
}

/// Refines a trajectory so that no C-arm sample moves more than `max_step` between steps.
pub(super) fn fine_steps(
    suite: &Suite,
    samples: &[LinkSamples],
    traj: &[(f64, SuiteState)],
    max_step: f32,
) -> Vec<(f64, SuiteState)> {
    let extreme: Vec<(usize, Vec<Vec3>)> = samples
        .iter()
        .map(|s| {
            let (lo, hi) = s.points.iter().fold(
                (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |(a, b), p| (a.min(*p), b.max(*p)),
            );
            (
                s.link,
                (0..8)
                    .map(|k| {
                        Vec3::new(
                            if k & 1 == 0 { lo.x } else { hi.x },
                            if k & 2 == 0 { lo.y } else { hi.y },
                            if k & 4 == 0 { lo.z } else { hi.z },
                        )
                    })
                    .collect(),
            )
        })
        .collect();
    let mut out = vec![traj[0].clone()];
    for w in traj.windows(2) {
        let (pa, pb) = (link_pose(suite, &w[0].1), link_pose(suite, &w[1].1));
        let disp = extreme
            .iter()
            .flat_map(|(l, corners)| {
                corners
                    .iter()
                    .map(|c| (pa[*l].transform_point3(*c) - pb[*l].transform_point3(*c)).length())
            })
            .fold(0.0f32, f32::max);
        // Rotations move mid-points farther than the chord between corners: a factor 1.6 covers it.
        let n = ((disp * 1.6 / max_step).ceil() as usize).max(1);
        for k in 1..=n {
            let f = k as f64 / n as f64;
            out.push((
                w[0].0 + (w[1].0 - w[0].0) * f,
                interpolate(&w[0].1, &w[1].1, f),
            ));
        }
    }
    out
}

/// The trajectory of a protocol from a start state: the start (the C-arm as it is), then the
/// protocol's keyframes (the sweep refines between them).
pub fn protocol_trajectory(
    suite: &Suite,
    start: &SuiteState,
    protocol: &crate::carm::Protocol,
) -> Vec<(f64, SuiteState)> {
    let mut out = vec![(0.0, start.clone())];
    for &t in &protocol.times_s {
        let mut s = start.clone();
        for (j, v) in protocol.at(t) {
            suite.set(&mut s, &j, v);
        }
        if out.last().is_some_and(|(_, p)| *p == s) {
            continue;
        }
        out.push((t, s));
    }
    out
}

/// The joint state `t_s` seconds along a trajectory of keyframes (times and states): between two, every joint on the
/// straight line the protocol moves it on (a head spin's trajectory is its start and its end
/// alone, so the keyframe after `t_s` would show the spin's end the whole way); `None` for an
/// empty trajectory.
pub fn state_at(traj: &[(f64, SuiteState)], t_s: f64) -> Option<SuiteState> {
    let after = traj.partition_point(|(t, _)| *t <= t_s);
    match (after.checked_sub(1).map(|i| &traj[i]), traj.get(after)) {
        (Some((ta, a)), Some((tb, b))) => {
            let span = tb - ta;
            let f = if span > 0.0 { (t_s - ta) / span } else { 1.0 };
            Some(interpolate(a, b, f.clamp(0.0, 1.0)))
        }
        (Some((_, a)), None) => Some(a.clone()),
        (None, Some((_, b))) => Some(b.clone()),
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(propeller_deg: f64, table_z_m: f64) -> SuiteState {
        SuiteState {
            carm: vec![propeller_deg.to_radians(), 1.2],
            table: vec![table_z_m],
        }
    }

    #[test]
    fn the_animated_sweep_moves_between_keyframes() {
        // A head spin: its start and its end, 8 s apart.
        let traj = vec![(0.0, state(-100.0, 0.8)), (8.0, state(100.0, 0.8))];
        let deg = |t: f64| state_at(&traj, t).map(|s| s.carm[0].to_degrees());
        let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-9);
        assert!(close(deg(0.0), -100.0));
        assert!(
            close(deg(2.0), -50.0),
            "a quarter of the way: {:?}",
            deg(2.0)
        );
        assert!(close(deg(4.0), 0.0));
        assert!(close(deg(8.0), 100.0));
        assert!(close(deg(9.0), 100.0), "past the end it stays at the end");
        assert!(
            close(deg(-1.0), -100.0),
            "before the start it stays at the start"
        );
        // Three keyframes: the table stays, the SID is the same everywhere.
        let traj = vec![
            (0.0, state(0.0, 0.8)),
            (1.0, state(10.0, 0.8)),
            (3.0, state(30.0, 0.9)),
        ];
        let mid = state_at(&traj, 2.0).unwrap();
        assert!((mid.carm[0].to_degrees() - 20.0).abs() < 1e-9);
        assert!((mid.table[0] - 0.85).abs() < 1e-12);
        assert!(state_at(&[], 1.0).is_none());
    }
}
