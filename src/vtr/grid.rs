//! A dense voxel grid over the C-arm's workspace: obstacle occupancy with point counts, a dilated
//! "danger" bitset (obstacles grown by the safety margin) for O(1) sweep queries, and a coarse
//! distance field for clearances.

use glam::{IVec3, Vec3};

/// Grid geometry: origin (min corner), voxel size (may differ per axis), dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// The min corner, room frame, metres.
    pub origin: Vec3,
    /// Voxel edge per axis, metres.
    pub voxel: Vec3,
    /// Cells per axis.
    pub dims: IVec3,
}

impl GridSpec {
    /// A grid covering a box.
    pub fn covering(min: Vec3, max: Vec3, voxel: Vec3) -> Self {
        // Cells aligned on the room's origin, so grids of the same voxel size share cells.
        let origin = (min / voxel).floor() * voxel;
        let dims = ((max - origin) / voxel).ceil().as_ivec3().max(IVec3::ONE);
        Self {
            origin,
            voxel,
            dims,
        }
    }

    /// The number of cells.
    pub fn len(&self) -> usize {
        (self.dims.x as usize) * (self.dims.y as usize) * (self.dims.z as usize)
    }

    /// True for a grid with no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The cell of a point (may be outside the grid).
    pub fn cell(&self, p: Vec3) -> IVec3 {
        let f = (p - self.origin) / self.voxel;
        IVec3::new(floor_i32(f.x), floor_i32(f.y), floor_i32(f.z))
    }

    /// The linear index of a cell inside the grid.
    pub fn index(&self, c: IVec3) -> Option<usize> {
        if c.x < 0
            || c.y < 0
            || c.z < 0
            || c.x >= self.dims.x
            || c.y >= self.dims.y
            || c.z >= self.dims.z
        {
            return None;
        }
        Some(
            (c.z as usize * self.dims.y as usize + c.y as usize) * self.dims.x as usize
                + c.x as usize,
        )
    }

    /// The cell of a linear index.
    pub fn cell_of(&self, i: usize) -> IVec3 {
        let x = (i % self.dims.x as usize) as i32;
        let y = ((i / self.dims.x as usize) % self.dims.y as usize) as i32;
        let z = (i / (self.dims.x as usize * self.dims.y as usize)) as i32;
        IVec3::new(x, y, z)
    }

    /// The centre of a cell.
    pub fn centre(&self, c: IVec3) -> Vec3 {
        self.origin + (c.as_vec3() + Vec3::splat(0.5)) * self.voxel
    }
}

/// `x.floor() as i32` without the call into libm that x86-64's baseline instruction set (no
/// SSE4.1 rounding) makes of `floor`: the sweep and the crop ask for millions of cells per run,
/// and the call was a tenth of the test run's time. Saturates like `as` (NaN gives 0).
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// A compact bitset.
#[derive(Clone, Debug, PartialEq)]
pub struct Bits(Vec<u64>);

impl Bits {
    /// `n` cleared bits.
    pub fn new(n: usize) -> Self {
        Self(vec![0; n.div_ceil(64)])
    }

    /// Sets bit `i`.
    pub fn set(&mut self, i: usize) {
        self.0[i >> 6] |= 1 << (i & 63);
    }

    /// Sets every bit that is set in `other` (of the same size).
    pub fn or_assign(&mut self, other: &Bits) {
        for (a, b) in self.0.iter_mut().zip(&other.0) {
            *a |= b;
        }
    }

    /// Whether bit `i` is set.
    pub fn get(&self, i: usize) -> bool {
        self.0[i >> 6] >> (i & 63) & 1 == 1
    }

