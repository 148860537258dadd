//! The true collision set of the C-arm over a protocol sweep or a move, computed exactly from
//! the simulated suite's meshes with parry: what the virtual test run and the move's collision
//! hook are measured against.

use std::collections::BTreeMap;

use glam::Vec3;

use super::suite::SimulatedSuite;
use super::world::ObjectKind;
use crate::carm::protocol::Protocol;
use crate::carm::system::SuiteState;

/// One obstacle's truth for the protocol's sweep.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObstacleHit {
    /// The obstacle ("IV pole", "patient").
    pub name: String,
    /// What it is.
    pub kind: ObjectKind,
    /// The smallest distance to the C-arm over the sweep, metres, when below the margin plus
    /// 10 cm (farther pairs are not measured).
    pub min_distance_m: Option<f64>,
    /// It comes within the margin.
    pub hit: bool,
    /// Protocol time at which it first comes within the margin, seconds.
    pub first_hit_s: Option<f64>,
    /// The stretches of the run during which it is within the margin: first and last time (or
    /// fraction of a move) of each run of consecutive states within it.
    #[serde(default)]
    pub hit_spans_s: Vec<[f64; 2]>,
    /// The C-arm links that come within the margin.
    pub links: Vec<String>,
}

/// The true collision set of a protocol run from a joint state.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CollisionTruth {
    /// The safety margin, metres.
    pub margin_m: f64,
    /// The protocol times checked, seconds (for a move: the fractions of the way, 0 to 1).
    pub times_s: Vec<f64>,
    /// Per obstacle.
    pub obstacles: Vec<ObstacleHit>,
}

/// A protocol's joint states from `start`: at most 1° of propeller (or roll) between
/// consecutive steps.
pub fn protocol_states(
    sim: &SimulatedSuite,
    start: &SuiteState,
    p: &Protocol,
) -> Vec<(f64, SuiteState)> {
    let span = ["propeller", "roll"]
        .iter()
        .filter_map(|j| p.range(j))
        .map(|(a, b)| b - a)
        .fold(0.0, f64::max);
    let steps = ((span.to_degrees()).ceil() as usize).max(1);
    (0..=steps)
        .map(|k| {
            let t = p.duration_s() * k as f64 / steps as f64;
            let mut s = start.clone();
            for (j, v) in p.at(t) {
                sim.suite.set(&mut s, &j, v);
            }
            (t, s)
        })
        .collect()
}

/// A parry mesh with its room-frame bounding box.
type MeshWithBounds = (parry3d::shape::TriMesh, Vec3, Vec3);

/// Computes the true collisions of `protocol`'s sweep from `start` (the C-arm positioned, the
/// protocol's start joints applied), at the given margin. The protocol is named, not taken from
/// the scenario: a test run of one protocol must be judged against the truth of that one.
pub fn collisions(
    sim: &SimulatedSuite,
    start: &SuiteState,
    protocol: &Protocol,
    margin_m: f64,
) -> CollisionTruth {
    collisions_along(sim, &protocol_states(sim, start, protocol), margin_m)
}

/// The joint states of a move from `from` to `to` as the controller makes it (every joint
/// along a straight line in joint space, all arriving together), at most 1° or 1 cm apart; each
/// labelled with its fraction of the way, 0 to 1.
pub fn path_states(from: &SuiteState, to: &SuiteState) -> Vec<(f64, SuiteState)> {
    let span = from
        .carm
        .iter()
        .zip(&to.carm)
        .chain(from.table.iter().zip(&to.table))
        .map(|(a, b)| (b - a).abs())
        .fold(0.0, f64::max);
    // A joint's unit is a radian or a metre: 1° is 0.0175 rad, 1 cm is 0.01 m.
    let steps = ((span / 0.01).ceil() as usize).max(1);
    (0..=steps)
        .map(|k| {
            let f = k as f64 / steps as f64;
            (f, crate::vtr::trajectory::interpolate(from, to, f))
        })
        .collect()
}

/// Computes the true collisions of the C-arm over a sequence of joint states (each with its
/// time, or its fraction of a move), at the given margin. The table's links go with each state's
/// table joints (translations: the built-in table's joints are prismatic), and what lies on its
/// top (the patient, the drape, arm boards) with the top; the rest of the room stands as at
/// time 0. The staff are left out: they move.
pub fn collisions_along(
    sim: &SimulatedSuite,
    states: &[(f64, SuiteState)],
    margin_m: f64,
) -> CollisionTruth {
    truth_along(sim, states, margin_m, None)
}

/// As [`collisions_along`], with the staff too, each standing where they stood at scenario time
/// `staff_at_s` (named "staff 0", "staff 1"; kind [`ObjectKind::Staff`]): whether a person
/// was in the way as the cameras saw them at that moment, which is what a check of the room
/// cloud of that moment can know of them.
pub fn collisions_along_with_staff(
    sim: &SimulatedSuite,
    states: &[(f64, SuiteState)],
    margin_m: f64,
    staff_at_s: f64,
) -> CollisionTruth {
    truth_along(sim, states, margin_m, Some(staff_at_s))
}

