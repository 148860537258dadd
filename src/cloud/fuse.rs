//! The fused room cloud: back-project each view's depth into the room with its calibration, fuse
//! the views, downsample on a voxel grid (one averaged point per occupied voxel, its colour
//! averaged too), and crop to a box.

use std::collections::HashMap;

use nalgebra::{Point2, Point3};

use super::{Aabb, PointCloud};
use crate::geometry::camera::Camera;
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
}

impl Default for FuseOptions {
    fn default() -> Self {
        Self {
            voxel_m: 0.01,
            crop: None,
            stride: 1,
            max_range_m: 8.0,
        }
    }
}

/// Back-projects one view into the room frame (colour from the aligned RGB image).
pub fn back_project(view: &View, camera: &Camera, stride: u32, max_range_m: f64) -> PointCloud {
    let (w, h) = (view.depth.width, view.depth.height);
    let mut cloud = PointCloud::default();
    let stride = stride.max(1);
    let same_size = view.rgb.width == w && view.rgb.height == h;
    let m = camera.room_from_cam.to_homogeneous();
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
            let r = camera
                .intrinsics
                .ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
                * z;
            let p = m * nalgebra::Vector4::new(r.x, r.y, r.z, 1.0);
            cloud.positions_m.push([p.x as f32, p.y as f32, p.z as f32]);
            if same_size {
                cloud.colors.push(view.rgb.get(x, y));
            }
        }
    }
    cloud
}

/// Fuses views (each with its camera) into one room cloud.
pub fn fuse(views: &[(&View, &Camera)], opts: &FuseOptions) -> PointCloud {
    let mut all = PointCloud::default();
    for (v, c) in views {
        let mut part = back_project(v, c, opts.stride, opts.max_range_m);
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
    let mut cells: HashMap<(i32, i32, i32), VoxelSum> = HashMap::with_capacity(cloud.len() / 4);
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
