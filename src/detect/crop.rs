//! Upright crops: the square network input cut from a camera image so that the patient stands
//! head-up in it.
//!
//! Public pose networks are trained on upright people; their scores drop for a lying one. The table
//! and its head end are known in the room frame (calibration plus the table's joint state), so each
//! view is rotated by the angle of the table's long axis in that image before inference, and the
//! crop is fitted to the projection of the patient region. A crop may reach past the image; those
//! pixels are black, and a keypoint that lands there is outside the frustum.

use glam::DVec2;
use nalgebra::Point2;

use super::region::PatientRegion;
use crate::geometry::camera::{Camera, Intrinsics};
use crate::geometry::pixel_rays::PixelRays;
use crate::util::bilinear::bilinear_rgb;
use crate::util::round::{floor_i32, round_non_negative};

/// A square crop: crop pixel → image pixel is `centre + rotation · scale · (q − size / 2)`,
/// or a reflection instead of the rotation when `mirrored` (the detector's flipped run).
///
/// Behind a lens with distortion that map lands in the undistorted image, and the lens then
/// takes it to the raw one: the networks see the patient as through a pinhole, as they were
/// trained, while every point in and out stays a raw image pixel. Without a lens (`lens` is
/// `None`) both images are one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UprightCrop {
    /// The crop's side, pixels of the network input.
    pub size: u32,
    /// The crop centre, undistorted image pixels.
    pub centre_px: DVec2,
    /// The undistorted image's direction of the crop's +x axis (unit); its +y is this turned
    /// by +90°.
    pub x_axis: DVec2,
    /// Undistorted image pixels per crop pixel.
    pub scale: f64,
    /// The crop's +x runs against `x_axis` (a left–right mirror image; +y is unchanged).
    pub mirrored: bool,
    /// The camera's intrinsics when its lens has distortion.
    pub lens: Option<Intrinsics>,
}

/// The undistorted image pixel of a raw one behind `lens` (itself without one).
fn undistorted(lens: Option<&Intrinsics>, p: DVec2) -> DVec2 {
    match lens {
        None => p,
        Some(k) => {
            let u = k.undistort_px(&Point2::new(p.x, p.y));
            DVec2::new(u.x, u.y)
        }
    }
}

/// The intrinsics of a camera whose lens has distortion; `None` for a pinhole.
fn lens_of(camera: &Camera) -> Option<Intrinsics> {
    (!camera.intrinsics.is_undistorted()).then_some(camera.intrinsics)
}

/// The image pixels of a crop's pixel centres, separated ([`UprightCrop::centre_grid`]): the
/// centre of crop pixel (col, row) is `columns[col] + rows[row]`.
struct CentreGrid {
    columns: Vec<DVec2>,
    rows: Vec<DVec2>,
}

