//! Lens distortion for the simulated cameras. The rasterizer draws pinhole images, so a camera
//! whose intrinsics carry distortion is drawn on a wider pinhole canvas (the same focal lengths,
//! enough pixels to hold the whole undistorted field of view), and each raw pixel then takes the
//! canvas pixel its ray passes through. Depth is along the optical axis, which a ray keeps, so
//! the depth, the true depth and the object seen all carry over unchanged; the sensor's noise is
//! the canvas's.
//!
//! It lets the suite test what a real camera with a lens needs of the pipeline: undistorted
//! triangulation, back-projection through the lens, crops of a distorted image.

use nalgebra::Point2;

use super::render::RenderedView;
use crate::geometry::camera::{Camera, Intrinsics};
use crate::geometry::pixel_rays::PixelRays;
use crate::util::bilinear::bilinear_rgb;

/// The pinhole canvas that holds a distorted camera's field of view, and where its pixel (0, 0)
/// lies in the undistorted image.
pub(super) struct Canvas {
    /// The pinhole camera to render.
    pub camera: Camera,
    /// The undistorted-image pixel of the canvas's corner.
    origin_px: [f64; 2],
}

/// How far beyond the raw image's border to sample when sizing the canvas, pixels.
const MARGIN_PX: f64 = 2.0;

impl Canvas {
    /// The canvas of `cam`: the bounding box of the raw image's border, undistorted.
    pub fn for_camera(cam: &Camera) -> Self {
        let k = &cam.intrinsics;
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut take = |x: f64, y: f64| {
            let u = k.undistort_px(&Point2::new(x, y));
            for (i, v) in [u.x, u.y].into_iter().enumerate() {
                if v.is_finite() {
                    lo[i] = lo[i].min(v);
                    hi[i] = hi[i].max(v);
                }
            }
        };
        let steps = 64;
        for s in 0..=steps {
            let t = f64::from(s) / f64::from(steps);
            take(t * w, 0.0);
            take(t * w, h);
            take(0.0, t * h);
            take(w, t * h);
        }
        // Both axes through the principal point too: a pincushion lens bulges there.
        take(k.cx, 0.0);
        take(k.cx, h);
        take(0.0, k.cy);
        take(w, k.cy);
        let origin_px = [(lo[0] - MARGIN_PX).floor(), (lo[1] - MARGIN_PX).floor()];
        let width = ((hi[0] + MARGIN_PX).ceil() - origin_px[0]).max(1.0) as u32;
        let height = ((hi[1] + MARGIN_PX).ceil() - origin_px[1]).max(1.0) as u32;
        let camera = Camera {
            intrinsics: Intrinsics {
                width,
                height,
                cx: k.cx - origin_px[0],
                cy: k.cy - origin_px[1],
                distortion: [0.0; 5],
                ..*k
            },
            ..cam.clone()
        };
        Self { camera, origin_px }
    }

    /// The raw image of `cam` from the canvas's rendering: each raw pixel takes the canvas
    /// pixel its ray passes through (nothing, where the ray leaves the canvas).
    pub fn to_raw(&self, cam: &Camera, canvas: &RenderedView) -> RenderedView {
        let k = &cam.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let (cw, ch) = (canvas.width as usize, canvas.height as usize);
        let mut out = RenderedView {
            width: k.width,
            height: k.height,
            rgb: vec![0; w * h * 3],
            depth_mm: vec![0; w * h],
            true_depth_m: vec![0.0; w * h],
            object: vec![u32::MAX; w * h],
        };
        let rays = PixelRays::new(k);
        for y in 0..h {
            for x in 0..w {
                // The undistorted pixel of the raw pixel's centre, from its ray.
                let r = rays.at(x as u32, y as u32);
                let (ux, uy) = (
                    k.fx * r.x + k.cx - self.origin_px[0],
                    k.fy * r.y + k.cy - self.origin_px[1],
                );
                let (cx, cy) = (ux.floor(), uy.floor());
                let inside = cx >= 0.0
                    && cy >= 0.0
                    && cx < f64::from(canvas.width)
                    && cy < f64::from(canvas.height);
                if !inside {
                    continue;
                }
                let (i, j) = (y * w + x, cy as usize * cw + cx as usize);
                // Colour bilinear between the four nearest canvas pixel centres, as a lens
                // blurs; depth, truth and object from the nearest, as a sensor reads them.
                let (fx, fy) = (
                    (ux - 0.5).clamp(0.0, (cw - 1) as f64),
                    (uy - 0.5).clamp(0.0, (ch - 1) as f64),
                );
                let colour = bilinear_rgb(&canvas.rgb, cw, ch, fx, fy);
                for (v, c) in out.rgb[i * 3..i * 3 + 3].iter_mut().zip(colour) {
                    *v = c.round() as u8;
                }
                out.depth_mm[i] = canvas.depth_mm[j];
                out.true_depth_m[i] = canvas.true_depth_m[j];
                out.object[i] = canvas.object[j];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn the_canvas_holds_the_undistorted_field_and_maps_a_ray_to_its_raw_pixel() {
        let mut k = Intrinsics::l515_640x480();
        k.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
        let cam = Camera::looking_at("cam", k, Point3::new(0.0, -3.0, 1.0), Point3::origin());
        let canvas = Canvas::for_camera(&cam);
        let ck = &canvas.camera.intrinsics;
        // Barrel distortion: the undistorted field is wider than the raw image.
        assert!(ck.width > 640 + 20 && ck.height > 480 + 20, "{ck:?}");
        assert!(ck.is_undistorted());
        // A room point projects through the lens to the raw pixel whose ray the canvas sees it
        // on.
        for p in [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.2, 0.0, -0.6),
            Point3::new(-1.4, 0.5, 0.7),
        ] {
            let (raw, _) = cam.project(&p).unwrap();
            let (on_canvas, _) = canvas.camera.project(&p).unwrap();
            let u = cam.intrinsics.undistort_px(&raw);
            let back = Point2::new(u.x - canvas.origin_px[0], u.y - canvas.origin_px[1]);
            assert!((back - on_canvas).norm() < 1e-6, "{back} {on_canvas}");
        }
    }
}
