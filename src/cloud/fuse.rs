//! The fused room cloud: back-project each view's depth into the room with its calibration, fuse
//! the views, downsample on a voxel grid (one averaged point per occupied voxel, its colour
//! averaged too), and crop to a box.

use nalgebra::Point3;
use rustc_hash::FxHashMap;

use super::{Aabb, PointCloud};
use crate::geometry::camera::Camera;
use crate::geometry::pixel_rays::PixelRays;
use crate::sensors::View;

/// How to fuse.
#[derive(Clone, Debug, PartialEq)]
pub struct FuseOptions {
    /// Voxel edge for downsampling, metres (0 keeps every point).
    pub voxel_m: f64,
    /// Keep only points inside this box (room frame).
    pub crop: Option<Aabb>,
    /// Use every n-th pixel in each direction (1 = all).
    pub stride: u32,
    /// Ignore returns farther than this, metres.
    pub max_range_m: f64,
    /// Flying-pixel filter: a pixel is kept only when at least two of its eight neighbours agree
    /// with its depth within 1 cm plus this many metres times the squared range (depth noise
    /// grows with the square of the range). Mixed pixels at depth edges, which float between the
    /// foreground and the background, agree with neither and go. 0 turns the filter off.
    pub flying_pixel_tol_at_1m_m: f64,
}

impl FuseOptions {
    /// The dense cloud the collision checks read (the virtual test run and the driver's hook):
    /// every pixel, 5 mm voxels, the whole room.
    pub fn for_collision_checks() -> Self {
        Self {
            voxel_m: 0.005,
            ..Self::default()
        }
    }
}

impl Default for FuseOptions {
    fn default() -> Self {
        Self {
            voxel_m: 0.01,
            crop: None,
            stride: 1,
            max_range_m: 8.0,
            flying_pixel_tol_at_1m_m: 0.004,
        }
    }
}

/// Back-projects one view into the room frame (colour from the aligned RGB image).
pub fn back_project(
    view: &View,
    camera: &Camera,
    stride: u32,
    max_range_m: f64,
    flying_pixel_tol_at_1m_m: f64,
) -> PointCloud {
    let (w, h) = (view.depth.width, view.depth.height);
    let mut cloud = PointCloud::default();
    let stride = stride.max(1);
    let same_size = view.rgb.width == w && view.rgb.height == h;
    let m = camera.room_from_cam.to_homogeneous();
    let rays = PixelRays::new(&camera.intrinsics);
    for y in (0..h).step_by(stride as usize) {
        for x in (0..w).step_by(stride as usize) {
            let d = view.depth.get(x, y);
            if d == 0 {
                continue;
            }
            let z = f64::from(d) * 1e-3;
            if z > max_range_m {
                continue;
            }
            if flying_pixel_tol_at_1m_m > 0.0
                && !agrees_with_neighbours(view, x, y, z, flying_pixel_tol_at_1m_m)
            {
                continue;
            }
            let r = rays.at(x, y) * z;
            let p = m * nalgebra::Vector4::new(r.x, r.y, r.z, 1.0);
            cloud.positions_m.push([p.x as f32, p.y as f32, p.z as f32]);
            if same_size {
                cloud.colors.push(view.rgb.get(x, y));
            }
        }
    }
    cloud
}

/// Whether at least two of the pixel's eight neighbours have a depth within the tolerance.
fn agrees_with_neighbours(view: &View, x: u32, y: u32, z_m: f64, tol_at_1m_m: f64) -> bool {
    let tol_mm = (0.01 + tol_at_1m_m * z_m * z_m) * 1e3;
    let z_mm = z_m * 1e3;
    let (w, h) = (view.depth.width, view.depth.height);
    let mut agree = 0;
    for (dx, dy) in [
        (-1i32, -1i32),
        (0, -1),
        (1, -1),
        (-1, 0),
        (1, 0),
        (-1, 1),
        (0, 1),
        (1, 1),
    ] {
        let (nx, ny) = (x as i32 + dx, y as i32 + dy);
        if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
            continue;
        }
        let d = view.depth.get(nx as u32, ny as u32);
        if d != 0 && (f64::from(d) - z_mm).abs() <= tol_mm {
            agree += 1;
            if agree >= 2 {
                return true;
            }
        }
    }
    false
}

/// Fuses views (each with its camera) into one room cloud.
pub fn fuse(views: &[(&View, &Camera)], opts: &FuseOptions) -> PointCloud {
    let mut all = PointCloud::default();
    for (v, c) in views {
        let mut part = back_project(
            v,
            c,
            opts.stride,
            opts.max_range_m,
            opts.flying_pixel_tol_at_1m_m,
        );
        if part.colors.len() != part.positions_m.len() {
            part.colors = vec![[180, 180, 180]; part.positions_m.len()];
        }
        all.positions_m.extend(part.positions_m);
        all.colors.extend(part.colors);
    }
    if let Some(b) = &opts.crop {
        crop(&mut all, b);
    }
    if opts.voxel_m > 0.0 {
        voxel_downsample(&all, opts.voxel_m)
    } else {
        all
    }
}