    /// Calls `f` with every set bit in `lo..=hi`, in order, reading a word at a time.
    pub fn for_each_set_in(&self, lo: usize, hi: usize, mut f: impl FnMut(usize)) {
        if lo > hi {
            return;
        }
        let (w0, w1) = (lo >> 6, hi >> 6);
        for w in w0..=w1 {
            let mut word = self.0[w];
            if w == w0 {
                word &= u64::MAX << (lo & 63);
            }
            if w == w1 && (hi & 63) != 63 {
                word &= (1u64 << ((hi & 63) + 1)) - 1;
            }
            while word != 0 {
                let b = word.trailing_zeros() as usize;
                f((w << 6) | b);
                word &= word - 1;
            }
        }
    }

    /// [`Bits::for_each_set_in`] for a range of at most 64 bits (`start..start + len`): the range
    /// is read as one word, at most two loads and no loop over words, which is what the reach
    /// scan's short rows need.
    pub fn for_each_set_in_short(&self, start: usize, len: usize, mut f: impl FnMut(usize)) {
        debug_assert!((1..=64).contains(&len));
        let (w, off) = (start >> 6, start & 63);
        let mut word = self.0[w] >> off;
        if off != 0 && off + len > 64 {
            word |= self.0[w + 1] << (64 - off);
        }
        if len < 64 {
            word &= (1u64 << len) - 1;
        }
        while word != 0 {
            f(start + word.trailing_zeros() as usize);
            word &= word - 1;
        }
    }

    /// The number of set bits before each 64-bit word, for [`Bits::rank`].
    pub fn word_ranks(&self) -> Vec<u32> {
        let mut total = 0u32;
        self.0
            .iter()
            .map(|w| {
                let before = total;
                total += w.count_ones();
                before
            })
            .collect()
    }

    /// The number of set bits before bit `i` (so a set bit's rank numbers it densely, in index
    /// order); `word_ranks` from [`Bits::word_ranks`].
    pub fn rank(&self, word_ranks: &[u32], i: usize) -> usize {
        let below = self.0[i >> 6] & ((1u64 << (i & 63)) - 1);
        word_ranks[i >> 6] as usize + below.count_ones() as usize
    }
}

/// Occupied cells, from the cell index of every point: (linear index, number of points), in
/// index order.
pub fn occupancy(mut cells: Vec<u32>) -> Vec<(usize, u32)> {
    use rayon::slice::ParallelSliceMut as _;
    cells.par_sort_unstable();
    let mut out: Vec<(usize, u32)> = Vec::new();
    for c in cells {
        match out.last_mut() {
            Some((last, n)) if *last == c as usize => *n += 1,
            _ => out.push((c as usize, 1)),
        }
    }
    out
}

/// Removes speckle: a cell with fewer than `min_points` points and no occupied neighbour among its
/// 26 is dropped. A thin real object (an IV pole) has neighbours along its length and stays.
pub fn despeckle(spec: &GridSpec, cells: &[(usize, u32)], min_points: u32) -> Vec<usize> {
    let mut occupied = Bits::new(spec.len());
    for (i, _) in cells {
        occupied.set(*i);
    }
    cells
        .iter()
        .filter(|(i, n)| {
            if *n >= min_points {
                return true;
            }
            let c = spec.cell_of(*i);
            let mut neighbours = 0;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if (dx, dy, dz) == (0, 0, 0) {
                            continue;
                        }
                        if spec
                            .index(c + IVec3::new(dx, dy, dz))
                            .is_some_and(|j| occupied.get(j))
                        {
                            neighbours += 1;
                        }
                    }
                }
            }
            neighbours >= 2
        })
        .map(|(i, _)| *i)
        .collect()
}

