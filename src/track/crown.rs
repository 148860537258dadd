//! The head top refined on depth: the crown found in the cameras' depth images.
//!
//! The fitted mesh places the head top from the 2D keypoints, and a few pixels of error in two or
//! three views put it 2–3 cm off along the table. Yet the crown is plain to see in depth: it is
//! where the head's surface ends toward the head end of the table. This is the paper's second
//! stage for the head, done on depth in 3D.
//!
//! The depth samples near the estimate are back-projected into the patient surface frame (x
//! across the table, y along it toward the head end, z above the mattress), kept in a band
//! around the head's midline and above the mattress, and binned along the table. Walking from
//! inside the head toward the head end, the crown is the last occupied bin before a gap: objects
//! beyond the head (an arc, a cable) are not connected to it and are not followed. The refined
//! point's position across the table is the middle of the head's outline in a slice just inside
//! the crown. When the head is not seen, or the crown lies implausibly far from the mesh, the
//! mesh's point stands.
//!
//! It is off by default (`TrackerOptions::crown`). Before the depth branch had its second stage,
//! it brought the lab suite's head top (`autocbct eval --suite lab`) from the fitted body's
//! 2.07 cm to 1.51 cm. After it, the fitted body's head top was 0.89 cm off (0.86 cm since the
//! line-of-sight check), and the crown made it worse: 1.24 cm, or 1.04 cm when it may move the
//! point by 2 cm at most. A C-arm detector
//! hanging low over the head looks like more head in depth, and the walk cannot tell. It stays,
//! behind `autocbct track --head-on-crown`, for patients the body model may fit worse than the
//! simulated ones (not measured here).

use glam::DVec3;
use nalgebra::Point3;

use super::depth_samples;
use crate::detect::PatientRegion;
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// How the crown is searched for.
#[derive(Clone, Debug, PartialEq)]
pub struct CrownOptions {
    /// Half length of the search along the table, around the estimate, metres.
    pub reach_m: f64,
    /// Half width of the band around the head's midline, metres.
    pub band_half_width_m: f64,
    /// Half width of the search across the table, around the estimate, metres.
    pub search_half_width_m: f64,
    /// The slice, inside the crown, whose outline gives the midline: from and to, metres.
    pub outline_slice_m: [f64; 2],
    /// Samples this close to the mattress are the mattress, metres.
    pub min_height_m: f64,
    /// The bins along the table, metres.
    pub bin_m: f64,
    /// Samples a bin needs to count as the head.
    pub min_samples_per_bin: usize,
    /// An empty stretch this long ends the head, metres.
    pub max_gap_m: f64,
    /// Where the walk starts, inside the head from the estimate, metres.
    pub start_inside_m: f64,
    /// A crown farther than this from the estimate is not trusted, metres. The default, 5 cm,
    /// was chosen when the fitted body's head top was about 2 cm off: a crown found much farther
    /// is mostly a C-arm detector hanging over the head (lab suite head top, mean X–Y error at
    /// the time: 1.62 cm with 8 cm, 1.51 cm with 5 cm).
    pub max_shift_m: f64,
    /// Samples this far above the estimate are not the head (a detector over it), metres.
    pub max_above_estimate_m: f64,
    /// Also move it across the table, onto the middle of the head's outline.
    pub across: bool,
    /// Every this many pixels is read (1: all of them).
    pub stride_px: u32,
}

impl Default for CrownOptions {
    fn default() -> Self {
        Self {
            reach_m: 0.15,
            band_half_width_m: 0.035,
            search_half_width_m: 0.12,
            outline_slice_m: [0.01, 0.04],
            min_height_m: 0.02,
            bin_m: 0.005,
            min_samples_per_bin: 1,
            max_gap_m: 0.015,
            start_inside_m: 0.09,
            max_shift_m: 0.05,
            max_above_estimate_m: 0.10,
            across: true,
            stride_px: 1,
        }
    }
}

/// The crown found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crown {
    /// The refined head top, room frame, metres.
    pub position_room: DVec3,
    /// How far it moved the estimate along the table, metres (positive: toward the head end).
    pub shift_m: f64,
    /// How far it moved the estimate across the table, metres.
    pub across_m: f64,
    /// Depth samples on the head's midline band.
    pub samples: usize,
}

