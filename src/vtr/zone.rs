//! The C-arm's own zone: the points of a room cloud within a margin of the C-arm's surface at one
//! joint state. The cameras see the C-arm too; those points are its own surface, not obstacles,
//! and the test run takes them out before it sweeps ([`super::run`]), as the move check does
//! before it carries the table ([`super::hook`], [`super::ride`]).
//!
//! The margin is exact: a point is in the zone if and only if its distance to the C-arm's meshes
//! is at most the margin. (The test run used to mark 2.5 cm cells and grow them, which took out
//! points up to 11 cm from the C-arm: an obstacle that close could be taken for the C-arm.) Most
//! points are settled on the surface samples alone: one within the margin of a sample is within
//! the margin of the surface; one farther than the margin plus the samples' coverage radius from
//! every sample is farther than the margin from the surface. Only the thin band between goes to
//! parry's exact distance.

use std::sync::Arc;

use glam::{Affine3A, IVec3, Vec3};
use rayon::prelude::*;

use super::surface::{LinkMeshes, LinkSamples};
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// The surface samples' spacing, metres: every point of the surface is within 0.71 × this of a
/// sample, so the band left to the exact distance is 1.4 cm thick. (Few points lie in it: 1 cm
/// samples, four times as many to place, cost more than they saved.)
const ZONE_SPACING_M: f32 = 0.02;

/// The points within `margin_m` of the C-arm's surface at one joint state.
pub(super) struct CArmZone {
    /// The samples (room frame), sorted by cell.
    samples: Vec<Vec3>,
    /// Per cell (x fastest), where its samples start in `samples`; one more entry at the end.
    starts: Vec<u32>,
    /// The grid's corner, its cells' side (at least the margin plus the coverage radius, so the
    /// samples that decide a point lie in its cell or a neighbour) and its size in cells.
    origin: Vec3,
    cell: f32,
    dims: IVec3,
    /// The margin, metres.
    margin: f32,
    /// The margin plus the samples' coverage radius.
    reach: f32,
    /// Per link, its exact meshes and, for each, the mesh-from-room transform at this state.
    meshes: Arc<Vec<LinkMeshes>>,
    mesh_from_room: Vec<Vec<Affine3A>>,
}

impl CArmZone {
    /// The zone of the C-arm of `suite` at `at`, `margin_m` deep.
    pub(super) fn new(suite: &Suite, at: &SuiteState, margin_m: f32) -> Self {
        let samples = super::surface::cached(&suite.carm.robot, ZONE_SPACING_M);
        let pose = super::trajectory::link_pose(suite, at);
        Self::with_samples(suite, &samples, ZONE_SPACING_M, &pose, margin_m)
    }