impl UprightCrop {
    /// The crop for a region seen by a camera; `None` when the region is behind the camera or
    /// its projection is degenerate.
    pub fn for_region(camera: &Camera, region: &PatientRegion, size: u32) -> Option<Self> {
        let (head, foot) = region.head_and_foot();
        let (ph, _) = camera.project_undistorted(&head)?;
        let (pf, _) = camera.project_undistorted(&foot)?;
        let up = DVec2::new(ph.x - pf.x, ph.y - pf.y);
        if up.length() < 4.0 {
            return None;
        }
        let up = up.normalize();
        // The crop's −y is the head direction, so its +y is −up and its +x is −up turned by −90°.
        let x_axis = DVec2::new(-up.y, up.x);
        let y_axis = DVec2::new(-x_axis.y, x_axis.x);
        let pts: Vec<DVec2> = region
            .corners()
            .iter()
            .filter_map(|c| camera.project_undistorted(c))
            .map(|(p, _)| DVec2::new(p.x, p.y))
            .collect();
        if pts.len() < 4 {
            return None;
        }
        let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
        for p in &pts {
            let q = DVec2::new(p.dot(x_axis), p.dot(y_axis));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let mid = (lo + hi) * 0.5;
        let extent = (hi - lo).max_element() * 1.08;
        if !(extent.is_finite() && extent > 8.0) {
            return None;
        }
        Some(Self {
            size,
            centre_px: x_axis * mid.x + y_axis * mid.y,
            x_axis,
            scale: extent / f64::from(size),
            mirrored: false,
            lens: lens_of(camera),
        })
    }

    /// A crop around a set of (raw) image points, upright along `up` (the undistorted image's
    /// direction of the head, as [`Self::up`] gives it), `pad` times their extent, at least
    /// `min_extent_px`, behind `lens`.
    pub fn around(
        points: &[DVec2],
        up: DVec2,
        size: u32,
        pad: f64,
        min_extent_px: f64,
        lens: Option<Intrinsics>,
    ) -> Option<Self> {
        if points.is_empty() || up.length() < 1e-9 {
            return None;
        }
        let up = up.normalize();
        let x_axis = DVec2::new(-up.y, up.x);
        let y_axis = DVec2::new(-x_axis.y, x_axis.x);
        let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
        for p in points {
            let p = undistorted(lens.as_ref(), *p);
            let q = DVec2::new(p.dot(x_axis), p.dot(y_axis));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let mid = (lo + hi) * 0.5;
        let extent = ((hi - lo).max_element() * pad).max(min_extent_px);
        Some(Self {
            size,
            centre_px: x_axis * mid.x + y_axis * mid.y,
            x_axis,
            scale: extent / f64::from(size),
            mirrored: false,
            lens,
        })
    }

    /// The crop's side in (undistorted) image pixels.
    pub fn side_px(&self) -> f64 {
        self.scale * f64::from(self.size)
    }

    /// The same crop moved by `(dx, dy)` of its own pixels.
    pub fn shifted(&self, dx: f64, dy: f64) -> Self {
        Self {
            centre_px: self.centre_px + (self.x_axis * dx + self.y_axis() * dy) * self.scale,
            ..*self
        }
    }

    /// The same crop mirrored left–right about its vertical centre line: what it shows on its
    /// left, the mirror shows on its right, and the head stays up.
    pub fn mirror(&self) -> Self {
        Self {
            x_axis: -self.x_axis,
            mirrored: !self.mirrored,
            ..*self
        }
    }

    /// The crop's +y direction in the image.
    pub fn y_axis(&self) -> DVec2 {
        if self.mirrored {
            DVec2::new(self.x_axis.y, -self.x_axis.x)
        } else {
            DVec2::new(-self.x_axis.y, self.x_axis.x)
        }
    }

    /// The image direction of "up" in the crop (the patient's head).
    pub fn up(&self) -> DVec2 {
        -self.y_axis()
    }

    /// Crop pixel (continuous) → (raw) image pixel.
    pub fn to_image(&self, q: DVec2) -> DVec2 {
        let half = f64::from(self.size) * 0.5;
        let d = (q - DVec2::splat(half)) * self.scale;
        self.raw(self.centre_px + self.x_axis * d.x + self.y_axis() * d.y)
    }

    /// The raw image pixel of an undistorted one, through the crop's lens.
    #[inline]
    fn raw(&self, u: DVec2) -> DVec2 {
        match &self.lens {
            None => u,
            Some(k) => {
                let p = k.distort_px(&Point2::new(u.x, u.y));
                DVec2::new(p.x, p.y)
            }
        }
    }

    /// The undistorted image pixel of every crop pixel's centre, as one vector per column plus
    /// one per row (their sum is exactly what [`Self::to_image`] computes before the lens): the
    /// per-pixel loops add two vectors instead of mapping each pixel.
    fn centre_grid(&self) -> CentreGrid {
        let half = f64::from(self.size) * 0.5;
        let d = |i: u32| (f64::from(i) + 0.5 - half) * self.scale;
        let y_axis = self.y_axis();
        CentreGrid {
            columns: (0..self.size)
                .map(|c| self.centre_px + self.x_axis * d(c))
                .collect(),
            rows: (0..self.size).map(|r| y_axis * d(r)).collect(),
        }
    }

    /// (Raw) image pixel → crop pixel.
    pub fn to_crop(&self, p: DVec2) -> DVec2 {
        let half = f64::from(self.size) * 0.5;
        let d = undistorted(self.lens.as_ref(), p) - self.centre_px;
        DVec2::new(d.dot(self.x_axis), d.dot(self.y_axis())) / self.scale + DVec2::splat(half)
    }

    /// Fills an interleaved `size × size × 3` buffer from an RGB image with bilinear sampling;
    /// pixels outside the image are 0.
    pub fn sample_rgb(&self, width: u32, height: u32, rgb: &[u8], out: &mut [i32]) {
        let n = self.size as usize;
        debug_assert_eq!(out.len(), n * n * 3);
        let (w, h) = (width as usize, height as usize);
        let grid = self.centre_grid();
        for (line, row_part) in out.chunks_exact_mut(n * 3).zip(&grid.rows) {
            for (col, col_part) in grid.columns.iter().enumerate() {
                let p = self.raw(*col_part + *row_part);
                let (fx, fy) = (p.x - 0.5, p.y - 0.5);
                let px = &mut line[col * 3..col * 3 + 3];
                if fx < 0.0 || fy < 0.0 || fx > (w - 1) as f64 || fy > (h - 1) as f64 {
                    px.fill(0);
                    continue;
                }
                for (v, c) in px.iter_mut().zip(bilinear_rgb(rgb, w, h, fx, fy)) {
                    *v = round_non_negative(c);
                }
            }
        }
    }

    /// Fills a `size × size` buffer with depth in metres (nearest sample; 0 where there is no
    /// return or outside the image), clamped to `range_m`.
    pub fn sample_depth(
        &self,
        width: u32,
        height: u32,
        depth_mm: &[u16],
        range_m: [f64; 2],
        out: &mut [f32],
    ) {
        let n = self.size as usize;
        debug_assert_eq!(out.len(), n * n);
        let grid = self.centre_grid();
        for (line, row_part) in out.chunks_exact_mut(n).zip(&grid.rows) {
            for (v, col_part) in line.iter_mut().zip(&grid.columns) {
                let p = self.raw(*col_part + *row_part);
                let (x, y) = (floor_i32(p.x), floor_i32(p.y));
                *v = if x < 0 || y < 0 || x as u32 >= width || y as u32 >= height {
                    0.0
                } else {
                    let d = depth_mm[y as usize * width as usize + x as usize];
                    if d == 0 {
                        0.0
                    } else {
                        (f64::from(d) * 1e-3).clamp(range_m[0], range_m[1]) as f32
                    }
                };
            }
        }
    }
}

impl UprightCrop {
    /// Fills a `size × size` buffer with the height above the patient surface, metres, seen by
    /// the camera (nearest depth sample, back-projected); clamped to `range_m`, and `range_m[0]`
    /// where there is no return or the crop is outside the image. Invariant to where the camera
    /// hangs, which is what lets a depth network trained on three cameras work on a fourth.
    pub fn sample_height(
        &self,
        camera: &Camera,
        region: &PatientRegion,
        depth: &crate::sensors::DepthImage,
        range_m: [f64; 2],
        out: &mut [f32],
    ) {
        let n = self.size as usize;
        debug_assert_eq!(out.len(), n * n);
        // The height is the surface frame's z of the back-projected sample. With the camera's
        // pose folded into the surface frame once per crop, a sample costs its ray and one dot
        // product instead of two rigid transforms (profiled on the fused benchmark, this
        // sampling was the largest per-frame cost outside the networks: 4.8 % of the CPU time
        // before, 3.3 % after).
        let surface_from_cam = region.room_from_surface.inverse() * camera.room_from_cam;
        let z_row = surface_from_cam
            .rotation
            .to_rotation_matrix()
            .matrix()
            .row(2)
            .transpose();
        let z0_m = surface_from_cam.translation.vector.z;
        let rays = PixelRays::new(&camera.intrinsics);
        let grid = self.centre_grid();
        for (line, row_part) in out.chunks_exact_mut(n).zip(&grid.rows) {
            for (v, col_part) in line.iter_mut().zip(&grid.columns) {
                let p = self.raw(*col_part + *row_part);
                let (x, y) = (floor_i32(p.x), floor_i32(p.y));
                let d = if x < 0 || y < 0 || x as u32 >= depth.width || y as u32 >= depth.height {
                    0
                } else {
                    depth.get(x as u32, y as u32)
                };
                *v = if d == 0 {
                    range_m[0] as f32
                } else {
                    let ray = rays.at(x as u32, y as u32);
                    let height_m = f64::from(d) * 1e-3 * z_row.dot(&ray) + z0_m;
                    height_m.clamp(range_m[0], range_m[1]) as f32
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Point3};

    #[test]
    fn a_crop_behind_a_lens_maps_raw_pixels_both_ways_and_is_upright_in_the_undistorted_image() {
        let mut k = crate::geometry::camera::Intrinsics::l515_640x480();
        k.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
        let c = UprightCrop {
            size: 128,
            centre_px: DVec2::new(420.0, 300.0),
            x_axis: DVec2::new(0.0, 1.0),
            scale: 2.0,
            mirrored: false,
            lens: Some(k),
        };
        for q in [
            DVec2::new(0.5, 0.5),
            DVec2::new(64.0, 64.0),
            DVec2::new(127.0, 3.0),
        ] {
            let raw = c.to_image(q);
            assert!((c.to_crop(raw) - q).length() < 1e-6, "{q} -> {raw}");
            // The raw pixel is where the lens takes the undistorted one.
            let pinhole = UprightCrop { lens: None, ..c }.to_image(q);
            let through = k.distort_px(&Point2::new(pinhole.x, pinhole.y));
            assert!((raw - DVec2::new(through.x, through.y)).length() < 1e-9);
        }
        // Away from the centre the lens moves the crop's corner by pixels.
        let corner = c.to_image(DVec2::new(128.0, 128.0));
        let pinhole = UprightCrop { lens: None, ..c }.to_image(DVec2::new(128.0, 128.0));
        assert!((corner - pinhole).length() > 5.0, "{corner} {pinhole}");
    }

    #[test]
    fn the_centre_grid_is_to_image_exactly() {
        for mirrored in [false, true] {
            let c = UprightCrop {
                size: 24,
                centre_px: DVec2::new(301.3, 207.9),
                x_axis: DVec2::new(0.6, 0.8),
                scale: 2.37,
                mirrored,
                lens: None,
            };
            let g = c.centre_grid();
            for row in 0..24u32 {
                for col in 0..24u32 {
                    let q = DVec2::new(f64::from(col) + 0.5, f64::from(row) + 0.5);
                    assert_eq!(
                        g.columns[col as usize] + g.rows[row as usize],
                        c.to_image(q)
                    );
                }
            }
        }
    }

    #[test]
    fn crop_and_image_coordinates_invert_and_head_is_up() {
        let c = UprightCrop {
            size: 192,
            centre_px: DVec2::new(320.0, 240.0),
            x_axis: DVec2::new(0.0, 1.0),
            scale: 2.0,
            mirrored: false,
            lens: None,
        };
        let p = DVec2::new(100.0, 400.0);
        assert!((c.to_image(c.to_crop(p)) - p).length() < 1e-9);
        // Crop "up" (toward row 0) is the image's +x here.
        let top = c.to_image(DVec2::new(96.0, 0.0));
        let mid = c.to_image(DVec2::new(96.0, 96.0));
        assert!(((top - mid).normalize() - c.up()).length() < 1e-9);
        assert!((c.up() - DVec2::new(1.0, 0.0)).length() < 1e-9);
        // The mirror keeps the centre line and the head, and swaps the sides.
        let m = c.mirror();
        assert!((m.to_image(m.to_crop(p)) - p).length() < 1e-9);
        assert!((m.up() - c.up()).length() < 1e-9);
        assert!(
            (m.to_image(DVec2::new(96.0, 10.0)) - c.to_image(DVec2::new(96.0, 10.0))).length()
                < 1e-9
        );
        let q = c.to_crop(p);
        let qm = m.to_crop(p);
        assert!((qm.x - (192.0 - q.x)).abs() < 1e-9 && (qm.y - q.y).abs() < 1e-9);
        assert_eq!(m.mirror(), c);
    }

    #[test]
    fn sampling_copies_an_unrotated_image_and_blacks_out_the_outside() {
        let (w, h) = (8u32, 8u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        let c = UprightCrop {
            size: 8,
            centre_px: DVec2::new(4.0, 4.0),
            x_axis: DVec2::new(1.0, 0.0),
            scale: 1.0,
            mirrored: false,
            lens: None,
        };
        let mut out = vec![0; 8 * 8 * 3];
        c.sample_rgb(w, h, &rgb, &mut out);
        for (a, b) in out.iter().zip(&rgb) {
            assert_eq!(*a, i32::from(*b));
        }
        let shifted = UprightCrop {
            centre_px: DVec2::new(-100.0, 4.0),
            ..c
        };
        shifted.sample_rgb(w, h, &rgb, &mut out);
        assert!(out.iter().all(|v| *v == 0));
    }

    #[test]
    fn heights_are_those_of_the_back_projected_depth_above_a_tilted_table() {
        use crate::geometry::camera::Intrinsics;
        use nalgebra::{Translation3, UnitQuaternion, Vector3};
        // A table raised, turned and tilted; a slab 0.2 m above its surface fills the view.
        let room_from_surface = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.9),
            UnitQuaternion::from_euler_angles(0.05, -0.03, 0.4),
        );
        let region = PatientRegion::on_surface(room_from_surface, true);
        let camera = Camera::looking_at(
            "c",
            Intrinsics::l515_640x480(),
            Point3::new(1.2, -0.8, 2.6),
            room_from_surface * Point3::new(0.0, 0.1, 0.0),
        );
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let surface_from_cam = room_from_surface.inverse() * camera.room_from_cam;
        let mut depth_mm = vec![0u16; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                // Where the pixel's ray meets the plane z = 0.2 of the surface frame.
                let ray = camera
                    .intrinsics
                    .ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5));
                let o = surface_from_cam.translation.vector;
                let dir: Vector3<f64> = surface_from_cam.rotation * ray;
                let t = (0.2 - o.z) / dir.z;
                if t > 0.0 {
                    depth_mm[(y * w + x) as usize] = (t * 1e3).round() as u16;
                }
            }
        }
        let depth = crate::sensors::DepthImage {
            width: w,
            height: h,
            depth_mm,
        };
        let crop = UprightCrop::for_region(&camera, &region, 64).unwrap();
        let mut out = vec![0.0f32; 64 * 64];
        crop.sample_height(&camera, &region, &depth, [-0.5, 1.0], &mut out);
        let mut checked = 0;
        for (i, v) in out.iter().enumerate() {
            let q = DVec2::new((i % 64) as f64 + 0.5, (i / 64) as f64 + 0.5);
            let p = crop.to_image(q);
            let (x, y) = (p.x.floor(), p.y.floor());
            if x < 0.0 || y < 0.0 || x >= f64::from(w) || y >= f64::from(h) {
                assert_eq!(*v, -0.5);
                continue;
            }
            let d = depth.get(x as u32, y as u32);
            // The same sample through the camera's and the region's own transforms.
            let room = camera.unproject(&Point2::new(x + 0.5, y + 0.5), f64::from(d) * 1e-3);
            let want = region.surface(&room).z;
            assert!((f64::from(*v) - want).abs() < 1e-6, "{v} against {want}");
            // And the slab's height, to the depth's millimetre.
            assert!((f64::from(*v) - 0.2).abs() < 2e-3, "{v}");
            checked += 1;
        }
        assert!(checked > 64 * 64 / 2, "{checked} samples inside the image");
    }
}
