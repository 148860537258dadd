//! A naive test run with parry alone, as a reference: the same inputs and steps, but every point
//! and every voxel asks parry for its exact distance to every link mesh (behind a bounding-box
//! test). The benchmark times it against [`super::run()`], and the tests check that the fast run
//! finds every voxel this one finds.

use std::collections::{HashMap, HashSet};

use glam::{Affine3A, IVec3, Vec3};
use parry3d::query::PointQuery as _;
use parry3d::shape::TriMesh;

use super::run::VtrConfig;
use super::trajectory::{fine_steps, link_pose};
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// What the naive run finds.
#[derive(Clone, Debug, PartialEq)]
pub struct BaselineResult {
    /// The voxels (integer cell coordinates at the config's voxel size) within the margin of the
    /// swept C-arm.
    pub hit_cells: HashSet<IVec3>,
    /// Obstacle voxels after the crop and the subtraction.
    pub obstacle_voxels: usize,
}

struct LinkMesh {
    link: usize,
    link_from_visual: Affine3A,
    mesh: TriMesh,
    lo: Vec3,
    hi: Vec3,
}

fn meshes(suite: &Suite) -> Vec<LinkMesh> {
    let mut out = Vec::new();
    for (li, link) in suite.carm.robot.links.iter().enumerate() {
        for vis in &link.visuals {
            let Some((lo, hi)) = vis.mesh.bounds() else {
                continue;
            };
            let Ok(mesh) = TriMesh::new(vis.mesh.positions.clone(), vis.mesh.triangles.clone())
            else {
                continue;
            };
            out.push(LinkMesh {
                link: li,
                link_from_visual: Affine3A::from_mat4(crate::geometry::iso_to_mat4(
                    &vis.link_from_visual,
                )),
                mesh,
                lo,
                hi,
            });
        }
    }
    out
}

/// The world box of a mesh box under a transform.
fn world_box(m: &Affine3A, lo: Vec3, hi: Vec3) -> (Vec3, Vec3) {
    (0..8).fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(a, b), k| {
            let p = m.transform_point3(Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            ));
            (a.min(p), b.max(p))
        },
    )
}

/// Runs the naive test run.
pub fn naive(
    cloud: &PointCloud,
    suite: &Suite,
    trajectory: &[(f64, SuiteState)],
    config: &VtrConfig,
) -> BaselineResult {
    let voxel = Vec3::from(config.voxel_m);
    let links = meshes(suite);
    let samples = super::surface::cached(&suite.carm.robot, voxel.min_element().max(0.02));
    let steps = fine_steps(suite, &samples, trajectory, voxel.min_element());
    let poses: Vec<Vec<Affine3A>> = steps.iter().map(|(_, s)| link_pose(suite, s)).collect();
    let per_step: Vec<Vec<(Affine3A, Vec3, Vec3)>> = poses
        .iter()
        .map(|pose| {
            links
                .iter()
                .map(|l| {
                    let m = pose[l.link] * l.link_from_visual;
                    let (lo, hi) = world_box(&m, l.lo, l.hi);
                    (m.inverse(), lo, hi)
                })
                .collect()
        })
        .collect();
    let reach = config.margin_m + 0.5 * voxel.length();
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for step in &per_step {
        for (_, a, b) in step {
            lo = lo.min(*a);
            hi = hi.max(*b);
        }
    }
    lo -= Vec3::splat(reach);
    hi += Vec3::splat(reach);
    // Crop and subtract, point by point.
    let start = &per_step[0];
    let mut cells: HashMap<IVec3, u32> = HashMap::new();
    let add = |p: Vec3, cells: &mut HashMap<IVec3, u32>| {
        *cells.entry((p / voxel).floor().as_ivec3()).or_default() += 1;
    };
    for p in &cloud.positions_m {
        let v = Vec3::from(*p);
        if !v.is_finite()
            || v.cmplt(lo).any()
            || v.cmpgt(hi).any()
            || config.floor_z_m.is_some_and(|f| v.z < f)
        {
            continue;
        }
        let near_carm = links.iter().zip(start).any(|(l, (inv, a, b))| {
            let m = Vec3::splat(config.subtract_margin_m);
            v.cmpge(*a - m).all()
                && v.cmple(*b + m).all()
                && l.mesh
                    .distance_to_local_point(inv.transform_point3(v), true)
                    <= config.subtract_margin_m
        });
        if !near_carm {
            add(v, &mut cells);
        }
    }
    // The table's model, as the fast run adds it.
    let table = super::surface::cached(&suite.table.robot, voxel.min_element().min(0.02));
    let mut table_poses = Vec::new();
    suite
        .table
        .robot
        .forward(&trajectory[0].1.table, &mut table_poses);
    for s in table.iter() {
        let m = Affine3A::from_mat4(crate::geometry::iso_to_mat4(&table_poses[s.link]));
        for p in &s.points {
            let q = m.transform_point3(*p);
            if q.cmpge(lo).all() && q.cmple(hi).all() {
                *cells.entry((q / voxel).floor().as_ivec3()).or_default() += config.min_points;
            }
        }
    }
    let obstacles: Vec<IVec3> = cells
        .iter()
        .filter(|(c, n)| {
            **n >= config.min_points || {
                let mut neighbours = 0;
                for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let d = IVec3::new(dx, dy, dz);
                            if d != IVec3::ZERO && cells.contains_key(&(**c + d)) {
                                neighbours += 1;
                            }
                        }
                    }
                }
                neighbours >= 2
            }
        })
        .map(|(c, _)| *c)
        .collect();
    // The sweep: every voxel centre against every link at every step.
    let mut hit_cells = HashSet::new();
    for step in &per_step {
        for (l, (inv, a, b)) in links.iter().zip(step) {
            for c in &obstacles {
                if hit_cells.contains(c) {
                    continue;
                }
                let centre = (c.as_vec3() + 0.5) * voxel;
                if centre.cmplt(*a - reach).any() || centre.cmpgt(*b + reach).any() {
                    continue;
                }
                let d = l
                    .mesh
                    .distance_to_local_point(inv.transform_point3(centre), true);
                if d <= reach {
                    hit_cells.insert(*c);
                }
            }
        }
    }
    BaselineResult {
        hit_cells,
        obstacle_voxels: obstacles.len(),
    }
}
