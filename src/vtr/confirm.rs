//! The exact confirmation of a candidate collision region, on the measured points themselves.
//!
//! The sweep finds the voxels that come within reach of the C-arm. A voxel's points can lie
//! anywhere in it, so judging a region by its voxel centres needs the margin plus half a voxel's
//! diagonal, and that raised false alarms for obstacles 2–3 cm away with a 2 cm margin. Here the
//! points that fell into the region's voxels (the room cloud's, and the table model's sampled
//! finely, since the table is known) are measured against the C-arm's link meshes with parry, at
//! every step in which their voxel was within reach. Only the voxels whose centre is within the
//! margin plus the half-diagonal can hold such a point, so only their points are measured. A
//! region with a voxel centre already within the margin less the half-diagonal is settled on its
//! centres ([`centre_distance`]) and needs no points.

use glam::{Affine3A, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use super::grid::GridSpec;
use super::surface::LinkMeshes;

/// The table model's sampling for the exact confirmation, metres (the table is known, so its
/// surface is measured, not just its voxels).
pub(super) const TABLE_FINE_M: f32 = 0.004;

/// What a measured point may be nearer than it looks, metres: a point this far beyond the margin
/// still confirms a region. It allows for the depth noise and for what the cameras do not see of
/// thin things: the flying-pixel filter trims a thin object's silhouette, so the IV pole's
/// hooks (12 mm across) were measured 6 mm farther than they are. With 3 mm the evaluation's
/// test runs missed two such poles the truth had 1.7–1.8 cm from the C-arc; with 5 mm they
/// found all 21 collisions of the 60 runs, with no false alarm there or in 60 runs on other
/// seeds (2000–2059).
pub(super) const POINT_TOLERANCE_M: f32 = 0.005;

/// The smallest exact distance from the links' meshes, over up to 25 of the poses, to up to a
/// hundred of the points (a region's voxel centres); it stops as soon as one is within `enough`.
pub(super) fn centre_distance(
    links: &[usize],
    meshes: &[LinkMeshes],
    poses: &[Vec<Affine3A>],
    points: &[Vec3],
    enough: f32,
) -> f32 {
    use parry3d::query::PointQuery as _;
    let mut exact = f32::INFINITY;
    let n_steps = poses.len().min(25);
    for &link in links {
        for (mesh, link_from_visual) in &meshes[link] {
            for k in 0..n_steps {
                let step = (poses.len() - 1) * k / (n_steps - 1).max(1);
                let inv = (poses[step][link] * *link_from_visual).inverse();
                for c in points.iter().step_by(1 + points.len() / 100) {
                    exact = exact.min(mesh.distance_to_local_point(inv.transform_point3(*c), true));
                    if exact <= enough {
                        return exact;
                    }
                }
            }
        }
    }
    exact
}

/// The points of every candidate region, by region, with the cell each lies in.
pub(super) type RegionPoints = Vec<Vec<(usize, Vec3)>>;

/// Points measured per voxel at most (evenly spread over the voxel's points).
const PER_CELL: usize = 12;

/// The table model's sample points near the regions, room frame: each link's points tested
/// against the regions' bounds carried into the link's frame, and only those inside moved.
pub(super) fn table_points_near(
    table: &[super::surface::LinkSamples],
    link_poses: &[nalgebra::Isometry3<f64>],
    spec: &GridSpec,
    comps: &[Vec<usize>],
) -> Vec<Vec3> {
    let Some((lo, hi)) = bounds(spec, comps.iter().flatten().copied()) else {
        return Vec::new();
    };
    table
        .iter()
        .flat_map(|s| {
            let room_from_link =
                Affine3A::from_mat4(crate::geometry::iso_to_mat4(&link_poses[s.link]));
            let link_from_room = room_from_link.inverse();
            let (mut llo, mut lhi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
            for k in 0..8 {
                let c = Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                let q = link_from_room.transform_point3(c);
                llo = llo.min(q);
                lhi = lhi.max(q);
            }
            // Whole chunks whose ball misses the box are skipped.
            s.chunks
                .par_iter()
                .filter(|c| {
                    let r = Vec3::splat(c.radius);
                    (c.centre + r).cmpge(llo).all() && (c.centre - r).cmple(lhi).all()
                })
                .flat_map_iter(|c| {
                    s.points[c.range.clone()]
                        .iter()
                        .filter(|p| p.cmpge(llo).all() && p.cmple(lhi).all())
                        .map(|p| room_from_link.transform_point3(*p))
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The bounds of these cells, grown by a voxel.
fn bounds(spec: &GridSpec, cells: impl Iterator<Item = usize>) -> Option<(Vec3, Vec3)> {
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    let mut any = false;
    for cell in cells {
        let c = spec.centre(spec.cell_of(cell));
        lo = lo.min(c - spec.voxel);
        hi = hi.max(c + spec.voxel);
        any = true;
    }
    any.then_some((lo, hi))
}

/// Sorts `points` (room frame: the crop's, so only points that count, none of the C-arm itself)
/// and `extra` (the table model's) into the regions whose cells they fall in.
pub(super) fn gather(
    points: &[[f32; 3]],
    extra: &[Vec3],
    spec: &GridSpec,
    comps: &[Vec<usize>],
) -> RegionPoints {
    let comp_of: FxHashMap<usize, usize> = comps
        .iter()
        .enumerate()
        .flat_map(|(k, c)| c.iter().map(move |&cell| (cell, k)))
        .collect();
    let mut member = super::grid::Bits::new(spec.len());
    for &cell in comp_of.keys() {
        member.set(cell);
    }
    let assign = |v: Vec3| -> Option<(usize, usize, Vec3)> {
        let cell = spec.index(spec.cell(v)).filter(|c| member.get(*c))?;
        let k = *comp_of.get(&cell)?;
        Some((k, cell, v))
    };
    // The regions' bounds, to skip most points at the cost of two comparisons.
    let Some((lo, hi)) = bounds(spec, comp_of.keys().copied()) else {
        return vec![Vec::new(); comps.len()];
    };
    let inside = |v: &Vec3| v.cmpge(lo).all() && v.cmple(hi).all();
    let found: Vec<(usize, usize, Vec3)> = points
        .par_chunks(32 * 1024)
        .flat_map_iter(|chunk| {
            chunk
                .iter()
                .map(|p| Vec3::from(*p))
                .filter(inside)
                .filter_map(assign)
                .collect::<Vec<_>>()
        })
        .chain(
            extra
                .par_iter()
                .filter(|v| inside(v))
                .filter_map(|v| assign(*v)),
        )
        .collect();
    let mut per_cell: FxHashMap<usize, Vec<Vec3>> = FxHashMap::default();
    for (_, cell, v) in &found {
        per_cell.entry(*cell).or_default().push(*v);
    }
    let mut out: RegionPoints = vec![Vec::new(); comps.len()];
    for (cell, pts) in per_cell {
        let k = comp_of[&cell];
        let step = pts.len().div_ceil(PER_CELL).max(1);
        out[k].extend(pts.into_iter().step_by(step).map(|p| (cell, p)));
    }
    out
}

/// Which end of a region's contact [`Probe::end_within`] finds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum End {
    /// The first step within the threshold: when the C-arm meets it.
    First,
    /// The last: when the C-arm leaves it.
    Last,
}

/// What a region's points are measured against: the links that reach it, their meshes, the
/// sweep's poses, the grid, and the steps at which each voxel was within the sweep's reach. No
/// part of the C-arm moves more than `step_m` from one step to the next.
pub(super) struct Probe<'a> {
    /// The links that reach the region (robot link indices).
    pub links: &'a [usize],
    /// Every link's exact meshes.
    pub meshes: &'a [LinkMeshes],
    /// The links' poses at each step.
    pub poses: &'a [Vec<Affine3A>],
    /// The voxel grid.
    pub spec: &'a GridSpec,
    /// Per voxel: the first and last steps at which it was within reach, and the links.
    pub hit_steps: &'a FxHashMap<usize, (usize, usize, u64)>,
    /// The most any part of the C-arm moves in one step, metres.
    pub step_m: f32,
}

impl Probe<'_> {
    /// The exact distance from `p` to the links' meshes at `step`, metres.
    fn at(&self, p: Vec3, step: usize) -> f32 {
        use parry3d::query::PointQuery as _;
        let mut d = f32::INFINITY;
        for &link in self.links {
            for (mesh, link_from_visual) in &self.meshes[link] {
                let inv = (self.poses[step][link] * *link_from_visual).inverse();
                d = d.min(mesh.distance_to_local_point(inv.transform_point3(p), true));
            }
        }
        d
    }

    /// The steps at which voxel `cell` was within reach (all of them when it was not listed).
    fn steps_of(&self, cell: usize) -> (usize, usize) {
        let last = self.poses.len() - 1;
        self.hit_steps
            .get(&cell)
            .map_or((0, last), |&(a, b, _)| (a.min(last), b.min(last)))
    }

    /// How many steps a point at distance `d` beyond `threshold` stays beyond it: no sample
    /// moves more than `step_m` a step.
    fn skip(&self, d: f32, threshold: f32) -> usize {
        ((d - threshold) / self.step_m).floor().max(1.0) as usize
    }

    /// The region's smallest distance to the C-arm, metres, or a value within `enough` as soon
    /// as one voxel shows one: each voxel's points (`points`, grouped by voxel) against the
    /// links' meshes at the steps in which the voxel's centre was within `reach` (its points are
    /// within half a diagonal of it). `None` when the region has no points to measure.
    pub(super) fn distance(
        &self,
        points: &[(usize, Vec3)],
        reach: f32,
        enough: f32,
    ) -> Option<f32> {
        if points.is_empty() || self.poses.is_empty() {
            return None;
        }
        let best = by_voxel(points)
            .par_iter()
            .map(|group| {
                let cell = group[0].0;
                let (s0, s1) = self.steps_of(cell);
                let centre = self.spec.centre(self.spec.cell_of(cell));
                let mut best = f32::INFINITY;
                let mut s = s0;
                while s <= s1 {
                    let d = self.at(centre, s);
                    if d > reach {
                        s += self.skip(d, reach);
                        continue;
                    }
                    for (_, p) in group.iter() {
                        best = best.min(self.at(*p, s));
                        if best <= enough {
                            return best;
                        }
                    }
                    s += 1;
                }
                best
            })
            .reduce(|| f32::INFINITY, f32::min);
        Some(best)
    }

    /// The first (or last, by `end`) step at which one of the region's `points` (grouped by
    /// voxel) is within `threshold` of the links' meshes: when the C-arm first meets the region,
    /// or leaves it, where the sweep's steps say only when its voxels were within reach (the
    /// margin, plus the samples' spacing and a voxel's diagonal, about 4.4 cm at 1 cm voxels).
    /// Each voxel is looked at from that end of the steps its centre was within `reach`, up to
    /// the best step found so far. `None` when no point comes within `threshold`.
    pub(super) fn end_within(
        &self,
        points: &[(usize, Vec3)],
        reach: f32,
        threshold: f32,
        end: End,
    ) -> Option<usize> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        if points.is_empty() || self.poses.is_empty() {
            return None;
        }
        // A step's rank: lower is better (earlier for the first, later for the last); no step
        // ranks usize::MAX, which stands for none found.
        let rank = |k: usize| match end {
            End::First => k,
            End::Last => usize::MAX - 1 - k,
        };
        // The voxels reached first (or left last) go first: once one is met, the others need
        // only be looked at up to it.
        let mut groups = by_voxel(points);
        groups.sort_by_key(|g| {
            let (s0, s1) = self.steps_of(g[0].0);
            rank(if end == End::First { s0 } else { s1 })
        });
        let best = AtomicUsize::new(usize::MAX);
        groups.par_iter().for_each(|group| {
            let cell = group[0].0;
            let (s0, s1) = self.steps_of(cell);
            let centre = self.spec.centre(self.spec.cell_of(cell));
            let mut k = Some(if end == End::First { s0 } else { s1 });
            while let Some(s) = k.filter(|s| (s0..=s1).contains(s)) {
                if rank(s) >= best.load(Ordering::Relaxed) {
                    return;
                }
                let d = self.at(centre, s);
                let by = if d > reach {
                    self.skip(d, reach)
                } else if group.iter().any(|(_, p)| self.at(*p, s) <= threshold) {
                    best.fetch_min(rank(s), Ordering::Relaxed);
                    return;
                } else {
                    1
                };
                k = match end {
                    End::First => s.checked_add(by),
                    End::Last => s.checked_sub(by),
                };
            }
        });
        let b = best.into_inner();
        (b != usize::MAX).then(|| match end {
            End::First => b,
            End::Last => usize::MAX - 1 - b,
        })
    }
}

/// Points grouped by voxel (they come sorted by it) into runs of one voxel each.
fn by_voxel(points: &[(usize, Vec3)]) -> Vec<&[(usize, Vec3)]> {
    let mut groups: Vec<&[(usize, Vec3)]> = Vec::new();
    let mut start = 0;
    for i in 1..=points.len() {
        if i == points.len() || points[i].0 != points[start].0 {
            groups.push(&points[start..i]);
            start = i;
        }
    }
    groups
}