/// Finds the crown near `estimate_room` (the mesh's head top) in the views' depth images.
/// `None` when the head is not seen well enough, or the crown is too far from the estimate.
pub fn refine_head_top(
    views: &[View],
    cameras: &[Camera],
    region: &PatientRegion,
    estimate_room: DVec3,
    opt: &CrownOptions,
) -> Option<Crown> {
    let e = region.surface(&Point3::new(
        estimate_room.x,
        estimate_room.y,
        estimate_room.z,
    ));
    if !(e.x.is_finite() && e.y.is_finite()) {
        return None;
    }
    let toward_head = if region.head_first { 1.0 } else { -1.0 };
    // Every sample near the head: across the table, along it toward the head end from the
    // estimate, and height.
    let mut near: Vec<[f64; 3]> = Vec::new();
    let z_max = region.height_m.min(e.z + opt.max_above_estimate_m);
    let mut corners = Vec::with_capacity(8);
    for dx in [-opt.search_half_width_m, opt.search_half_width_m] {
        for dy in [-opt.reach_m, opt.reach_m] {
            for z in [0.0, region.height_m] {
                corners.push(Point3::new(e.x + dx, e.y + dy, z));
            }
        }
    }
    depth_samples::for_each(views, cameras, region, &corners, opt.stride_px, |q| {
        let s = toward_head * (q.y - e.y);
        if (q.x - e.x).abs() < opt.search_half_width_m
            && s.abs() < opt.reach_m
            && q.z >= opt.min_height_m
            && q.z <= z_max
        {
            near.push([q.x, s, q.z]);
        }
    });
    // The crown along the midline band, then the midline from the head's outline just inside
    // the crown, then the crown again on that midline.
    let (mut s, mut z, mut samples) = crown_along(&near, e.x, opt)?;
    let mut x = e.x;
    if let Some(mid) = midline(&near, s, opt).filter(|_| opt.across) {
        x = mid;
        (s, z, samples) = crown_along(&near, x, opt)?;
    }
    if (x - e.x).hypot(s) > opt.max_shift_m {
        return None;
    }
    let p = region.room(x, e.y + toward_head * s, z);
    Some(Crown {
        position_room: DVec3::new(p.x, p.y, p.z),
        shift_m: s,
        across_m: x - e.x,
        samples,
    })
}

/// The crown along the band around `x`: its position along the table from the estimate, its
/// height, and the samples in the band. Walks from inside the head toward the head end and stops
/// at the first gap.
fn crown_along(near: &[[f64; 3]], x: f64, opt: &CrownOptions) -> Option<(f64, f64, usize)> {
    let bins = (2.0 * opt.reach_m / opt.bin_m).ceil() as usize;
    let mut heights: Vec<Vec<f64>> = vec![Vec::new(); bins];
    let mut samples = 0;
    for [qx, s, z] in near {
        if (qx - x).abs() > opt.band_half_width_m {
            continue;
        }
        if let Some(h) = heights.get_mut(((s + opt.reach_m) / opt.bin_m) as usize) {
            h.push(*z);
            samples += 1;
        }
    }
    let start = ((opt.reach_m - opt.start_inside_m) / opt.bin_m) as usize;
    let occupied = |b: usize| heights[b].len() >= opt.min_samples_per_bin;
    if !(start..(start + 3).min(bins)).any(occupied) {
        return None;
    }
    let gap_bins = (opt.max_gap_m / opt.bin_m).round().max(1.0) as usize;
    let mut last = None;
    let mut empty = 0;
    for b in start..bins {
        if occupied(b) {
            last = Some(b);
            empty = 0;
        } else if last.is_some() {
            empty += 1;
            if empty >= gap_bins {
                break;
            }
        }
    }
    let last = last?;
    if last + 1 >= bins {
        // Still the head at the end of the search: the crown is beyond it.
        return None;
    }
    // The crown: the outer edge of the last occupied bin, at its median height.
    let mut zs = heights[last].clone();
    zs.sort_by(f64::total_cmp);
    Some((
        (last + 1) as f64 * opt.bin_m - opt.reach_m,
        zs[zs.len() / 2],
        samples,
    ))
}

