//! The test run's last stage: from the cells the sweep came near to collision regions.
//!
//! The hit cells fall into connected components. Each is confirmed, or dropped, by the exact
//! distance from the C-arm's meshes to its voxel centres or to its measured points (the room
//! cloud's and the table model's, sampled finely), and timed by the first and last steps at
//! which one of them is within the margin ([`confirm::Probe`]). The confirmed pieces that lie
//! together and are met over the same stretch are joined into one contact ([`contact`]); the
//! regions are numbered in the order the sweep meets them.

use std::collections::BTreeSet;

use glam::{Affine3A, IVec3, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use super::advice::{classify, suggest};
use super::confirm;
use super::contact;
use super::grid::GridSpec;
use super::result::{Region, Step, VtrConfig};
use super::surface::LinkSamples;
use crate::carm::system::{Suite, SuiteState};

/// What the sweep found, for the regions to be made of.
pub(super) struct Sweep<'a> {
    /// The voxel grid.
    pub spec: &'a GridSpec,
    /// Per obstacle voxel within the sweep's reach: the first and last steps at which it was
    /// within reach, and the links (a bit per entry of `samples`).
    pub first_hit: &'a FxHashMap<usize, (usize, usize, u64)>,
    /// The C-arm's samples, per link.
    pub samples: &'a [LinkSamples],
    /// The links' poses at each step.
    pub poses: &'a [Vec<Affine3A>],
    /// The steps: times and joint states.
    pub steps: &'a [(f64, SuiteState)],
    /// The steps as reported (the propeller angle of each).
    pub step_out: &'a [Step],
    /// The cloud's points kept by the crop and the subtraction, room frame.
    pub kept_points: &'a [[f32; 3]],
    /// The state the sweep starts from (the table's pose for its model).
    pub start: &'a SuiteState,
    /// The most any part of the C-arm moves in one step, metres.
    pub step_m: f32,
}

/// The confirmed regions, in the order met and numbered so, and their voxels (centres, with the
/// step each is first within reach at).
pub(super) fn regions(
    sweep: &Sweep<'_>,
    suite: &Suite,
    config: &VtrConfig,
) -> (Vec<Region>, Vec<([f32; 3], usize)>) {
    let Sweep {
        spec,
        first_hit,
        samples,
        poses,
        steps,
        step_out,
        kept_points,
        start,
        step_m: vmin,
    } = *sweep;
    let voxel = Vec3::from(config.voxel_m);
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
    let room_from_top = suite.patient_surface(&suite.pose(start));
    let exact_meshes = super::surface::cached_meshes(&suite.carm.robot);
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
        let mut table_poses = Vec::new();
        suite.table.robot.forward(&start.table, &mut table_poses);
        let table_points = confirm::table_points_near(&table_fine, &table_poses, spec, &these);
        // The crop kept exactly the points that count (inside, above the floor, not the C-arm).
        let gathered = confirm::gather(kept_points, &table_points, spec, &these);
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
                poses,
                spec,
                hit_steps: first_hit,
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
                .then(|| probe.end_within(points, reach_m, within_m, confirm::End::First))
                .flatten()
                .unwrap_or(s0)
                .clamp(s0, s1);
            // And when it leaves it: the last such step.
            let leaves = confirmed
                .then(|| probe.end_within(points, reach_m, within_m, confirm::End::Last))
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
    (regions, hit_voxels)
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
