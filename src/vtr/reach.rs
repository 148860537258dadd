//! Which obstacle cells the C-arm's sweep comes within reach of, and when.
//!
//! The sweep marks the cells its samples pass (with the first and last step, and the sample
//! sets, as a bitmask). An obstacle cell within `reach` of a marked cell (centre to centre) is a
//! candidate collision, and inherits the union of those steps and sample sets: the exact check
//! later measures only those steps and those links. The scan meets hundreds of thousands of
//! (marked cell, obstacle cell) pairs, so an obstacle cell is numbered by its rank among the
//! obstacle cells (no hashing), and each marked cell's neighbourhood is read a row of bits at
//! a time.

use glam::{IVec3, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use super::grid::{Bits, GridSpec};

/// For every obstacle cell within `reach` (metres) of a swept cell: (first step, last step,
/// sample sets as a bitmask) over the swept cells within reach. `r` is `reach` in cells per
/// axis, rounded up; `obstacles` are the cells set in `is_obstacle`.
pub(super) fn obstacles_within_reach(
    spec: &GridSpec,
    swept: FxHashMap<u32, (usize, usize, u64)>,
    is_obstacle: &Bits,
    obstacles: &[usize],
    reach: f32,
    r: IVec3,
) -> FxHashMap<usize, (usize, usize, u64)> {
    let voxel: Vec3 = spec.voxel;
    let mut offsets: Vec<(IVec3, isize)> = Vec::new();
    let (sx, sy) = (spec.dims.x as isize, spec.dims.y as isize);
    for dz in -r.z..=r.z {
        for dy in -r.y..=r.y {
            for dx in -r.x..=r.x {
                let o = IVec3::new(dx, dy, dz);
                if (o.as_vec3() * voxel).length() <= reach {
                    offsets.push((o, (dz as isize * sy + dy as isize) * sx + dx as isize));
                }
            }
        }
    }
    // In parallel over the swept cells (two halves), merged after. An obstacle cell's rank among
    // the obstacle cells indexes its (first step, last step, links) directly: the scan meets
    // hundreds of thousands of (swept cell, obstacle cell) pairs, too many to hash.
    let mut swept: Vec<(u32, (usize, usize, u64))> = swept.into_iter().collect();
    swept.sort_unstable_by_key(|s| s.0);
    // The same neighbourhood as rows along x (each a run of consecutive cells), for the cells
    // whose neighbourhood lies inside the grid: a row is read a word of bits at a time.
    let mut rows: Vec<(isize, isize, isize)> = Vec::new();
    for (o, delta) in &offsets {
        let base = delta - o.x as isize;
        match rows.last_mut() {
            Some(row) if row.0 == base => row.2 = row.2.max(o.x as isize),
            _ => rows.push((base, o.x as isize, o.x as isize)),
        }
    }
    let word_ranks = is_obstacle.word_ranks();
    let mut by_rank = obstacles.to_vec();
    by_rank.sort_unstable();
    by_rank.dedup();
    let scan = |part: &[(u32, (usize, usize, u64))]| {
        let mut found = vec![(usize::MAX, 0usize, 0u64); by_rank.len()];
        for &(cell, (s0, s1, links)) in part {
            let mut hit = |j: usize| {
                let e = &mut found[is_obstacle.rank(&word_ranks, j)];
                e.0 = e.0.min(s0);
                e.1 = e.1.max(s1);
                e.2 |= links;
            };
            let c = spec.cell_of(cell as usize);
            if (c - r).cmpge(IVec3::ZERO).all() && (c + r).cmplt(spec.dims).all() {
                let cell = cell as isize;
                for &(base, x0, x1) in &rows {
                    let (from, len) = ((cell + base + x0) as usize, (x1 - x0 + 1) as usize);
                    if len <= 64 {
                        is_obstacle.for_each_set_in_short(from, len, &mut hit);
                    } else {
                        is_obstacle.for_each_set_in(from, from + len - 1, &mut hit);
                    }
                }
            } else {
                for (o, _) in &offsets {
                    if let Some(j) = spec.index(c + *o).filter(|&j| is_obstacle.get(j)) {
                        hit(j);
                    }
                }
            }
        }
        found
    };
    let parts: Vec<Vec<(usize, usize, u64)>> = swept
        .par_chunks(swept.len().div_ceil(2).max(1))
        .map(scan)
        .collect();
    let mut first_hit: FxHashMap<usize, (usize, usize, u64)> = FxHashMap::default();
    for (k, &cell) in by_rank.iter().enumerate() {
        let mut e = (usize::MAX, 0usize, 0u64);
        for part in &parts {
            let p = part[k];
            e = (e.0.min(p.0), e.1.max(p.1), e.2 | p.2);
        }
        if e.0 != usize::MAX {
            first_hit.insert(cell, e);
        }
    }
    first_hit
}
