//! The fused room cloud: back-project each view's depth into the room with its calibration,
//! keep what lies in a box, and downsample on a voxel grid (one averaged point per occupied
//! voxel, its colour averaged too; [`super::voxel`]). The pixels stream straight into the grid.

use super::voxel::VoxelGrid;
use super::{Aabb, PointCloud};
use crate::geometry::camera::Camera;
use crate::geometry::pixel_rays::PixelRays;
use crate::sensors::View;
use nalgebra::Point3;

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
    let stride = stride.max(1);
    let pixels = pixels_sampled(view, stride);
    let mut cloud = PointCloud::default();
    cloud.positions_m.reserve(pixels);
    let coloured = view.rgb.width == view.depth.width && view.rgb.height == view.depth.height;
    if coloured {
        cloud.colors.reserve(pixels);
    }
    each_point(
        view,
        camera,
        stride,
        max_range_m,
        flying_pixel_tol_at_1m_m,
        |p, c| {
            cloud.positions_m.push(p);
            if let Some(c) = c {
                cloud.colors.push(c);
            }
        },
    );
    cloud
}

/// How many depth pixels a stride of `stride` visits in a view.
fn pixels_sampled(view: &View, stride: u32) -> usize {
    view.depth.width.div_ceil(stride) as usize * view.depth.height.div_ceil(stride) as usize
}

/// Calls `f` with each back-projected pixel of a view (room frame, metres) and its colour, when
/// the RGB image is aligned with the depth image (the same size).
fn each_point(
    view: &View,
    camera: &Camera,
    stride: u32,
    max_range_m: f64,
    flying_pixel_tol_at_1m_m: f64,
    mut f: impl FnMut([f32; 3], Option<[u8; 3]>),
) {
    let (w, h) = (view.depth.width, view.depth.height);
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
            f(
                [p.x as f32, p.y as f32, p.z as f32],
                same_size.then(|| view.rgb.get(x, y)),
            );
        }
    }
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

/// Fuses views (each with its camera) into one room cloud. A view whose colour image is not
/// aligned with its depth colours its points grey.
pub fn fuse(views: &[(&View, &Camera)], opts: &FuseOptions) -> PointCloud {
    const GREY: [u8; 3] = [180, 180, 180];
    let inside = |p: &[f32; 3]| opts.crop.as_ref().is_none_or(|b| b.contains(p));
    let stride = opts.stride.max(1);
    let pixels: usize = views.iter().map(|(v, _)| pixels_sampled(v, stride)).sum();
    let each = |f: &mut dyn FnMut([f32; 3], [u8; 3])| {
        for (v, c) in views {
            let tol = opts.flying_pixel_tol_at_1m_m;
            each_point(v, c, stride, opts.max_range_m, tol, |p, colour| {
                if inside(&p) {
                    f(p, colour.unwrap_or(GREY));
                }
            });
        }
    };
    if opts.voxel_m > 0.0 {
        // Straight into the grid: the full-resolution cloud is never gathered.
        let mut grid = VoxelGrid::new(opts.voxel_m, pixels);
        each(&mut |p, c| grid.push(p, c));
        grid.finish(true)
    } else {
        let mut all = PointCloud::default();
        each(&mut |p, c| {
            all.positions_m.push(p);
            all.colors.push(c);
        });
        all
    }
}

/// Keeps the points inside a box, of a cloud already gathered: what the streaming must equal.
#[cfg(test)]
fn crop(cloud: &mut PointCloud, b: &Aabb) {
    let colored = cloud.has_colors();
    let mut out = PointCloud::default();
    for (i, p) in cloud.positions_m.iter().enumerate() {
        if b.contains(p) {
            out.positions_m.push(*p);
            if colored {
                out.colors.push(cloud.colors[i]);
            }
        }
    }
    *cloud = out;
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

    /// The simulated suite's first frameset, fused as the collision checks fuse it but cropped
    /// to the table's surroundings: streaming the pixels into the grid gives exactly the cloud
    /// that gathering, cropping and downsampling them gives.
    #[test]
    fn streaming_into_the_grid_is_gathering_cropping_and_downsampling() {
        let s = crate::sim::Scenario::by_name_or_path("cluttered").unwrap();
        let sim = crate::sim::SimulatedSuite::new(s, 3).unwrap();
        let (fs, _) = sim.frame(0, &sim.initial_state);
        let views: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
        let opts = FuseOptions {
            crop: Some(Aabb {
                min_m: [-1.0, -1.5, -0.5],
                max_m: [1.0, 1.5, 1.5],
            }),
            ..FuseOptions::for_collision_checks()
        };
        let mut gathered = PointCloud::default();
        for (v, c) in &views {
            let part = back_project(v, c, 1, opts.max_range_m, opts.flying_pixel_tol_at_1m_m);
            gathered.positions_m.extend(part.positions_m);
            gathered.colors.extend(part.colors);
        }
        let raw = gathered.len();
        crop(&mut gathered, opts.crop.as_ref().unwrap());
        assert!(gathered.len() < raw * 9 / 10, "the box must crop");
        let want = super::super::voxel::voxel_downsample(&gathered, opts.voxel_m);
        let got = fuse(&views, &opts);
        assert!(got.len() > 10_000 && got.len() < gathered.len());
        assert_eq!(got.positions_m, want.positions_m);
        assert_eq!(got.colors, want.colors);
    }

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
