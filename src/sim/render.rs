//! The CPU renderer of the simulated cameras: a z-buffer rasterizer with near-plane clipping,
//! deferred Lambert shading in linear light, and the RGB-D sensor model.
//!
//! The depth sensor model (L515-like): noise that grows with the square of the range, flying
//! pixels and holes at depth edges, dropouts on dark or shiny surfaces and at grazing angles,
//! random holes, 1 mm quantization and a range limit. Every random draw is a hash of the seed, the
//! view and the pixel, so a frame renders the same on any machine and in any thread order.

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use super::scenario::SensorSpec;
use super::world::{World, linear_to_srgb};
use crate::geometry::camera::Camera;

/// What one camera sees, with the renderer's truth.
#[derive(Clone, Debug)]
pub struct RenderedView {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// sRGB colour, row-major, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// The sensor's depth, millimetres along the optical axis, 0 = no return.
    pub depth_mm: Vec<u16>,
    /// The true depth (metres along the optical axis), 0 where nothing is hit.
    pub true_depth_m: Vec<f32>,
    /// The object index seen at each pixel (`u32::MAX` = none).
    pub object: Vec<u32>,
}

const NEAR: f32 = 0.05;

struct Raster {
    w: usize,
    h: usize,
    depth: Vec<f32>,
    object: Vec<u32>,
    tri: Vec<u32>,
    /// Perspective-correct barycentric weights of vertices 0 and 1.
    bary: Vec<[f32; 2]>,
}

/// A 64-bit mix (SplitMix64's finalizer), for per-pixel random numbers.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Standard normal values, drawn once: a per-pixel draw is a table lookup by hash.
fn gaussian_table() -> &'static [f32; 4096] {
    static TABLE: std::sync::OnceLock<[f32; 4096]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = crate::util::rng::Rng::new(0x5eed);
        std::array::from_fn(|_| rng.normal() as f32)
    })
}

/// Linear light (0..1) to an 8-bit sRGB level, through a table.
fn srgb8(v: f32) -> f32 {
    static LUT: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    let lut = LUT.get_or_init(|| {
        (0..=4096)
            .map(|i| linear_to_srgb(i as f32 / 4096.0) * 255.0)
            .collect()
    });
    lut[(v.clamp(0.0, 1.0) * 4096.0) as usize]
}

/// Clips a triangle (camera frame) against z >= NEAR; returns 0, 1 or 2 triangles.
fn clip_near(tri: [Vec3; 3]) -> Vec<[Vec3; 3]> {
    let inside: Vec<bool> = tri.iter().map(|p| p.z >= NEAR).collect();
    let n_in = inside.iter().filter(|b| **b).count();
    match n_in {
        3 => vec![tri],
        0 => vec![],
        _ => {
            let mut poly = Vec::with_capacity(4);
            for i in 0..3 {
                let (a, b) = (tri[i], tri[(i + 1) % 3]);
                let (ia, ib) = (inside[i], inside[(i + 1) % 3]);
                if ia {
                    poly.push(a);
                }
                if ia != ib {
                    let t = (NEAR - a.z) / (b.z - a.z);
                    poly.push(a + (b - a) * t);
                }
            }
            (1..poly.len() - 1)
                .map(|k| [poly[0], poly[k], poly[k + 1]])
                .collect()
        }
    }
}

/// The rasterizer's inside test at a pixel centre: the barycentric weights, when none is
/// negative (`inv` is one over the triangle's signed doubled area).
#[inline(always)]
fn inside(s: &[Vec3; 3], inv: f32, x: f32, y: f32) -> Option<(f32, f32, f32)> {
    let w0 = ((s[1].x - x) * (s[2].y - y) - (s[1].y - y) * (s[2].x - x)) * inv;
    let w1 = ((s[2].x - x) * (s[0].y - y) - (s[2].y - y) * (s[0].x - x)) * inv;
    let w2 = 1.0 - w0 - w1;
    (w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0).then_some((w0, w1, w2))
}

