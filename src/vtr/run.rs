//! The virtual test run's pipeline; see the module docs of [`crate::vtr`].

use std::time::Instant;

use glam::{Affine3A, IVec3, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use super::grid::{Bits, GridSpec, despeckle, dilate, distance_field, occupancy};
pub use super::result::{
    CLEARANCE_CAP_M, Obstruction, Region, Step, Verdict, VtrConfig, VtrError, VtrResult, VtrTimings,
};
use super::surface::LinkSamples;
pub use super::trajectory::protocol_trajectory;
use super::workspace::Workspace;
use super::zone::CArmZone;
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// One chunk of the cloud after the crop and the C-arm's subtraction.
struct CropPart {
    /// The kept points' cell indices.
    cells: Vec<u32>,
    /// The kept points.
    points: Vec<[f32; 3]>,
    /// Points removed as the C-arm's own.
    removed: usize,
    /// Non-finite points.
    bad: usize,
}

/// Runs the test run of a trajectory (times and joint states, first one = the C-arm's pose now)
/// against a room cloud.
pub fn run(
    cloud: &PointCloud,
    suite: &Suite,
    trajectory: &[(f64, SuiteState)],
    config: &VtrConfig,
) -> Result<VtrResult, VtrError> {
    run_on(cloud, suite, trajectory, config, true)
}

/// [`run`] on a cloud the C-arm's own surface was already taken out of, where the C-arm stood
/// when the cloud was captured: nothing more is subtracted. For a piece of a longer path, whose
/// first pose is not where the cameras saw the C-arm: subtracting there took out what the C-arm
/// had come near on the way (a drape at the table's side, 2–5 cm from the C where the piece
/// began, was taken out and the C swept through it unseen). The caller has checked the cloud as
/// it was captured ([`check_units`], the share of non-finite points) and may have cropped it to
/// the path's reach: here it may be empty, and then nothing is in the way.
pub(crate) fn run_subtracted(
    cloud: &PointCloud,
    suite: &Suite,
    trajectory: &[(f64, SuiteState)],
    config: &VtrConfig,
) -> Result<VtrResult, VtrError> {
    run_on(cloud, suite, trajectory, config, false)
}

/// Refuses a cloud no test run can be made on: an empty one, or one in millimetres (a room in
/// metres has its points within metres of the origin; in millimetres, the typical point is
/// hundreds to thousands away: the median distance decides, a few stray points far away do
/// not).
pub(crate) fn check_units(cloud: &PointCloud) -> Result<(), VtrError> {
    let total = cloud.len();
    if total == 0 {
        return Err(VtrError::EmptyCloud);
    }
    let mut reach: Vec<f32> = cloud
        .positions_m
        .iter()
        .step_by(1 + total / 4096)
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| p[0].abs().max(p[1].abs()).max(p[2].abs()))
        .collect();
    if !reach.is_empty() {
        let mid = reach.len() / 2;
        let (_, median, _) = reach.select_nth_unstable_by(mid, f32::total_cmp);
        if *median > 40.0 {
            let extent = cloud.bounds().map_or(*median, |b| {
                let e = b.extent_m();
                e[0].max(e[1]).max(e[2])
            });
            return Err(VtrError::LooksLikeMillimetres { extent_m: extent });
        }
    }
    Ok(())
}

