//! The virtual test run's pipeline; see the module docs of [`crate::vtr`].

use std::collections::BTreeSet;
use std::time::Instant;

use glam::{Affine3A, IVec3, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use super::advice::{classify, suggest};
use super::confirm;
use super::contact;
use super::grid::{Bits, GridSpec, despeckle, dilate, distance_field, occupancy};
pub use super::result::{
    CLEARANCE_CAP_M, Obstruction, Region, Step, Verdict, VtrConfig, VtrError, VtrResult, VtrTimings,
};
use super::surface::LinkSamples;
pub use super::trajectory::protocol_trajectory;
use super::workspace::Workspace;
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
        lo,
        hi,
        pad,
        spec,
    } = Workspace::new(suite, trajectory, config);
    let samples: &[LinkSamples] = &samples;
    // Subtract the C-arm at its current pose.
    let subtract_spec = GridSpec::covering(
        lo - pad,
        hi + pad,
        Vec3::splat(config.subtract_margin_m.max(0.005) * 0.5),
    );
    let sub = &subtract_spec;
    let mut carm_cells: Vec<usize> = samples
        .par_iter()
        .filter(|_| subtract)
        .flat_map_iter(|s| {
            let m = poses[0][s.link];
            s.points
                .iter()
                .filter_map(move |p| sub.index(sub.cell(m.transform_point3(*p))))
        })
        .collect();
    carm_cells.par_sort_unstable();
    carm_cells.dedup();
    let carm_zone = dilate(&subtract_spec, &carm_cells, config.subtract_margin_m);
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
                if subtract
                    && subtract_spec
                        .index(subtract_spec.cell(v))
                        .is_some_and(|i| carm_zone.get(i))
                {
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
    // Connected components (26-connectivity) of the hit cells.
    let mut cells: Vec<usize> = first_hit.keys().copied().collect();
    cells.sort_unstable();
    let mut label: FxHashMap<usize, usize> = FxHashMap::default();
    let mut comps: Vec<Vec<usize>> = Vec::new();
    for &c in &cells {
        if label.contains_key(&c) {
            continue;
        }
        let id = comps.len();
        let mut stack = vec![c];
        let mut comp = Vec::new();
        label.insert(c, id);
        while let Some(x) = stack.pop() {
            comp.push(x);
            let xc = spec.cell_of(x);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let Some(j) = spec.index(xc + IVec3::new(dx, dy, dz)) else {
                            continue;
                        };
                        if first_hit.contains_key(&j) && !label.contains_key(&j) {
                            label.insert(j, id);
                            stack.push(j);
                        }
                    }
                }
            }
        }
        comps.push(comp);
    }
    comps.sort_by_key(|c| std::cmp::Reverse(c.len()));
    let room_from_top = suite.patient_surface(&suite.pose(&first.1));
    let exact_meshes = super::surface::cached_meshes(&suite.carm.robot);
    // The measured points in the candidate regions: the room cloud's, and the table model's
    // sampled finely.
    // Each region on its own, in parallel: its extent, steps and links, and a first exact check
    // with parry on its voxel centres. A centre within the margin less half a voxel's diagonal
    // settles it: every point of that voxel is within the margin.
    let half_diagonal = 0.5 * voxel.length();
    let sure_within = config.margin_m - half_diagonal;
    let metas: Vec<RegionMeta> = comps
        .par_iter()
        .map(|comp| {
            let centres: Vec<Vec3> = comp.iter().map(|&c| spec.centre(spec.cell_of(c))).collect();
            let (s0, s1) = comp.iter().fold((usize::MAX, 0), |(a, b), c| {
                (a.min(first_hit[c].0), b.max(first_hit[c].1))
            });
            let mask = comp.iter().fold(0u64, |m, c| m | first_hit[c].2);
            let links: Vec<usize> = (0..samples.len().min(64))
                .filter(|i| mask >> i & 1 == 1)
                .collect();
            let link_ids: Vec<usize> = links.iter().map(|&li| samples[li].link).collect();
            let centre_m = confirm::centre_distance(
                &link_ids,
                &exact_meshes,
                &poses[s0..=s1],
                &centres,
                sure_within,
            );
            RegionMeta {
                centres,
                s0,
                s1,
                links,
                link_ids,
                centre_m,
            }
        })
        .collect();
    // The others are judged on their measured points: the room cloud's, and the table model's
    // sampled finely.
    let undecided: Vec<usize> = (0..comps.len())
        .filter(|&k| config.confirm_on_points && metas[k].centre_m > sure_within)
        .collect();
    let mut region_points = vec![Vec::new(); comps.len()];
    if !undecided.is_empty() {
        let these: Vec<Vec<usize>> = undecided.iter().map(|&k| comps[k].clone()).collect();
        let table_fine = super::surface::cached(&suite.table.robot, confirm::TABLE_FINE_M);
        let table_points = confirm::table_points_near(&table_fine, &table_poses, &spec, &these);
        // The crop kept exactly the points that count (inside, above the floor, not the C-arm).
        let gathered = confirm::gather(&kept_points, &table_points, &spec, &these);
        for (k, pts) in undecided.iter().zip(gathered) {
            region_points[*k] = pts;
        }
    }
    let mut regions: Vec<Region> = metas
        .par_iter()
        .enumerate()
        .map(|(id, meta)| {
            let RegionMeta {
                centres,
                s0,
                s1,
                links,
                link_ids,
                centre_m,
            } = meta;
            let (s0, s1) = (*s0, *s1);
            let centroid = centres.iter().fold(Vec3::ZERO, |a, b| a + *b) / centres.len() as f32;
            let (rlo, rhi) = centres.iter().fold(
                (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |(a, b), p| (a.min(*p), b.max(*p)),
            );
            let link_names: Vec<String> = links
                .iter()
                .map(|&i| samples[i].name.clone())
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            let probe = confirm::Probe {
                links: link_ids,
                meshes: &exact_meshes,
                poses: &poses,
                spec: &spec,
                hit_steps: &first_hit,
                step_m: vmin,
            };
            // Settled by a centre, or by the measured points (the link meshes against them at
            // the steps their voxels were within reach), or, with no points, by the centres with
            // half a voxel's diagonal more.
            let measured = (config.confirm_on_points && *centre_m > sure_within)
                .then(|| {
                    probe.distance(
                        &region_points[id],
                        config.margin_m + half_diagonal + confirm::POINT_TOLERANCE_M,
                        config.margin_m + confirm::POINT_TOLERANCE_M,
                    )
                })
                .flatten();
            let (exact, confirmed) = match measured {
                _ if *centre_m <= sure_within => (*centre_m, true),
                Some(d) => (d, d <= config.margin_m + confirm::POINT_TOLERANCE_M),
                None => (
                    *centre_m,
                    *centre_m <= config.margin_m + half_diagonal + 1e-4,
                ),
            };
            // When the C-arm first meets it: the first step at which a measured point is within
            // the margin (and the tolerance), or, settled on the centres, a centre within the
            // margin plus half a voxel's diagonal (a point of that voxel may be within the
            // margin then). The sweep's own first step is when its voxels came within reach.
            let on_points = measured.is_some() && !region_points[id].is_empty();
            let centre_points: Vec<(usize, Vec3)>;
            let (points, reach_m, within_m) = if on_points {
                (
                    &region_points[id][..],
                    config.margin_m + half_diagonal + confirm::POINT_TOLERANCE_M,
                    config.margin_m + confirm::POINT_TOLERANCE_M,
                )
            } else {
                centre_points = comps[id]
                    .iter()
                    .map(|&c| (c, spec.centre(spec.cell_of(c))))
                    .collect();
                let within = config.margin_m + half_diagonal + 1e-4;
                (&centre_points[..], within, within)
            };
            let contact = confirmed
                .then(|| probe.first_within(points, reach_m, within_m))
                .flatten()
                .unwrap_or(s0)
                .clamp(s0, s1);
            // And when it leaves it: the last such step.
            let leaves = confirmed
                .then(|| probe.last_within(points, reach_m, within_m))
                .flatten()
                .unwrap_or(s1)
                .clamp(contact, s1);
            let angle = |k: usize| step_out[k].propeller_deg;
            let angle_range_deg = match (angle(contact), angle(leaves)) {
                (Some(a), Some(b)) => Some([a.min(b), a.max(b)]),
                _ => None,
            };
            Region {
                id,
                centroid_m: centroid.into(),
                min_m: rlo.into(),
                max_m: rhi.into(),
                voxels: centres.len(),
                time_range_s: [steps[contact].0, steps[leaves].0],
                angle_range_deg,
                suggestion: suggest(centroid, rhi.z, room_from_top.as_ref(), &link_names),
                what: classify(centroid, rhi.z, room_from_top.as_ref()),
                links: link_names,
                confirmed,
                exact_distance_m: exact,
                piece_boxes_m: vec![(rlo.into(), rhi.into())],
            }
        })
        .collect();
    let confirmed_comps: Vec<usize> = regions
        .iter()
        .filter(|r| r.confirmed)
        .map(|r| r.id)
        .collect();
    regions.retain(|r| r.confirmed);
    // Pieces that lie together and are met over the same stretch are one contact.
    let pieces: Vec<contact::Piece<'_>> = regions
        .iter()
        .map(|r| contact::Piece {
            centres: &metas[r.id].centres,
            steps: (metas[r.id].s0, metas[r.id].s1),
            what: r.what,
        })
        .collect();
    let groups = contact::contacts(&pieces, contact::BRIDGE_M, contact::STEP_GAP);
    let mut regions: Vec<Region> = groups
        .iter()
        .map(|g| {
            let parts: Vec<&Region> = g.iter().map(|&k| &regions[k]).collect();
            if parts.len() == 1 {
                return parts[0].clone();
            }
            let mut joined = contact::join(&parts);
            let c = Vec3::from(joined.centroid_m);
            // What it is and what to do, from the joined place (as for a single piece).
            joined.what = classify(c, joined.max_m[2], room_from_top.as_ref());
            joined.suggestion = suggest(c, joined.max_m[2], room_from_top.as_ref(), &joined.links);
            joined
        })
        .collect();
    // In the order the run meets them (at the same moment, the larger first): the first is
    // what the C-arm meets first, where a refusal shows it.
    regions.sort_by(|a, b| {
        a.time_range_s[0]
            .total_cmp(&b.time_range_s[0])
            .then(b.voxels.cmp(&a.voxels))
    });
    for (i, r) in regions.iter_mut().enumerate() {
        r.id = i;
    }
    let confirmed_cells: BTreeSet<usize> = confirmed_comps
        .iter()
        .flat_map(|&i| comps[i].iter().copied())
        .collect();
    let hit_voxels: Vec<([f32; 3], usize)> = confirmed_cells
        .iter()
        .map(|c| (spec.centre(spec.cell_of(*c)).into(), first_hit[c].0))
        .collect();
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

/// A candidate region's facts, before it is confirmed.
struct RegionMeta {
    /// Its voxel centres.
    centres: Vec<Vec3>,
    /// The first and last steps at which any of its voxels was within reach.
    s0: usize,
    s1: usize,
    /// The C-arm samples' link sets that reached it, and their robot link indices.
    links: Vec<usize>,
    link_ids: Vec<usize>,
    /// The exact distance of its centres (stopping once within the margin less half a voxel's
    /// diagonal), metres.
    centre_m: f32,
}