/// Obstacle cells grown by `margin`: a cell is set when some obstacle cell centre lies within
/// `margin` (plus half a voxel diagonal, so nothing between cell centres is missed).
pub fn dilate(spec: &GridSpec, cells: &[usize], margin: f32) -> Bits {
    let mut out = Bits::new(spec.len());
    let reach = margin + 0.5 * spec.voxel.length();
    let r = (Vec3::splat(reach) / spec.voxel).ceil().as_ivec3();
    let mut offsets = Vec::new();
    for dz in -r.z..=r.z {
        for dy in -r.y..=r.y {
            for dx in -r.x..=r.x {
                let d = IVec3::new(dx, dy, dz).as_vec3() * spec.voxel;
                if d.length() <= reach {
                    offsets.push(IVec3::new(dx, dy, dz));
                }
            }
        }
    }
    // Linear offsets for cells whose neighbourhood lies inside the grid.
    let (sx, sy) = (spec.dims.x as isize, spec.dims.y as isize);
    let linear: Vec<isize> = offsets
        .iter()
        .map(|o| (o.z as isize * sy + o.y as isize) * sx + o.x as isize)
        .collect();
    let mark = |part: &[usize]| {
        let mut bits = Bits::new(spec.len());
        for &i in part {
            let c = spec.cell_of(i);
            if (c - r).cmpge(IVec3::ZERO).all() && (c + r).cmplt(spec.dims).all() {
                for d in &linear {
                    bits.set((i as isize + d) as usize);
                }
            } else {
                for o in &offsets {
                    if let Some(j) = spec.index(c + *o) {
                        bits.set(j);
                    }
                }
            }
        }
        bits
    };
    // Two halves in parallel (the machines this runs on have few cores), then merged.
    use rayon::prelude::*;
    let half = cells.len().div_ceil(2).max(1);
    let parts: Vec<Bits> = cells.par_chunks(half).map(mark).collect();
    for p in parts {
        out.or_assign(&p);
    }
    out
}

/// A coarse distance field to the nearest obstacle: the shortest path over 26-neighbours with
/// Euclidean step lengths, capped at `max_m`; `f32::INFINITY` beyond.
///
/// Dial's algorithm: cells wait in buckets one shortest step wide, so a cell is settled when its
/// bucket comes up and is expanded once, where a first-in-first-out search expands it again
/// every time a shorter diagonal route reaches it. Any order of relaxation ends at the same
/// distances (the shortest path sums, bit for bit), so this is only faster.
pub fn distance_field(spec: &GridSpec, cells: &[usize], max_m: f32) -> Vec<f32> {
    let mut d = vec![f32::INFINITY; spec.len()];
    let steps = neighbour_steps(spec);
    // No shortest path in the grid is longer than going along each axis in turn, so there are
    // never more buckets than that needs, whatever the cap (even an infinite one). Distances
    // beyond the last bucket (only from rounding) wait in it, which stays correct.
    let width = spec.voxel.min_element().max(f32::MIN_POSITIVE);
    let longest = (spec.dims.as_vec3() * spec.voxel).element_sum() + spec.voxel.length();
    let last = (max_m.min(longest) / width).min(1e7) as usize + 1;
    let bucket_of = |x: f32| ((x / width) as usize).min(last);
    // Each entry holds the distance it was queued with: a later, shorter one makes it stale.
    let mut buckets: Vec<Vec<(usize, f32)>> = vec![Vec::new(); last + 1];
    for &i in cells {
        d[i] = 0.0;
        buckets[0].push((i, 0.0));
    }
    for b in 0..buckets.len() {
        while let Some((i, queued)) = buckets[b].pop() {
            if d[i] < queued {
                continue;
            }
            let c = spec.cell_of(i);
            for (o, len) in &steps {
                let Some(j) = spec.index(c + *o) else {
                    continue;
                };
                let nd = d[i] + len;
                if nd < d[j] && nd <= max_m {
                    d[j] = nd;
                    // Rounding can keep a step of exactly one width in this bucket; it is then
                    // expanded in this same loop.
                    buckets[bucket_of(nd).max(b)].push((j, nd));
                }
            }
        }
    }
    d
}

