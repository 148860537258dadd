//! Voxel-grid downsampling: one averaged point (and colour) per occupied voxel, in the order the
//! voxels were first hit.
//!
//! The grid takes points one at a time, so the room cloud can stream each view's back-projected
//! pixels straight into it instead of first gathering about a million points per frameset. A
//! voxel's sums live in a vector in first-hit order and the hash map holds only its index: with 5
//! mm voxels nearly every point opens a voxel of its own, so the map's entries are what the
//! caches miss on, and small entries miss less (profiled on `bench cloud-3views`, the map with
//! the sums in it was 57 % of the dense cloud's time).

use rustc_hash::FxHashMap;

use super::PointCloud;
use crate::util::round::floor_i32;

/// Sums of positions and colours, and the count, of one voxel.
type VoxelSum = ([f64; 3], [u32; 3], u32);

/// A voxel grid being filled.
pub struct VoxelGrid {
    inv_voxel: f64,
    /// Voxel cell → index into `sums`.
    index: FxHashMap<(i32, i32, i32), u32>,
    sums: Vec<VoxelSum>,
}

impl VoxelGrid {
    /// An empty grid of `voxel_m` cells, with room for about `points` points.
    pub fn new(voxel_m: f64, points: usize) -> Self {
        // FxHash: the keys are our own integer cells, which need no DoS-resistant hash.
        Self {
            inv_voxel: 1.0 / voxel_m,
            index: FxHashMap::with_capacity_and_hasher(points / 2, Default::default()),
            sums: Vec::with_capacity(points / 2),
        }
    }

    /// Adds a point (room frame, metres) with its colour.
    #[inline]
    pub fn push(&mut self, p_m: [f32; 3], colour: [u8; 3]) {
        // The library's `floor` is a call on targets without a rounding instruction: 6 % of
        // the dense cloud's time.
        let cell = |v: f32| floor_i32(f64::from(v) * self.inv_voxel);
        let key = (cell(p_m[0]), cell(p_m[1]), cell(p_m[2]));
        let next = self.sums.len() as u32;
        let i = *self.index.entry(key).or_insert(next) as usize;
        if i == self.sums.len() {
            self.sums.push(([0.0; 3], [0; 3], 0));
        }
        let e = &mut self.sums[i];
        for k in 0..3 {
            e.0[k] += f64::from(p_m[k]);
            e.1[k] += u32::from(colour[k]);
        }
        e.2 += 1;
    }

    /// The averaged cloud; with `colours`, the averaged colours too.
    pub fn finish(self, colours: bool) -> PointCloud {
        let mut out = PointCloud::default();
        out.positions_m.reserve(self.sums.len());
        if colours {
            out.colors.reserve(self.sums.len());
        }
        for (s, c, n) in self.sums {
            let n = f64::from(n);
            out.positions_m
                .push([(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]);
            if colours {
                out.colors.push([
                    (f64::from(c[0]) / n) as u8,
                    (f64::from(c[1]) / n) as u8,
                    (f64::from(c[2]) / n) as u8,
                ]);
            }
        }
        out
    }
}

/// One averaged point (and colour, when the cloud has colours) per occupied voxel, of a cloud
/// already gathered: what the room cloud's streaming must equal.
#[cfg(test)]
pub(crate) fn voxel_downsample(cloud: &PointCloud, voxel_m: f64) -> PointCloud {
    let colored = cloud.has_colors();
    let mut grid = VoxelGrid::new(voxel_m, cloud.len());
    for (i, p) in cloud.positions_m.iter().enumerate() {
        grid.push(*p, if colored { cloud.colors[i] } else { [0; 3] });
    }
    grid.finish(colored)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_in_one_voxel_average_and_voxels_keep_their_first_hit_order() {
        let cloud = PointCloud {
            positions_m: vec![
                [0.012, 0.0, 0.0],
                [-0.004, 0.001, 0.002],
                [0.018, 0.002, 0.004],
                [-0.002, 0.003, 0.004],
            ],
            colors: vec![[10, 0, 0], [0, 20, 0], [30, 0, 0], [0, 40, 0]],
        };
        let out = voxel_downsample(&cloud, 0.01);
        assert_eq!(out.len(), 2);
        let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-6);
        // The cell at x in [0.01, 0.02) was hit first, the one at [-0.01, 0) second.
        assert!(close(out.positions_m[0], [0.015, 0.001, 0.002]));
        assert!(close(out.positions_m[1], [-0.003, 0.002, 0.003]));
        assert_eq!(out.colors, vec![[20, 0, 0], [0, 30, 0]]);
        // Without colours in, none out.
        let bare = PointCloud {
            colors: Vec::new(),
            ..cloud
        };
        let out = voxel_downsample(&bare, 0.01);
        assert_eq!(out.len(), 2);
        assert!(out.colors.is_empty());
    }
}
