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
                for py in miny..=maxy {
                    let y = py as f32 + 0.5;
                    let row = (py as usize - y0) * w;
                    for px in minx..=maxx {
                        let x = px as f32 + 0.5;
                        let w0 = ((s[1].x - x) * (s[2].y - y) - (s[1].y - y) * (s[2].x - x)) * inv;
                        let w1 = ((s[2].x - x) * (s[0].y - y) - (s[2].y - y) * (s[0].x - x)) * inv;
                        let w2 = 1.0 - w0 - w1;
                        if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                            continue;
                        }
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
