//! Point clouds in the room frame: the fused view of the suite that the console draws and the
//! virtual test run checks against.
//!
//! A [`PointCloud`] holds positions in metres and optional 8-bit colours. Clouds come from the
//! depth cameras (back-projection and fusion) or from PLY files ([`ply`]).

pub mod fuse;
pub mod ply;
pub mod voxel;

/// A coloured point cloud. Positions are metres in the frame named by the producer (the room frame
/// unless said otherwise).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in metres.
    pub positions_m: Vec<[f32; 3]>,
    /// Per-point sRGB colours; empty when the cloud has no colour.
    pub colors: Vec<[u8; 3]>,
}

/// An axis-aligned box, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The smallest corner.
    pub min_m: [f32; 3],
    /// The largest corner.
    pub max_m: [f32; 3],
}

impl Aabb {
    /// The size along each axis.
    pub fn extent_m(&self) -> [f32; 3] {
        [
            self.max_m[0] - self.min_m[0],
            self.max_m[1] - self.min_m[1],
            self.max_m[2] - self.min_m[2],
        ]
    }

    /// Whether a point lies in the box (its faces included).
    pub fn contains(&self, p: &[f32; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min_m[i] && p[i] <= self.max_m[i])
    }

    /// The centre of the box.
    pub fn center_m(&self) -> [f32; 3] {
        [
            0.5 * (self.max_m[0] + self.min_m[0]),
            0.5 * (self.max_m[1] + self.min_m[1]),
            0.5 * (self.max_m[2] + self.min_m[2]),
        ]
    }
}

impl PointCloud {
    /// The number of points.
    pub fn len(&self) -> usize {
        self.positions_m.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions_m.is_empty()
    }

    /// True when every point has a colour.
    pub fn has_colors(&self) -> bool {
        !self.colors.is_empty() && self.colors.len() == self.positions_m.len()
    }

    /// The bounding box of the finite points, or `None` for an empty cloud.
    pub fn bounds(&self) -> Option<Aabb> {
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for p in &self.positions_m {
            if p.iter().all(|v| v.is_finite()) {
                any = true;
                for i in 0..3 {
                    min[i] = min[i].min(p[i]);
                    max[i] = max[i].max(p[i]);
                }
            }
        }
        any.then_some(Aabb {
            min_m: min,
            max_m: max,
        })
    }
}