/// The 26 neighbour offsets with their lengths, metres.
fn neighbour_steps(spec: &GridSpec) -> Vec<(IVec3, f32)> {
    let mut steps = Vec::new();
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                if (dx, dy, dz) != (0, 0, 0) {
                    let o = IVec3::new(dx, dy, dz);
                    steps.push((o, (o.as_vec3() * spec.voxel).length()));
                }
            }
        }
    }
    steps
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::collections::VecDeque;

    /// The first-in-first-out search [`distance_field`] replaced: the reference it must match.
    fn distance_field_fifo(spec: &GridSpec, cells: &[usize], max_m: f32) -> Vec<f32> {
        let mut d = vec![f32::INFINITY; spec.len()];
        let mut queue = VecDeque::new();
        for &i in cells {
            d[i] = 0.0;
            queue.push_back(i);
        }
        let steps = neighbour_steps(spec);
        while let Some(i) = queue.pop_front() {
            let c = spec.cell_of(i);
            for (o, len) in &steps {
                let Some(j) = spec.index(c + *o) else {
                    continue;
                };
                let nd = d[i] + len;
                if nd < d[j] && nd <= max_m {
                    d[j] = nd;
                    queue.push_back(j);
                }
            }
        }
        d
    }

    #[test]
    fn distance_field_matches_the_fifo_search_bit_for_bit() {
        let mut rng = crate::util::rng::Rng::new(5);
        for voxel in [
            Vec3::splat(0.04),
            Vec3::new(0.12, 0.08, 0.08),
            Vec3::splat(0.01),
        ] {
            let spec = GridSpec {
                origin: Vec3::new(-0.3, 0.2, -1.0),
                voxel,
                dims: IVec3::new(37, 29, 23),
            };
            let cells: Vec<usize> = (0..40)
                .map(|_| (rng.range(0.0, spec.len() as f64) as usize).min(spec.len() - 1))
                .collect();
            for max_m in [0.3, 0.05, 10.0, f32::INFINITY] {
                let fast = distance_field(&spec, &cells, max_m);
                let fifo = distance_field_fifo(&spec, &cells, max_m);
                let reaches = max_m >= voxel.min_element();
                assert_eq!(fast.iter().any(|d| d.is_finite() && *d > 0.0), reaches);
                for (i, (a, b)) in fast.iter().zip(&fifo).enumerate() {
                    assert_eq!(a.to_bits(), b.to_bits(), "cell {i}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn short_ranges_find_the_same_bits_as_long_ones() {
        let mut rng = crate::util::rng::Rng::new(11);
        let mut b = Bits::new(640);
        for _ in 0..200 {
            b.set((rng.range(0.0, 640.0) as usize).min(639));
        }
        for start in 0..576 {
            for len in [1, 2, 13, 63, 64] {
                let (mut short, mut long) = (Vec::new(), Vec::new());
                b.for_each_set_in_short(start, len, |i| short.push(i));
                b.for_each_set_in(start, start + len - 1, |i| long.push(i));
                assert_eq!(short, long, "{start}+{len}");
            }
        }
    }

    #[test]
    fn floor_matches_the_library_floor_everywhere() {
        let mut xs = vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.5,
            -1e-7,
            2.999_999_8,
            -2.999_999_8,
            1e12,
            -1e12,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            i32::MAX as f32,
            i32::MIN as f32,
        ];
        let mut rng = crate::util::rng::Rng::new(7);
        xs.extend((0..10_000).map(|_| rng.range(-500.0, 500.0) as f32));
        for x in xs {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    #[test]
    fn ranks_number_the_set_bits_and_ranges_find_them() {
        let set = [3usize, 64, 65, 130, 190, 191, 255];
        let mut b = Bits::new(256);
        for &i in &set {
            b.set(i);
        }
        let ranks = b.word_ranks();
        for (k, &i) in set.iter().enumerate() {
            assert_eq!(b.rank(&ranks, i), k);
        }
        let mut found = Vec::new();
        b.for_each_set_in(4, 191, |i| found.push(i));
        assert_eq!(found, [64, 65, 130, 190, 191]);
        found.clear();
        b.for_each_set_in(0, 255, |i| found.push(i));
        assert_eq!(found, set);
        found.clear();
        b.for_each_set_in(66, 129, |i| found.push(i));
        assert!(found.is_empty());
    }
}