/// The pixels of a triangle's row that can pass the rasterizer's inside test: a conservative
/// span, so that the test itself (the same arithmetic as without it) stays the arbiter and the
/// image is the same to the bit. Each edge's barycentric weight is linear in x along a row; its
/// root, widened by more than the test's rounding can move it, bounds the span. Without it
/// every pixel of the triangle's bounding box was tested, twice the triangle's own area.
struct RowSpan {
    /// Per edge: the weight's slope in x and the parts of its offset (constant, per unit y),
    /// with its sign made that of the inside.
    edges: [(f64, f64, f64); 3],
    /// Per edge, how far its root may be off, pixels (an edge too flat to bound x has none).
    margin: [Option<f64>; 3],
    bbox: (i64, i64),
}

impl RowSpan {
    fn new(s: [Vec3; 3], area: f32, bbox: (i64, i64)) -> Self {
        let sign = f64::from(area.signum());
        let v: [(f64, f64); 3] = s.map(|p| (f64::from(p.x), f64::from(p.y)));
        // The weight of vertex i is ((x_j − x)(y_k − y) − (y_j − y)(x_k − x)) / area, with j, k
        // the next two vertices: slope (y_j − y_k), offset x_j y_k − y_j x_k + y (x_k − x_j).
        let edge = |j: usize, k: usize| {
            let ((xj, yj), (xk, yk)) = (v[j], v[k]);
            (
                sign * (yj - yk),
                sign * (xj * yk - yj * xk),
                sign * (xk - xj),
            )
        };
        let edges = [edge(1, 2), edge(2, 0), edge(0, 1)];
        // The f32 test's rounding: a few ulps of products of coordinates as large as these.
        let m = v
            .iter()
            .map(|(x, y)| x.abs().max(y.abs()))
            .fold(1024.0f64, f64::max);
        let slack = 16.0 * f64::from(f32::EPSILON) * m * m;
        let margin = edges.map(|(b, _, _)| (b.abs() > 0.05).then(|| 2.0 + slack / b.abs()));
        Self {
            edges,
            margin,
            bbox,
        }
    }

    /// The row's pixel span at pixel-centre height `y`, within the bounding box (empty when
    /// `x0 > x1`).
    fn at(&self, y: f32) -> (i64, i64) {
        let (mut lo, mut hi) = (self.bbox.0 as f64, self.bbox.1 as f64);
        let y = f64::from(y);
        for ((b, c, cy), margin) in self.edges.iter().zip(&self.margin) {
            let Some(margin) = margin else { continue };
            // Inside where b·x + c + cy·y ≥ 0, x the pixel centre (px + 0.5).
            let root = -(c + cy * y) / b - 0.5;
            if *b > 0.0 {
                lo = lo.max(root - margin);
            } else {
                hi = hi.min(root + margin);
            }
        }
        (
            lo.floor().max(self.bbox.0 as f64) as i64,
            hi.ceil().min(self.bbox.1 as f64) as i64,
        )
    }
}