/// [`run`], subtracting the C-arm at the trajectory's first pose only if `subtract`.
fn run_on(
    cloud: &PointCloud,
    suite: &Suite,
    trajectory: &[(f64, SuiteState)],
    config: &VtrConfig,
    subtract: bool,
) -> Result<VtrResult, VtrError> {
    let t_all = Instant::now();
    let first = trajectory.first().ok_or(VtrError::NoTrajectory)?;
    let total = cloud.len();
    if subtract {
        check_units(cloud)?;
    }
    let mut warnings = Vec::new();
    let voxel = Vec3::from(config.voxel_m);
    let vmin = voxel.min_element();
    let Workspace {
        samples,
        spacing,
        steps,
        poses,
        spec,
    } = Workspace::new(suite, trajectory, config);
    let samples: &[LinkSamples] = &samples;
    // The C-arm's own surface at its current pose, as the cameras saw it.
    let zone = subtract.then(|| {
        CArmZone::with_samples(suite, samples, spacing, &poses[0], config.subtract_margin_m)
    });
    // Crop and subtract in parallel; each kept point becomes its cell index, and is kept for the
    // exact check of the regions. Most of the room lies outside the workspace: two comparisons
    // turn those points away. (The non-finite points are counted here too: a cloud that is
    // mostly NaN is refused.)
    let (crop_lo, crop_hi) = Workspace::crop_box_of(&spec);
    let parts: Vec<CropPart> = cloud
        .positions_m
        .par_chunks(32 * 1024)
        .map(|chunk| {
            let mut cells = Vec::new();
            let mut points = Vec::new();
            let (mut removed, mut bad) = (0usize, 0usize);
            for p in chunk {
                let v = Vec3::from(*p);
                if !v.is_finite() {
                    bad += 1;
                    continue;
                }
                if !(v.cmpge(crop_lo).all() && v.cmplt(crop_hi).all())
                    || config.floor_z_m.is_some_and(|f| v.z < f)
                {
                    continue;
                }
                let Some(i) = spec.index(spec.cell(v)) else {
                    continue;
                };
                if zone.as_ref().is_some_and(|z| z.contains(v)) {
                    removed += 1;
                } else {
                    cells.push(i as u32);
                    points.push(*p);
                }
            }
            CropPart {
                cells,
                points,
                removed,
                bad,
            }
        })
        .collect();
    let bad: usize = parts.iter().map(|p| p.bad).sum();
    if bad * 2 > total {
        return Err(VtrError::NonFinite { bad, total });
    }
    let removed: usize = parts.iter().map(|p| p.removed).sum();
    let n_kept = parts.iter().map(|p| p.cells.len()).sum();
    let mut kept: Vec<u32> = Vec::with_capacity(n_kept);
    let mut kept_points: Vec<[f32; 3]> = Vec::with_capacity(n_kept);
    for part in &parts {
        kept.extend_from_slice(&part.cells);
        kept_points.extend_from_slice(&part.points);
    }
    drop(parts);
    // The table is known: its model at its reported state joins the obstacles, so even the parts
    // no camera sees (the underside, the far edge) count.
    let table_points = super::surface::cached(&suite.table.robot, vmin.min(0.02));
    let mut table_poses = Vec::new();
    suite.table.robot.forward(&first.1.table, &mut table_poses);
    for s in table_points.iter() {
        let m = Affine3A::from_mat4(crate::geometry::iso_to_mat4(&table_poses[s.link]));
        for p in &s.points {
            let q = m.transform_point3(*p);
            if let Some(i) = spec.index(spec.cell(q)) {
                // Enough copies that a table voxel is never speckle.
                for _ in 0..config.min_points {
                    kept.push(i as u32);
                }
            }
        }
    }
    if subtract && removed == 0 {
        warnings.push("The C-arm subtraction found no points near the C-arm: the cameras' calibration may be off, or the cloud is not in the room frame.".into());
    }
    let t_crop = t_all.elapsed().as_secs_f64() * 1e3;
    // Voxelize, despeckle, dilate.
    let t1 = Instant::now();
    let occ = occupancy(kept);
    let obstacles = despeckle(&spec, &occ, config.min_points);
    let mut is_obstacle = Bits::new(spec.len());
    for &i in &obstacles {
        is_obstacle.set(i);
    }
    // Where a sample may be within reach of an obstacle, on a grid of twice the voxel size (an
    // eighth of the cells to grow): the reach grows by both half-diagonals, so it only errs
    // toward marking more cells, which the exact neighbourhood scan below then sorts out.
    let medium = GridSpec {
        origin: spec.origin,
        voxel: voxel * 2.0,
        dims: (spec.dims + IVec3::ONE) / 2,
    };
    let mut medium_cells: Vec<usize> = obstacles
        .iter()
        .filter_map(|&i| medium.index(medium.cell(spec.centre(spec.cell_of(i)))))
        .collect();
    medium_cells.sort_unstable();
    medium_cells.dedup();
    let coarse = GridSpec {
        origin: spec.origin,
        voxel: voxel * 4.0,
        dims: (spec.dims + IVec3::splat(3)) / 4,
    };
    let mut coarse_cells: Vec<usize> = obstacles
        .iter()
        .filter_map(|&i| coarse.index(coarse.cell(spec.centre(spec.cell_of(i)))))
        .collect();
    coarse_cells.sort_unstable();
    coarse_cells.dedup();
    // The two grids are independent: grow one while the other's distances spread.
    let (danger, dist) = rayon::join(
        || {
            dilate(
                &medium,
                &medium_cells,
                config.margin_m
                    + spacing * std::f32::consts::FRAC_1_SQRT_2
                    + 0.5 * voxel.length()
                    + 0.5 * medium.voxel.length(),
            )
        },
        || distance_field(&coarse, &coarse_cells, CLEARANCE_CAP_M),
    );
    let t_vox = t1.elapsed().as_secs_f64() * 1e3;
    // Sweep.
    let t2 = Instant::now();
    // A sample marks its cell when the cell may be within reach of an obstacle; the obstacle cells
    // near each marked cell are found once per cell after the sweep (consecutive steps mark the
    // same cells, so this is far cheaper than searching around every sample at every step).
    let reach = config.margin_m + spacing * std::f32::consts::FRAC_1_SQRT_2 + voxel.length();
    let r = (Vec3::splat(reach) / voxel).ceil().as_ivec3();
    let coarse_diag = coarse.voxel.length();
    let dist_at = |q: Vec3| {
        coarse
            .index(coarse.cell(q))
            .map_or(f32::INFINITY, |ci| dist[ci])
    };
    // Links that do not move along the trajectory are checked at the first step only.
    let moving: Vec<bool> = samples
        .iter()
        .map(|s| {
            poses
                .iter()
                .any(|p| !p[s.link].abs_diff_eq(poses[0][s.link], 1e-6))
        })
        .collect();
    let per_step: Vec<(Vec<(u32, u16)>, f32)> = poses
        .par_iter()
        .enumerate()
        .map(|(k, pose)| {
            let mut hits = Vec::new();
            let mut clearance = f32::INFINITY;
            for (si, s) in samples.iter().enumerate() {
                if k > 0 && !moving[si] {
                    continue;
                }
                let m = pose[s.link];
                for chunk in &s.chunks {
                    // Cull a chunk whose ball is farther from every obstacle than the margin.
                    let cq = m.transform_point3(chunk.centre);
                    let d = dist_at(cq);
                    clearance = clearance.min((d - chunk.radius).max(0.0));
                    if d > chunk.radius + reach + coarse_diag {
                        continue;
                    }
                    for p in &s.points[chunk.range.clone()] {
                        let q = m.transform_point3(*p);
                        clearance = clearance.min(dist_at(q));
                        let Some(mi) = medium.index(medium.cell(q)) else {
                            continue;
                        };
                        if danger.get(mi)
                            && let Some(i) = spec.index(spec.cell(q))
                        {
                            hits.push((i as u32, si as u16));
                        }
                    }
                }
            }
            hits.sort_unstable();
            hits.dedup();
            (hits, clearance)
        })
        .collect();
    let t_sweep = t2.elapsed().as_secs_f64() * 1e3;
    // Aggregate.
    let t3 = Instant::now();
    let propeller = suite.carm.robot.joint_slot("propeller");
    // Swept cells near obstacles, with the steps and links that pass them.
    // (first step, last step, links as a bitmask over `samples`)
    let mut swept: FxHashMap<u32, (usize, usize, u64)> = FxHashMap::default();
    for (step, (hits, _)) in per_step.iter().enumerate() {
        for &(cell, link) in hits {
            let e = swept.entry(cell).or_insert((step, step, 0));
            e.0 = e.0.min(step);
            e.1 = e.1.max(step);
            e.2 |= 1u64 << link.min(63);
        }
    }
    // Obstacle cells within reach of a swept cell (cell centre to cell centre).
    let first_hit =
        super::reach::obstacles_within_reach(&spec, swept, &is_obstacle, &obstacles, reach, r);
    let mut new_hits = vec![0usize; steps.len()];
    for (first_step, _, _) in first_hit.values() {
        new_hits[*first_step] += 1;
    }
    let step_out: Vec<Step> = steps
        .iter()
        .zip(&per_step)
        .enumerate()
        .map(|(k, ((t, s), (_, c)))| Step {
            t_s: *t,
            propeller_deg: propeller.map(|p| s.carm[p].to_degrees()),
            clearance_m: c.min(CLEARANCE_CAP_M),
            joints: suite.flatten(s),
            new_hits: new_hits[k],
        })
        .collect();
    let (regions, hit_voxels) = super::regions::regions(
        &super::regions::Sweep {
            spec: &spec,
            first_hit: &first_hit,
            samples,
            poses: &poses,
            steps: &steps,
            step_out: &step_out,
            kept_points: &kept_points,
            start: &first.1,
            step_m: vmin,
        },
        suite,
        config,
    );
    // The first contact: the first region's (regions are in the order met).
    let first_collision = regions.first().map(|g| {
        let s = steps
            .partition_point(|(t, _)| *t < g.time_range_s[0])
            .min(steps.len() - 1);
        (steps[s].0, step_out[s].propeller_deg)
    });
    let t_regions = t3.elapsed().as_secs_f64() * 1e3;
    Ok(VtrResult {
        verdict: if regions.is_empty() {
            Verdict::Clear
        } else {
            Verdict::Collision
        },
        regions,
        steps: step_out,
        first_collision,
        hit_voxels,
        obstacle_voxels: obstacles.len(),
        carm_points_removed: removed,
        warnings,
        voxel_m: config.voxel_m,
        timings: VtrTimings {
            crop_subtract_ms: t_crop,
            voxelize_ms: t_vox,
            sweep_ms: t_sweep,
            regions_ms: t_regions,
            total_ms: t_all.elapsed().as_secs_f64() * 1e3,
        },
    })
}