    /// The zone from surface samples at `spacing_m` (every point of the surface within
    /// `spacing_m / √2` of one) and the links' poses `pose` (room from link) at that state.
    pub(super) fn with_samples(
        suite: &Suite,
        samples: &[LinkSamples],
        spacing_m: f32,
        pose: &[Affine3A],
        margin_m: f32,
    ) -> Self {
        let margin = margin_m.max(0.0);
        let reach = margin + spacing_m * std::f32::consts::FRAC_1_SQRT_2 + 1e-4;
        let cell = reach.max(0.005);
        let mut room: Vec<Vec3> = Vec::with_capacity(samples.iter().map(|s| s.points.len()).sum());
        room.par_extend(samples.par_iter().flat_map_iter(|s| {
            let m = pose[s.link];
            s.points.iter().map(move |p| m.transform_point3(*p))
        }));
        let (lo, hi) = room.iter().fold(
            (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let (origin, dims) = if room.is_empty() {
            (Vec3::ZERO, IVec3::ZERO)
        } else {
            // Two cells of padding: the samples lie in cells 2 to dims − 3, so a point in the
            // outer ring (or beyond it) has none in its neighbourhood.
            let origin = lo - Vec3::splat(2.0 * cell);
            (
                origin,
                ((hi - origin) / cell).floor().as_ivec3() + IVec3::splat(3),
            )
        };
        let n_cells =
            (dims.x.max(0) as usize) * (dims.y.max(0) as usize) * (dims.z.max(0) as usize);
        // A counting sort of the samples by cell.
        let index = |p: Vec3| -> usize {
            let c = ((p - origin) / cell).floor().as_ivec3();
            ((c.z * dims.y + c.y) * dims.x + c.x) as usize
        };
        let cells: Vec<usize> = room.par_iter().map(|p| index(*p)).collect();
        let mut starts = vec![0u32; n_cells + 1];
        for &c in &cells {
            starts[c + 1] += 1;
        }
        for i in 0..n_cells {
            starts[i + 1] += starts[i];
        }
        let mut next = starts.clone();
        let mut sorted = vec![Vec3::ZERO; room.len()];
        for (p, &c) in room.iter().zip(&cells) {
            sorted[next[c] as usize] = *p;
            next[c] += 1;
        }
        let meshes = super::surface::cached_meshes(&suite.carm.robot);
        let mesh_from_room = meshes
            .iter()
            .enumerate()
            .map(|(link, ms)| {
                ms.iter()
                    .map(|(_, link_from_mesh)| (pose[link] * *link_from_mesh).inverse())
                    .collect()
            })
            .collect();
        Self {
            samples: sorted,
            starts,
            origin,
            cell,
            dims,
            margin,
            reach,
            meshes,
            mesh_from_room,
        }
    }

    /// Whether `v` (room frame) is within the margin of the C-arm's surface.
    pub(super) fn contains(&self, v: Vec3) -> bool {
        let c = ((v - self.origin) / self.cell).floor().as_ivec3();
        // A point in the grid's outer ring or beyond has no sample within reach.
        if c.cmplt(IVec3::ONE).any() || c.cmpge(self.dims - IVec3::ONE).any() {
            return false;
        }
        let (m2, r2) = (self.margin * self.margin, self.reach * self.reach);
        // Most points near the C-arm are its own surface: a sample in their own cell is within
        // the margin, so that cell goes first.
        let own = ((c.z * self.dims.y + c.y) * self.dims.x + c.x) as usize;
        let own_samples = &self.samples[self.starts[own] as usize..self.starts[own + 1] as usize];
        if own_samples.iter().any(|p| p.distance_squared(v) <= m2) {
            return true;
        }
        let mut in_band = false;
        for dz in -1..=1 {
            for dy in -1..=1 {
                // The three cells of a row are one run of samples.
                let row = ((c.z + dz) * self.dims.y + c.y + dy) * self.dims.x + c.x;
                let (a, b) = (
                    self.starts[row as usize - 1] as usize,
                    self.starts[row as usize + 2] as usize,
                );
                for p in &self.samples[a..b] {
                    let d2 = p.distance_squared(v);
                    if d2 <= m2 {
                        return true;
                    }
                    in_band |= d2 <= r2;
                }
            }
        }
        in_band && self.within_margin(v)
    }

    /// Whether the exact distance from `v` (room frame) to the C-arm's meshes is at most the
    /// margin: only the meshes whose box, grown by the margin, holds the point are measured.
    fn within_margin(&self, v: Vec3) -> bool {
        use parry3d::query::PointQuery as _;
        let m = Vec3::splat(self.margin);
        self.meshes
            .iter()
            .zip(&self.mesh_from_room)
            .flat_map(|(ms, invs)| ms.iter().zip(invs))
            .any(|((mesh, _), inv)| {
                let q = inv.transform_point3(v);
                let b = mesh.local_aabb();
                q.cmpge(b.mins - m).all()
                    && q.cmple(b.maxs + m).all()
                    && mesh.distance_to_local_point(q, true) <= self.margin
            })
    }

    /// The exact distance from `v` (room frame) to the C-arm's meshes, metres: every mesh
    /// measured (the tests' reference).
    #[cfg(test)]
    fn exact_distance(&self, v: Vec3) -> f32 {
        use parry3d::query::PointQuery as _;
        let mut d = f32::INFINITY;
        for (ms, invs) in self.meshes.iter().zip(&self.mesh_from_room) {
            for ((mesh, _), inv) in ms.iter().zip(invs) {
                d = d.min(mesh.distance_to_local_point(inv.transform_point3(v), true));
            }
        }
        d
    }

    /// The cloud without the points in the zone.
    pub(super) fn remove_from(&self, cloud: &PointCloud) -> PointCloud {
        let keep: Vec<bool> = cloud
            .positions_m
            .par_iter()
            .map(|p| !self.contains(Vec3::from(*p)))
            .collect();
        let pick = |i: &usize| keep[*i];
        PointCloud {
            positions_m: (0..cloud.positions_m.len())
                .filter(pick)
                .map(|i| cloud.positions_m[i])
                .collect(),
            colors: if cloud.colors.len() == keep.len() {
                (0..keep.len())
                    .filter(pick)
                    .map(|i| cloud.colors[i])
                    .collect()
            } else {
                Vec::new()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carm::system::BuiltinCArm;

    /// Points set off the faces of every C-arm link at home, 0 to 12 cm along the face's normal
    /// (either side; some end up nearer another face), room frame.
    fn points_off_the_faces(suite: &Suite, n_per_link: usize) -> Vec<Vec3> {
        let pose = super::super::trajectory::link_pose(suite, &suite.home());
        let mut rng = crate::util::rng::Rng::new(11);
        let mut out = Vec::new();
        for (link, l) in suite.carm.robot.links.iter().enumerate() {
            for vis in &l.visuals {
                let m = pose[link]
                    * Affine3A::from_mat4(crate::geometry::iso_to_mat4(&vis.link_from_visual));
                let tris = &vis.mesh.triangles;
                if tris.is_empty() {
                    continue;
                }
                for _ in 0..n_per_link {
                    let t = tris[rng.below(tris.len())];
                    let [a, b, c] = t.map(|i| m.transform_point3(vis.mesh.positions[i as usize]));
                    let Some(normal) = (b - a).cross(c - a).try_normalize() else {
                        continue;
                    };
                    let (mut u, mut w) = (rng.uniform() as f32, rng.uniform() as f32);
                    if u + w > 1.0 {
                        (u, w) = (1.0 - u, 1.0 - w);
                    }
                    let side = if rng.chance(0.5) { 1.0 } else { -1.0 };
                    let d = rng.range(0.0, 0.12) as f32;
                    out.push(a + (b - a) * u + (c - a) * w + normal * side * d);
                }
            }
        }
        out
    }

    #[test]
    fn the_zone_holds_exactly_the_points_within_the_margin_of_the_c_arm() {
        let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
        let margin = 0.05;
        let zone = CArmZone::new(&suite, &suite.home(), margin);
        let points = points_off_the_faces(&suite, 600);
        // Per 1 cm of exact distance: points, and points in the zone.
        let mut bins = [(0usize, 0usize); 13];
        for p in &points {
            let d = zone.exact_distance(*p);
            let inside = zone.contains(*p);
            if (d - margin).abs() > 1e-4 {
                assert_eq!(inside, d <= margin, "a point {d:.4} m from the C-arm");
            }
            let bin = &mut bins[((d / 0.01) as usize).min(12)];
            bin.0 += 1;
            bin.1 += usize::from(inside);
        }
        eprintln!("points per cm of distance (all, in the zone): {bins:?}");
        // The band the samples alone cannot settle, and each side of the margin, were tried.
        for (cm, (all, _)) in bins.iter().enumerate().take(12) {
            assert!(
                *all >= 50,
                "only {all} points {cm}-{} cm from the C-arm",
                cm + 1
            );
        }
    }

    #[test]
    fn the_test_run_takes_out_the_points_within_its_margin_of_the_c_arm_and_no_others() {
        let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
        let config = super::super::VtrConfig::default();
        let points = points_off_the_faces(&suite, 300);
        let zone = CArmZone::new(&suite, &suite.home(), config.subtract_margin_m);
        let floor = config.floor_z_m.unwrap_or(f32::MIN);
        let near = points
            .iter()
            .filter(|p| p.z >= floor && zone.exact_distance(**p) <= config.subtract_margin_m)
            .count();
        let cloud = PointCloud {
            positions_m: points.iter().map(|p| p.to_array()).collect(),
            colors: Vec::new(),
        };
        let result = super::super::run(&cloud, &suite, &[(0.0, suite.home())], &config).unwrap();
        assert!(near > 1000, "{near} points near the C-arm");
        assert_eq!(
            result.carm_points_removed,
            near,
            "of {} points",
            points.len()
        );
    }
}