/// Rasterizes the world for one camera: vertices are moved into the camera frame once, then
/// horizontal bands of the image are filled in parallel (each band keeps the triangles that
/// touch it), which balances three views over any number of cores.
fn rasterize(world: &World, cam: &Camera) -> Raster {
    let k = &cam.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let cam_from_room = crate::geometry::iso_to_mat4(&cam.room_from_cam.inverse());
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    // Screen-space triangles: (x, y, 1/z) per vertex, with object and triangle ids.
    let mut screen: Vec<([Vec3; 3], u32, u32, bool)> = Vec::new();
    let mut cam_pts: Vec<Vec3> = Vec::new();
    for (oi, obj) in world.objects.iter().enumerate() {
        cam_pts.clear();
        cam_pts.extend(
            obj.mesh
                .positions
                .iter()
                .map(|p| cam_from_room.transform_point3(*p)),
        );
        if cam_pts.iter().all(|p| p.z < NEAR) {
            continue;
        }
        for (ti, t) in obj.mesh.triangles.iter().enumerate() {
            let v = t.map(|i| cam_pts[i as usize]);
            if v.iter().all(|p| p.z < NEAR) {
                continue;
            }
            let clipped = v.iter().any(|p| p.z < NEAR);
            for tri in clip_near(v) {
                let s = tri.map(|p| Vec3::new(fx * p.x / p.z + cx, fy * p.y / p.z + cy, 1.0 / p.z));
                let area =
                    (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[1].y - s[0].y) * (s[2].x - s[0].x);
                if area.abs() < 1e-9 {
                    continue;
                }
                let (minx, maxx) = (
                    s.iter().map(|p| p.x).fold(f32::INFINITY, f32::min),
                    s.iter().map(|p| p.x).fold(f32::NEG_INFINITY, f32::max),
                );
                let (miny, maxy) = (
                    s.iter().map(|p| p.y).fold(f32::INFINITY, f32::min),
                    s.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max),
                );
                if maxx < 0.0 || maxy < 0.0 || minx > w as f32 || miny > h as f32 {
                    continue;
                }
                screen.push((s, oi as u32, ti as u32, clipped));
            }
        }
    }
    const BANDS: usize = 8;
    let band_h = h.div_ceil(BANDS);
    type Band = (Vec<f32>, Vec<u32>, Vec<u32>, Vec<[f32; 2]>);
    let bands: Vec<Band> = (0..BANDS)
        .into_par_iter()
        .map(|b| {
            let (y0, y1) = (b * band_h, ((b + 1) * band_h).min(h));
            let n = (y1.saturating_sub(y0)) * w;
            let (mut depth, mut object, mut tri_id) =
                (vec![f32::INFINITY; n], vec![u32::MAX; n], vec![u32::MAX; n]);
            let mut bary = vec![[0f32; 2]; n];
            for (s, oi, ti, clipped) in &screen {
                let miny = s
                    .iter()
                    .map(|p| p.y)
                    .fold(f32::INFINITY, f32::min)
                    .floor()
                    .max(y0 as f32) as i64;
                let maxy = s
                    .iter()
                    .map(|p| p.y)
                    .fold(f32::NEG_INFINITY, f32::max)
                    .ceil()
                    .min(y1 as f32 - 1.0) as i64;
                if miny > maxy {
                    continue;
                }
                let minx = s
                    .iter()
                    .map(|p| p.x)
                    .fold(f32::INFINITY, f32::min)
                    .floor()
                    .max(0.0) as i64;
                let maxx = s
                    .iter()
                    .map(|p| p.x)
                    .fold(f32::NEG_INFINITY, f32::max)
                    .ceil()
                    .min(w as f32 - 1.0) as i64;
                if minx > maxx {
                    continue;
                }
                let area =
                    (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[1].y - s[0].y) * (s[2].x - s[0].x);
                let inv = 1.0 / area;
                let span = RowSpan::new(*s, area, (minx, maxx));
                for py in miny..=maxy {
                    let y = py as f32 + 0.5;
                    let row = (py as usize - y0) * w;
                    let (span_x0, span_x1) = span.at(y);
                    for px in span_x0..=span_x1 {
                        let Some((w0, w1, w2)) = inside(s, inv, px as f32 + 0.5, y) else {
                            continue;
                        };
                        let z = 1.0 / (w0 * s[0].z + w1 * s[1].z + w2 * s[2].z);
                        let idx = row + px as usize;
                        if z < depth[idx] {
                            depth[idx] = z;
                            object[idx] = *oi;
                            tri_id[idx] = *ti;
                            bary[idx] = if *clipped {
                                [f32::NAN; 2]
                            } else {
                                [w0 * s[0].z * z, w1 * s[1].z * z]
                            };
                        }
                    }
                }
            }
            (depth, object, tri_id, bary)
        })
        .collect();
    let mut r = Raster {
        w,
        h,
        depth: Vec::with_capacity(w * h),
        object: Vec::with_capacity(w * h),
        tri: Vec::with_capacity(w * h),
        bary: Vec::with_capacity(w * h),
    };
    for (d, o, t, b) in bands {
        r.depth.extend(d);
        r.object.extend(o);
        r.tri.extend(t);
        r.bary.extend(b);
    }
    r
}