/// Keeps the points inside a box.
pub fn crop(cloud: &mut PointCloud, b: &Aabb) {
    let inside = |p: &[f32; 3]| (0..3).all(|i| p[i] >= b.min_m[i] && p[i] <= b.max_m[i]);
    let colored = cloud.has_colors();
    let mut out = PointCloud::default();
    for (i, p) in cloud.positions_m.iter().enumerate() {
        if inside(p) {
            out.positions_m.push(*p);
            if colored {
                out.colors.push(cloud.colors[i]);
            }
        }
    }
    *cloud = out;
}

/// Sums of positions and colours, and the count, of one voxel.
type VoxelSum = ([f64; 3], [u32; 3], u32);

/// One averaged point (and colour) per occupied voxel.
pub fn voxel_downsample(cloud: &PointCloud, voxel_m: f64) -> PointCloud {
    let inv = 1.0 / voxel_m;
    let colored = cloud.has_colors();
    // FxHash: the keys are our own integer cells, which need no DoS-resistant hash.
    let mut cells: FxHashMap<(i32, i32, i32), VoxelSum> =
        FxHashMap::with_capacity_and_hasher(cloud.len() / 4, Default::default());
    let mut order = Vec::new();
    for (i, p) in cloud.positions_m.iter().enumerate() {
        let key = (
            (f64::from(p[0]) * inv).floor() as i32,
            (f64::from(p[1]) * inv).floor() as i32,
            (f64::from(p[2]) * inv).floor() as i32,
        );
        let e = cells.entry(key).or_insert_with(|| {
            order.push(key);
            ([0.0; 3], [0; 3], 0)
        });
        for (k, v) in p.iter().enumerate() {
            e.0[k] += f64::from(*v);
            if colored {
                e.1[k] += u32::from(cloud.colors[i][k]);
            }
        }
        e.2 += 1;
    }
    let mut out = PointCloud::default();
    for key in order {
        let (s, c, n) = cells[&key];
        let n = f64::from(n);
        out.positions_m
            .push([(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]);
        if colored {
            out.colors.push([
                (f64::from(c[0]) / n) as u8,
                (f64::from(c[1]) / n) as u8,
                (f64::from(c[2]) / n) as u8,
            ]);
        }
    }
    out
}

/// The distance from a point to an axis-aligned box's surface.
pub fn distance_to_box_surface(p: Point3<f64>, min: Point3<f64>, max: Point3<f64>) -> f64 {
    let inside = (0..3).all(|i| p[i] >= min[i] && p[i] <= max[i]);
    if inside {
        (0..3)
            .map(|i| (p[i] - min[i]).min(max[i] - p[i]))
            .fold(f64::MAX, f64::min)
    } else {
        let d: f64 = (0..3)
            .map(|i| (min[i] - p[i]).max(0.0).max(p[i] - max[i]).powi(2))
            .sum();
        d.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::geometry::camera::Intrinsics;
    use crate::sensors::{DepthImage, RgbImage};

    /// A wall at 2 m with a box at 1 m in front, and mixed pixels along the box's edge.
    #[test]
    fn flying_pixels_at_a_depth_edge_are_dropped_and_the_surfaces_kept() {
        let (w, h) = (64u32, 48u32);
        let mut depth = vec![2000u16; (w * h) as usize];
        for y in 10..30 {
            for x in 20..40 {
                depth[(y * w + x) as usize] = 1000;
            }
            // Mixed pixels just right of the box's edge, every other row.
            if y % 2 == 0 {
                depth[(y * w + 40) as usize] = 1500;
            }
        }
        let view = View {
            camera: "cam0".into(),
            stamp_ns: 0,
            rgb: Arc::new(RgbImage {
                width: w,
                height: h,
                data: vec![0; (w * h * 3) as usize],
            }),
            depth: Arc::new(DepthImage {
                width: w,
                height: h,
                depth_mm: depth,
            }),
        };
        let cam = Camera {
            name: "cam0".into(),
            intrinsics: Intrinsics::l515_640x480(),
            room_from_cam: nalgebra::Isometry3::identity(),
        };
        let count = |tol: f64| {
            let c = back_project(&view, &cam, 1, 8.0, tol);
            let mixed = c
                .positions_m
                .iter()
                .filter(|p| (p[2] - 1.5).abs() < 0.1)
                .count();
            (c.len(), mixed)
        };
        let (raw, raw_mixed) = count(0.0);
        let (kept, mixed) = count(0.004);
        assert_eq!(raw_mixed, 10);
        assert_eq!(mixed, 0, "flying pixels survive");
        // Everything else stays (the box's own edge and corners included).
        assert_eq!(kept, raw - 10);
    }
}
