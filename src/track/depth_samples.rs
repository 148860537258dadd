//! The depth samples of a patch of the patient, from every view, in the patient surface frame.
//!
//! The depth refinements (the crown, the forearm) look at a small box on the table: each view's
//! pixels that can see the box (the window around its corners' projections) are back-projected
//! and handed over in the surface frame (x across the table, y along it, z above the mattress).

use nalgebra::{Point2, Point3};

use crate::detect::PatientRegion;
use crate::geometry::camera::Camera;
use crate::sensors::{DepthImage, View};

/// Calls `f` with every depth return, in the surface frame, of the pixels that can see the box
/// spanned by `corners_surface` (surface frame), reading every `stride` pixels. Views without a
/// calibration, or that cannot see the box, are skipped; the caller keeps what is in its box.
pub fn for_each(
    views: &[View],
    cameras: &[Camera],
    region: &PatientRegion,
    corners_surface: &[Point3<f64>],
    stride: u32,
    mut f: impl FnMut(Point3<f64>),
) {
    let stride = stride.max(1) as usize;
    for view in views {
        let Some(camera) = cameras.iter().find(|c| c.name == view.camera) else {
            continue;
        };
        let depth = &view.depth;
        let Some((x0, y0, x1, y1)) = window(camera, region, corners_surface, depth) else {
            continue;
        };
        for y in (y0..y1).step_by(stride) {
            for x in (x0..x1).step_by(stride) {
                let d = depth.get(x, y);
                if d == 0 {
                    continue;
                }
                f(region.surface(&camera.unproject(
                    &Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5),
                    f64::from(d) * 1e-3,
                )));
            }
        }
    }
}

/// The pixel window around the corners' projections, clipped to the image (and to the depth
/// image, should it be smaller); `None` when a corner is behind the camera or the window is
/// empty.
fn window(
    camera: &Camera,
    region: &PatientRegion,
    corners_surface: &[Point3<f64>],
    depth: &DepthImage,
) -> Option<(u32, u32, u32, u32)> {
    let (mut lo, mut hi) = (
        Point2::new(f64::MAX, f64::MAX),
        Point2::new(f64::MIN, f64::MIN),
    );
    for c in corners_surface {
        let (px, _) = camera.project(&region.room(c.x, c.y, c.z))?;
        lo = Point2::new(lo.x.min(px.x), lo.y.min(px.y));
        hi = Point2::new(hi.x.max(px.x), hi.y.max(px.y));
    }
    let w = f64::from(camera.intrinsics.width.min(depth.width));
    let h = f64::from(camera.intrinsics.height.min(depth.height));
    let (x0, y0) = (lo.x.floor().max(0.0), lo.y.floor().max(0.0));
    let (x1, y1) = (hi.x.ceil().min(w), hi.y.ceil().min(h));
    (x1 > x0 && y1 > y0).then_some((x0 as u32, y0 as u32, x1 as u32, y1 as u32))
}
