//! Visibility v of a detected joint: inside the camera's frustum and not occluded.
//!
//! The aligned depth says what the camera sees at the keypoint. Back-projected into the room and
//! expressed on the patient surface, a supine patient's joint lies within the patient region; a
//! surface well above it is something between the camera and the patient (a person, the C-arm),
//! and one outside the region is not the patient at all. A keypoint outside the image is outside
//! the frustum. Depth cannot see through a drape, so a joint under one keeps v from geometry and
//! its ρ from the colour network carries the doubt.

use glam::DVec2;
use nalgebra::Point2;

use super::region::PatientRegion;
use crate::geometry::camera::Camera;
use crate::sensors::DepthImage;

/// v for a joint outside the image.
pub const V_OUTSIDE: f64 = 0.0;
/// v for a joint with something above the patient in front of it.
pub const V_OCCLUDED: f64 = 0.1;
/// v for a joint whose depth is off the patient region.
pub const V_OFF_PATIENT: f64 = 0.3;
/// v when the depth has no return around the joint.
pub const V_NO_DEPTH: f64 = 0.6;

/// The median depth (metres) of the returns in a `(2r+1)²` window, if any.
pub fn median_depth_m(depth: &DepthImage, uv: DVec2, r: i64) -> Option<f64> {
    let (cx, cy) = (uv.x.floor() as i64, uv.y.floor() as i64);
    let mut vals: Vec<u16> = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    for y in cy - r..=cy + r {
        for x in cx - r..=cx + r {
            if x >= 0 && y >= 0 && x < i64::from(depth.width) && y < i64::from(depth.height) {
                let d = depth.get(x as u32, y as u32);
                if d > 0 {
                    vals.push(d);
                }
            }
        }
    }
    if vals.is_empty() {
        return None;
    }
    let mid = vals.len() / 2;
    let (_, m, _) = vals.select_nth_unstable(mid);
    Some(f64::from(*m) * 1e-3)
}

/// The visibility of a keypoint at image pixel `uv`.
pub fn visibility(camera: &Camera, depth: &DepthImage, region: &PatientRegion, uv: DVec2) -> f64 {
    let inside = uv.is_finite() && camera.intrinsics.contains(&Point2::new(uv.x, uv.y));
    if !inside {
        return V_OUTSIDE;
    }
    let Some(d) = median_depth_m(depth, uv, 2) else {
        return V_NO_DEPTH;
    };
    let p = region.surface(&camera.unproject(&Point2::new(uv.x, uv.y), d));
    if p.z > region.height_m + 0.08 {
        return V_OCCLUDED;
    }
    let (lo, hi) = (
        region.foot_end_y_m.min(region.head_end_y_m),
        region.foot_end_y_m.max(region.head_end_y_m),
    );
    let slack = 0.15;
    if p.x.abs() > region.half_width_m + slack
        || p.y < lo - slack
        || p.y > hi + slack
        || p.z < -0.25
    {
        return V_OFF_PATIENT;
    }
    1.0
}