/// Renders one camera, through its lens when its intrinsics carry distortion (drawn on a
/// wider pinhole canvas and remapped: `sim/lens.rs`).
pub fn render_view(world: &World, cam: &Camera, sensor: &SensorSpec, seed: u64) -> RenderedView {
    if cam.intrinsics.is_undistorted() {
        return render_pinhole(world, cam, sensor, seed);
    }
    let canvas = super::lens::Canvas::for_camera(cam);
    let drawn = render_pinhole(world, &canvas.camera, sensor, seed);
    canvas.to_raw(cam, &drawn)
}

/// Renders one pinhole camera.
fn render_pinhole(world: &World, cam: &Camera, sensor: &SensorSpec, seed: u64) -> RenderedView {
    let r = rasterize(world, cam);
    let (w, h) = (r.w, r.h);
    let k = &cam.intrinsics;
    let eye = Vec3::new(
        cam.room_from_cam.translation.x as f32,
        cam.room_from_cam.translation.y as f32,
        cam.room_from_cam.translation.z as f32,
    );
    let room_from_cam = crate::geometry::iso_to_mat4(&cam.room_from_cam);
    let lights = [
        Vec3::new(0.0, -1.2, 1.8),
        Vec3::new(0.0, 1.2, 1.8),
        Vec3::new(1.8, -2.5, 1.8),
    ];
    let realistic = sensor.realistic;
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth_mm = vec![0u16; w * h];
    let true_depth: Vec<f32> = r
        .depth
        .iter()
        .map(|d| if d.is_finite() { *d } else { 0.0 })
        .collect();
    rgb.par_chunks_mut(w * 3)
        .zip(depth_mm.par_chunks_mut(w))
        .enumerate()
        .for_each(|(py, (rgb_row, depth_row))| {
            for px in 0..w {
                let idx = py * w + px;
                let pixel_id = idx as u64;
                let z = r.depth[idx];
                let (color, depth) = if z.is_finite() {
                    let oi = r.object[idx] as usize;
                    let obj = &world.objects[oi];
                    let tri = obj.mesh.triangles[r.tri[idx] as usize];
                    let [a, b, c] = tri.map(|i| obj.mesh.positions[i as usize]);
                    let ray_cam = Vec3::new(
                        (px as f32 + 0.5 - k.cx as f32) / k.fx as f32,
                        (py as f32 + 0.5 - k.cy as f32) / k.fy as f32,
                        1.0,
                    );
                    let p = room_from_cam.transform_point3(ray_cam * z);
                    // Perspective-correct barycentrics from the rasterizer, for smooth normals.
                    // (A clipped triangle lies in the original's plane, but its corners differ:
                    // recompute those pixels' weights from the point.)
                    let n_face = (b - a).cross(c - a);
                    let [mut l0, mut l1] = r.bary[idx];
                    if !(0.0..=1.001).contains(&(l0 + l1)) || l0 < -1e-3 || l1 < -1e-3 {
                        let area2 = n_face.length_squared().max(1e-20);
                        l0 = (c - b).cross(p - b).dot(n_face) / area2;
                        l1 = (a - c).cross(p - c).dot(n_face) / area2;
                    }
                    let l2 = 1.0 - l0 - l1;
                    let nrm = &obj.mesh.normals;
                    let mut n = if nrm.len() == obj.mesh.positions.len() {
                        (nrm[tri[0] as usize] * l0
                            + nrm[tri[1] as usize] * l1
                            + nrm[tri[2] as usize] * l2)
                            .normalize_or(n_face.normalize_or(Vec3::Z))
                    } else {
                        n_face.normalize_or(Vec3::Z)
                    };
                    let to_eye = (eye - p).normalize_or(Vec3::Z);
                    if n.dot(to_eye) < 0.0 {
                        n = -n;
                    }
                    let mut albedo = obj
                        .material
                        .triangle_albedo
                        .as_ref()
                        .and_then(|t| t.get(r.tri[idx] as usize).copied())
                        .unwrap_or(obj.material.albedo);
                    if let Some(code) = obj.material.marker_code {
                        let pos = &obj.mesh.positions;
                        // Quad corners in order top-left, top-right, bottom-right, bottom-left.
                        let (tl, tr, bl) = (pos[0], pos[1], pos[3]);
                        let (eu, ev) = (tr - tl, bl - tl);
                        let u = (p - tl).dot(eu) / eu.length_squared();
                        let v = (p - tl).dot(ev) / ev.length_squared();
                        let cell = |t: f32| {
                            ((t * super::markers::GRID as f32).floor() as i64)
                                .clamp(0, super::markers::GRID as i64 - 1)
                                as usize
                        };
                        albedo = if super::markers::cell_is_white(code, cell(v), cell(u)) {
                            [0.85; 3]
                        } else {
                            [0.03; 3]
                        };
                    }
                    let mut light = 0.32 + 0.25 * n.dot(to_eye).max(0.0);
                    for l in lights {
                        let d = l - p;
                        light += 0.45 * n.dot(d.normalize()).max(0.0)
                            / (1.0 + 0.08 * d.length_squared());
                    }
                    let mut col = [0u8; 3];
                    let noise_bits = if realistic {
                        mix(seed.rotate_left(17) ^ mix(pixel_id))
                    } else {
                        0
                    };
                    let table = gaussian_table();
                    for ch in 0..3 {
                        let mut v = srgb8(albedo[ch] * light);
                        if realistic {
                            v += table[(noise_bits >> (ch * 12)) as usize & 4095]
                                * sensor.color_noise as f32;
                        }
                        col[ch] = v.round().clamp(0.0, 255.0) as u8;
                    }
                    let depth = sensor_depth(
                        &r,
                        px,
                        py,
                        z,
                        n.dot(to_eye).abs(),
                        obj.material.hard_for_depth,
                        sensor,
                        seed,
                        pixel_id,
                    );
                    (col, depth)
                } else {
                    ([8, 8, 10], 0)
                };
                rgb_row[px * 3..px * 3 + 3].copy_from_slice(&color);
                depth_row[px] = depth;
            }
        });
    RenderedView {
        width: w as u32,
        height: h as u32,
        rgb,
        depth_mm,
        true_depth_m: true_depth,
        object: r.object,
    }
}

