//! The C-arm against the table, from their models alone: how near the C comes to the table top,
//! its mattress and its column at a joint state, and along a move.
//!
//! The planner puts the isocenter on a target and knows nothing of the room. From the table's
//! head end the floor C-arm's C reaches only so far along the table: for a target at the groin
//! or the wrist the planned pose can put the C's arc and carriage into the table itself. Both
//! models are known exactly, so this check needs no camera and takes milliseconds: the planner
//! uses it to choose the C's approach and the order of the joints' motion, before the collision
//! hook checks the move against the room as the cameras see it (the patient, the drapes, the
//! equipment), which stays the check a move must pass.

use glam::Vec3;
use parry3d::math::Pose;
use parry3d::shape::TriMesh;

use crate::carm::system::{Suite, SuiteState};

/// A link's mesh in its own frame, with its bounding box.
struct LinkMesh {
    link: usize,
    link_from_mesh: nalgebra::Isometry3<f64>,
    mesh: TriMesh,
    lo: Vec3,
    hi: Vec3,
}

impl LinkMesh {
    fn of_robot(robot: &crate::carm::robot::Robot) -> Vec<Self> {
        let mut out = Vec::new();
        for (link, l) in robot.links.iter().enumerate() {
            for vis in &l.visuals {
                let (Some((lo, hi)), Ok(mesh)) = (
                    vis.mesh.bounds(),
                    TriMesh::new(vis.mesh.positions.clone(), vis.mesh.triangles.clone()),
                ) else {
                    continue;
                };
                out.push(Self {
                    link,
                    link_from_mesh: vis.link_from_visual,
                    mesh,
                    lo,
                    hi,
                });
            }
        }
        out
    }

    /// The mesh's room pose and its room-frame bounding box.
    fn placed(&self, room_from_link: &nalgebra::Isometry3<f64>) -> (Pose, Vec3, Vec3) {
        let m = crate::geometry::iso_to_mat4(&(room_from_link * self.link_from_mesh));
        let (wlo, whi) = crate::geometry::transformed_bounds(&m, self.lo, self.hi);
        (Pose::from_mat4(m), wlo, whi)
    }
}

/// The C-arm's and the table's link meshes, ready for distance queries.
pub struct TableClearance {
    carm: Vec<LinkMesh>,
    table: Vec<LinkMesh>,
}

impl std::fmt::Debug for TableClearance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableClearance")
            .field("carm_meshes", &self.carm.len())
            .field("table_meshes", &self.table.len())
            .finish()
    }
}

impl TableClearance {
    /// The meshes of a suite's C-arm and table (a few milliseconds to build).
    pub fn new(suite: &Suite) -> Self {
        Self {
            carm: LinkMesh::of_robot(&suite.carm.robot),
            table: LinkMesh::of_robot(&suite.table.robot),
        }
    }

    /// The smallest distance between the C-arm and the table at `state`, metres, when it is
    /// below `reach_m` (farther pairs are not measured); 0 where they touch or overlap.
    pub fn distance_m(&self, suite: &Suite, state: &SuiteState, reach_m: f64) -> Option<f64> {
        let pose = suite.pose(state);
        let reach = reach_m as f32;
        let table: Vec<_> = self
            .table
            .iter()
            .filter_map(|t| Some((t, t.placed(pose.table.get(t.link)?))))
            .collect();
        let mut best: Option<f64> = None;
        for c in &self.carm {
            let Some(room_from_link) = pose.carm.get(c.link) else {
                continue;
            };
            let (cpose, clo, chi) = c.placed(room_from_link);
            for (t, (tpose, tlo, thi)) in &table {
                if (clo - Vec3::splat(reach)).cmpgt(*thi).any()
                    || (chi + Vec3::splat(reach)).cmplt(*tlo).any()
                {
                    continue;
                }
                let Some(d) =
                    crate::geometry::mesh_distance_within(&cpose, &c.mesh, tpose, &t.mesh, reach)
                else {
                    continue;
                };
                best = Some(best.map_or(d, |b| b.min(d)));
            }
        }
        best
    }

    /// Whether the C-arm stays more than `margin_m` from the table over a route: straight lines
    /// in joint space between the waypoints (as the controller moves), checked at most 1 cm or
    /// 1° apart.
    pub fn route_clear(&self, suite: &Suite, route: &[SuiteState], margin_m: f64) -> bool {
        self.route_distance_m(suite, route, margin_m)
            .is_none_or(|d| d > margin_m)
    }

    /// The smallest distance between the C-arm and the table over a route, metres, checked as
    /// [`Self::route_clear`] does, when it is below `reach_m` (`None` when they never come
    /// nearer than that).
    pub fn route_distance_m(
        &self,
        suite: &Suite,
        route: &[SuiteState],
        reach_m: f64,
    ) -> Option<f64> {
        let mut least: Option<f64> = None;
        for w in route.windows(2) {
            let span = w[0]
                .carm
                .iter()
                .zip(&w[1].carm)
                .chain(w[0].table.iter().zip(&w[1].table))
                .map(|(a, b)| (b - a).abs())
                .fold(0.0, f64::max);
            let steps = ((span / 0.01).ceil() as usize).max(1);
            for k in 0..=steps {
                let s = super::trajectory::interpolate(&w[0], &w[1], k as f64 / steps as f64);
                if let Some(d) = self.distance_m(suite, &s, least.unwrap_or(reach_m)) {
                    least = Some(least.map_or(d, |l| l.min(d)));
                }
                if least == Some(0.0) {
                    return least;
                }
            }
        }
        least
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carm::system::BuiltinCArm;

    #[test]
    fn the_table_slid_into_the_c_is_found_and_home_is_clear() {
        let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
        let check = TableClearance::new(&suite);
        let home = suite.home();
        assert!(
            check.distance_m(&suite, &home, 0.05).is_none(),
            "home is clear by more than 5 cm"
        );
        // Slide the table toward the stand until its head end is in the C's back.
        let mut into = home.clone();
        let j = suite.joint("table_longitudinal").unwrap();
        suite.set(&mut into, "table_longitudinal", j.upper);
        assert_eq!(check.distance_m(&suite, &into, 0.05), Some(0.0));
        assert!(!check.route_clear(&suite, &[home.clone(), into], 0.02));
        assert!(check.route_clear(&suite, &[home.clone(), home], 0.02));
    }
}