/// The head's midline across the table: the middle of its outline in a slice just inside the
/// crown, where nothing but the head is. `None` with too few samples.
fn midline(near: &[[f64; 3]], crown_s: f64, opt: &CrownOptions) -> Option<f64> {
    let (lo, hi) = (
        crown_s - opt.outline_slice_m[1],
        crown_s - opt.outline_slice_m[0],
    );
    let mut xs: Vec<f64> = near
        .iter()
        .filter(|[_, s, _]| *s >= lo && *s <= hi)
        .map(|[x, _, _]| *x)
        .collect();
    if xs.len() < 20 {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let q = |f: f64| xs[((xs.len() - 1) as f64 * f).round() as usize];
    Some(0.5 * (q(0.03) + q(0.97)))
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use nalgebra::{Isometry3, Point2, Vector3};

    use super::*;
    use crate::geometry::camera::Intrinsics;
    use crate::sensors::{DepthImage, RgbImage};

    /// A head (a sphere) on a mattress (z = 0), and optionally a box beyond it.
    struct Scene {
        centre: Vector3<f64>,
        radius: f64,
        block: Option<([f64; 3], [f64; 3])>,
    }

    impl Scene {
        fn hit(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<f64> {
            let mut best = f64::INFINITY;
            if d.z < 0.0 {
                best = -o.z / d.z;
            }
            let oc = o - self.centre;
            let (b, c) = (oc.dot(&d), oc.norm_squared() - self.radius * self.radius);
            let disc = b * b - d.norm_squared() * c;
            if disc >= 0.0 {
                let t = (-b - disc.sqrt()) / d.norm_squared();
                if t > 0.0 {
                    best = best.min(t);
                }
            }
            if let Some((lo, hi)) = self.block {
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                for k in 0..3 {
                    let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
                    t0 = t0.max(a.min(b));
                    t1 = t1.min(a.max(b));
                }
                if t0 <= t1 {
                    best = best.min(t0);
                }
            }
            best.is_finite().then_some(best)
        }

        fn view(&self, camera: &Camera) -> View {
            let k = &camera.intrinsics;
            let mut depth_mm = vec![0u16; (k.width * k.height) as usize];
            let eye = camera.room_from_cam.translation.vector;
            for y in 0..k.height {
                for x in 0..k.width {
                    let ray = k.ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5));
                    let d = camera.room_from_cam.rotation * ray;
                    if let Some(t) = self.hit(eye, d) {
                        depth_mm[(y * k.width + x) as usize] = (t * ray.z * 1e3).round() as u16;
                    }
                }
            }
            View {
                camera: camera.name.clone(),
                stamp_ns: 0,
                rgb: Arc::new(RgbImage {
                    width: 0,
                    height: 0,
                    data: Vec::new(),
                }),
                depth: Arc::new(DepthImage {
                    width: k.width,
                    height: k.height,
                    depth_mm,
                }),
            }
        }
    }

    fn cameras() -> Vec<Camera> {
        let k = Intrinsics::l515_640x480();
        let at = Point3::new(0.0, 1.0, 0.1);
        vec![
            Camera::looking_at("a", k, Point3::new(0.9, 0.4, 1.6), at),
            Camera::looking_at("b", k, Point3::new(-0.7, 2.0, 1.7), at),
        ]
    }

    fn region() -> PatientRegion {
        PatientRegion::on_surface(Isometry3::identity(), true)
    }

    const CROWN: [f64; 2] = [0.02, 1.14];

    fn head(block: Option<([f64; 3], [f64; 3])>) -> Scene {
        Scene {
            centre: Vector3::new(CROWN[0], CROWN[1] - 0.09, 0.10),
            radius: 0.09,
            block,
        }
    }

    fn refine(scene: &Scene, estimate: DVec3) -> Option<Crown> {
        let cams = cameras();
        let views: Vec<View> = cams.iter().map(|c| scene.view(c)).collect();
        refine_head_top(&views, &cams, &region(), estimate, &CrownOptions::default())
    }

    #[test]
    fn finds_the_crown_from_an_estimate_three_centimetres_off() {
        let c = refine(&head(None), DVec3::new(0.035, 1.11, 0.1)).expect("the head is seen");
        let p = c.position_room;
        assert!((p.y - CROWN[1]).abs() < 0.006, "along: {:.4}", p.y);
        assert!((p.x - CROWN[0]).abs() < 0.006, "across: {:.4}", p.x);
        assert!(c.shift_m > 0.02 && c.samples > 100, "{c:?}");
    }

    #[test]
    fn an_object_beyond_the_head_is_not_followed() {
        let block = Some(([-0.05, 1.17, 0.0], [0.09, 1.25, 0.12]));
        let c = refine(&head(block), DVec3::new(0.02, 1.16, 0.1)).expect("the head is seen");
        assert!((c.position_room.y - CROWN[1]).abs() < 0.006, "{c:?}");
    }

    #[test]
    fn nothing_seen_or_too_far_keeps_the_estimate() {
        let cams = cameras();
        let empty: Vec<View> = cams
            .iter()
            .map(|c| {
                let mut v = head(None).view(c);
                v.depth = Arc::new(DepthImage {
                    width: 640,
                    height: 480,
                    depth_mm: vec![0; 640 * 480],
                });
                v
            })
            .collect();
        let est = DVec3::new(0.02, 1.12, 0.1);
        let opt = CrownOptions::default();
        assert!(refine_head_top(&empty, &cams, &region(), est, &opt).is_none());
        // An estimate 20 cm short of the crown: the head runs past the end of the search.
        assert_eq!(refine(&head(None), DVec3::new(0.02, 0.94, 0.1)), None);
        assert!(refine(&head(None), DVec3::new(f64::NAN, 1.1, 0.1)).is_none());
    }
}