#[allow(clippy::too_many_arguments)]
fn sensor_depth(
    r: &Raster,
    px: usize,
    py: usize,
    z: f32,
    cos_incidence: f32,
    hard: bool,
    s: &SensorSpec,
    seed: u64,
    id: u64,
) -> u16 {
    if z > s.max_range_m as f32 || z < s.min_range_m as f32 {
        return 0;
    }
    let mut z = z;
    if s.realistic {
        // One 64-bit hash gives the pixel's six uniform draws (10 bits each) and a noise index.
        let h = mix(seed ^ mix(id.wrapping_mul(0x9e37_79b9_7f4a_7c15)));
        let u = |k: u64| ((h >> (k * 10)) & 1023) as f32 / 1024.0 + 0.5 / 1024.0;
        if u(1) < s.random_hole_probability as f32 {
            return 0;
        }
        if hard && u(2) < s.dark_dropout_probability as f32 {
            return 0;
        }
        if cos_incidence < 0.12 && u(3) < 0.6 {
            return 0;
        }
        // Depth edges: the largest jump to a 4-neighbour.
        let mut far = z;
        for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
            let (x, y) = (px as i64 + dx, py as i64 + dy);
            if x >= 0 && y >= 0 && (x as usize) < r.w && (y as usize) < r.h {
                let d = r.depth[y as usize * r.w + x as usize];
                let d = if d.is_finite() {
                    d
                } else {
                    s.max_range_m as f32
                };
                if (d - z).abs() > (far - z).abs() {
                    far = d;
                }
            }
        }
        if (far - z).abs() > 0.04 && u(4) < s.edge_artifact_probability as f32 {
            if u(5) < 0.5 {
                return 0;
            }
            z += (far - z) * u(6);
        }
        let sigma = s.depth_noise_floor_m as f32 + s.depth_noise_at_1m_m as f32 * z * z;
        z += gaussian_table()[(h >> 52) as usize & 4095] * sigma;
    }
    (z * 1000.0).round().clamp(0.0, 65535.0) as u16
}