fn truth_along(
    sim: &SimulatedSuite,
    states: &[(f64, SuiteState)],
    margin_m: f64,
    staff_at_s: Option<f64>,
) -> CollisionTruth {
    use parry3d::math::Pose;
    use parry3d::shape::TriMesh as PMesh;
    let Some((_, first)) = states.first() else {
        return CollisionTruth {
            margin_m,
            times_s: Vec::new(),
            obstacles: Vec::new(),
        };
    };
    let world = sim.world_at(0.0, first);
    let shift_at_first = sim.table_shift(first);
    // The staff where they stood at `staff_at_s`, when asked for.
    let staff_world = staff_at_s.map(|t| sim.world_at(t, first));
    let staff = staff_world
        .iter()
        .flat_map(|w| &w.objects)
        .filter(|o| matches!(o.kind, ObjectKind::Staff(_)));
    // Obstacles grouped by name (an IV pole has several parts); the staff of time 0 left out.
    let mut groups: BTreeMap<String, (ObjectKind, Vec<MeshWithBounds>)> = BTreeMap::new();
    for o in world
        .objects
        .iter()
        .filter(|o| o.kind.is_obstacle() && !matches!(o.kind, ObjectKind::Staff(_)))
        .chain(staff)
    {
        let Some((lo, hi)) = o.mesh.bounds() else {
            continue;
        };
        let Ok(m) = PMesh::new(o.mesh.positions.clone(), o.mesh.triangles.clone()) else {
            continue;
        };
        let key = match o.kind {
            ObjectKind::Equipment(i) => format!("{} {i}", o.name),
            _ => o.name.clone(),
        };
        groups
            .entry(key)
            .or_insert_with(|| (o.kind.clone(), Vec::new()))
            .1
            .push((m, lo, hi));
    }
    // The C-arm's links in their own frames.
    let robot = &sim.suite.carm.robot;
    let mut links = Vec::new();
    for (li, link) in robot.links.iter().enumerate() {
        for vis in &link.visuals {
            let Ok(m) = PMesh::new(vis.mesh.positions.clone(), vis.mesh.triangles.clone()) else {
                continue;
            };
            links.push((
                li,
                link.name.clone(),
                vis.link_from_visual,
                m,
                vis.mesh.bounds(),
            ));
        }
    }
    let mut out = Vec::new();
    let first_pose = sim.suite.pose(first);
    for (name, (kind, parts)) in groups {
        // A table link goes with its own joints (the base stays on the floor while the top
        // travels); what lies on the table top goes with the top.
        let table_link =
            sim.suite.table.robot.links.iter().position(|l| {
                matches!(kind, ObjectKind::Table) && name == format!("table {}", l.name)
            });
        let on_top = matches!(
            kind,
            ObjectKind::Patient | ObjectKind::Drape | ObjectKind::ArmBoard
        );
        let mut hit = ObstacleHit {
            name,
            kind,
            min_distance_m: None,
            hit: false,
            first_hit_s: None,
            hit_spans_s: Vec::new(),
            links: Vec::new(),
        };
        // The time of the previous state when it was within the margin (NaN otherwise).
        let mut previous_t = f64::NAN;
        for (t, s) in states {
            let mut within = false;
            let pose = sim.suite.pose(s);
            // The table's joints are prismatic: its links translate.
            let by = match table_link {
                Some(li) => {
                    let d =
                        pose.table[li].translation.vector - first_pose.table[li].translation.vector;
                    Vec3::new(d.x as f32, d.y as f32, d.z as f32)
                }
                None if on_top => sim.table_shift(s) - shift_at_first,
                None => Vec3::ZERO,
            };
            for (li, lname, vis, lm, lb) in &links {
                let iso = pose.carm[*li] * vis;
                let m4 = crate::geometry::iso_to_mat4(&iso);
                let lpose = Pose::from_mat4(m4);
                // Bounding-box prefilter.
                let Some((lo, hi)) = lb else { continue };
                let (wlo, whi) = crate::geometry::transformed_bounds(&m4, *lo, *hi);
                for (pm, plo, phi) in &parts {
                    let reach = margin_m as f32 + 0.1;
                    if (wlo - Vec3::splat(reach)).cmpgt(*phi + by).any()
                        || (whi + Vec3::splat(reach)).cmplt(*plo + by).any()
                    {
                        continue;
                    }
                    // Closest points with a search limit: far pairs end early in parry's BVH.
                    let Some(d) = crate::geometry::mesh_distance_within(
                        &lpose,
                        lm,
                        &Pose::from_translation(by),
                        pm,
                        reach,
                    ) else {
                        continue;
                    };
                    hit.min_distance_m = Some(hit.min_distance_m.map_or(d, |m: f64| m.min(d)));
                    if d <= margin_m {
                        within = true;
                        hit.hit = true;
                        hit.first_hit_s = Some(hit.first_hit_s.map_or(*t, |f: f64| f.min(*t)));
                        if !hit.links.contains(lname) {
                            hit.links.push(lname.clone());
                        }
                    }
                }
            }
            // A state within the margin extends the span the previous state was in, or opens
            // one.
            if within {
                match hit.hit_spans_s.last_mut() {
                    Some(span) if span[1] == previous_t => span[1] = *t,
                    _ => hit.hit_spans_s.push([*t, *t]),
                }
            }
            previous_t = if within { *t } else { f64::NAN };
        }
        out.push(hit);
    }
    CollisionTruth {
        margin_m,
        times_s: states.iter().map(|(t, _)| *t).collect(),
        obstacles: out,
    }
}