/// Projects a room point into a camera, returning the pixel.
pub fn project(cam: &Camera, p: Vec3) -> Option<Vec2> {
    let (px, _) = cam.project(&nalgebra::Point3::new(
        f64::from(p.x),
        f64::from(p.y),
        f64::from(p.z),
    ))?;
    Some(Vec2::new(px.x as f32, px.y as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every pixel the inside test passes lies in the row's span, for triangles of every shape:
    /// small and large, slivers, nearly flat edges, and the huge ones near-plane clipping makes.
    #[test]
    fn a_row_span_holds_every_pixel_the_inside_test_passes() {
        let mut rng = crate::util::rng::Rng::new(7);
        let (mut tested, mut skipped) = (0u64, 0u64);
        for k in 0..1200 {
            let scale = [40.0, 700.0, 5e4][k % 3];
            let mut s = [Vec3::ZERO; 3];
            for v in &mut s {
                *v = Vec3::new(
                    rng.range(-scale, scale + 640.0) as f32,
                    rng.range(-scale, scale + 480.0) as f32,
                    1.0,
                );
            }
            if k % 7 == 0 {
                // A nearly flat edge: two vertices a hair apart in y.
                s[1].y = s[0].y + rng.range(-0.01, 0.01) as f32;
            }
            let area =
                (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[1].y - s[0].y) * (s[2].x - s[0].x);
            if area.abs() < 1e-9 {
                continue;
            }
            let inv = 1.0 / area;
            let fold = |f: fn(f32, f32) -> f32, a: f32, get: fn(&Vec3) -> f32| {
                s.iter().map(get).fold(a, f)
            };
            let minx = fold(f32::min, f32::INFINITY, |p| p.x).floor().max(0.0) as i64;
            let maxx = fold(f32::max, f32::NEG_INFINITY, |p| p.x).ceil().min(639.0) as i64;
            let miny = fold(f32::min, f32::INFINITY, |p| p.y).floor().max(0.0) as i64;
            let maxy = fold(f32::max, f32::NEG_INFINITY, |p| p.y).ceil().min(479.0) as i64;
            if minx > maxx || miny > maxy {
                continue;
            }
            let span = RowSpan::new(s, area, (minx, maxx));
            for py in miny..=maxy {
                let y = py as f32 + 0.5;
                let (x0, x1) = span.at(y);
                for px in minx..=maxx {
                    if inside(&s, inv, px as f32 + 0.5, y).is_some() {
                        tested += 1;
                        assert!(
                            (x0..=x1).contains(&px),
                            "triangle {s:?}: pixel ({px}, {py}) inside, span {x0}..={x1}"
                        );
                    } else if !(x0..=x1).contains(&px) {
                        skipped += 1;
                    }
                }
            }
        }
        eprintln!("{tested} pixels inside, {skipped} of the boxes skipped");
        assert!(tested > 300_000, "{tested} pixels inside");
        assert!(
            skipped > tested / 2,
            "the span skips {skipped} pixels of the boxes"
        );
    }

    #[test]
    fn near_clipping_keeps_the_visible_part() {
        let t = [
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
        ];
        let out = clip_near(t);
        assert_eq!(out.len(), 2);
        assert!(out.iter().flatten().all(|p| p.z >= NEAR - 1e-6));
    }
}
