//! The second stage: a zoomed, upright crop of the upper body cut from the first stage's
//! detections, and the rule by which its points override the first stage's for the joints it
//! refines (the arms, with the radial artery at the wrist, and the head). The colour and the depth
//! branches share both, and the depth zoom network trains on crops framed the same way
//! ([`super::training`]).

use glam::DVec2;

use super::RawKeypoint;
use super::crop::UprightCrop;
use super::paper15::Scored;
use crate::body::joints::PAPER15;
use crate::geometry::camera::Camera;

/// The joints the second stage may override.
pub const REFINED: [&str; 11] = [
    "right_hip",
    "left_hip",
    "right_wrist",
    "left_wrist",
    "right_elbow",
    "left_elbow",
    "right_shoulder",
    "left_shoulder",
    "neck",
    "head_top",
    "nose",
];

/// The depth zoom: framed on the first stage's upper-body joints (score ≥ 0.2), `size` wide.
pub(super) fn depth_zoom_crop(
    pd: &[Scored; 15],
    first: &UprightCrop,
    cam: &Camera,
    size: u32,
) -> Option<UprightCrop> {
    let pts: Vec<DVec2> = PAPER15
        .iter()
        .zip(pd)
        .filter_map(|(n, k)| match k {
            Some((p, s)) if ZOOM_FRAMES.contains(n) && *s >= 0.2 && p.is_finite() => Some(*p),
            _ => None,
        })
        .collect();
    let first = UprightCrop { size, ..*first };
    upper_body_zoom(&pts, &first, cam)
}

/// The second stage's rule, for either branch: a [`REFINED`] joint takes the zoom's point when
/// the zoom scores it at least `ratio` of the first stage, within a quarter of the zoom's side
/// of the first stage's point, inside the zoom. Returns which joints it took.
pub(super) fn override_refined(
    first: &mut [Scored; 15],
    zoomed: &[Scored; 15],
    zoom: &UprightCrop,
    ratio: f64,
) -> [bool; 15] {
    override_joints(first, zoomed, zoom, (ratio, 0.25), &REFINED)
}

/// [`override_refined`]'s rule for the named `joints` only (a part crop's), with its own
/// `(ratio, gate)`: the gate is the share of the crop's side the point may move.
pub(super) fn override_joints(
    first: &mut [Scored; 15],
    zoomed: &[Scored; 15],
    zoom: &UprightCrop,
    (ratio, gate): (f64, f64),
    joints: &[&str],
) -> [bool; 15] {
    let gate_px = zoom.side_px() * gate;
    let mut refined = [false; 15];
    for (i, name) in PAPER15.iter().enumerate() {
        if !joints.contains(name) {
            continue;
        }
        if let (Some((a, sa)), Some((b, sb))) = (first[i], zoomed[i])
            && sb >= sa * ratio
            && (a - b).length() < gate_px
            && inside_crop(zoom, b)
        {
            first[i] = Some((b, sb));
            refined[i] = true;
        }
    }
    refined
}

fn inside_crop(c: &UprightCrop, p: DVec2) -> bool {
    let q = c.to_crop(p);
    let s = f64::from(c.size);
    q.x >= 0.0 && q.y >= 0.0 && q.x < s && q.y < s
}

/// The zoomed crop: the head, shoulders, arms and hips the first stage found (score ≥ 0.2),
/// padded, upright like the first crop; `None` when too little was found or the zoom would not
/// gain resolution.
pub(super) fn upper_body_crop(
    names: &[String],
    raw: &[RawKeypoint],
    first: &UprightCrop,
    cam: &Camera,
) -> Option<UprightCrop> {
    // The paper-15 names, and the ears of a COCO model.
    let frames = |n: &str| ZOOM_FRAMES.contains(&n) || n == "left_ear" || n == "right_ear";
    let pts: Vec<DVec2> = names
        .iter()
        .zip(raw)
        .filter(|(n, k)| frames(n) && k.score >= 0.2 && k.uv_px.is_finite())
        .map(|(_, k)| k.uv_px)
        .collect();
    upper_body_zoom(&pts, first, cam)
}

/// The paper-15 joints the zoomed crop frames: the head, shoulders, arms and hips.
pub const ZOOM_FRAMES: [&str; 11] = [
    "nose",
    "head_top",
    "neck",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
];

/// The zoomed crop around upper-body points (image pixels), upright like the first crop and
/// the same size; `None` with fewer than 5 points, or when it would not gain resolution (its
/// pixels at least 0.8 of the first crop's) or would be over twice the image. The colour and
/// depth second stages cut it at run time, and the depth zoom network trains on it.
pub fn upper_body_zoom(points: &[DVec2], first: &UprightCrop, cam: &Camera) -> Option<UprightCrop> {
    if points.len() < 5 {
        return None;
    }
    let z = UprightCrop::around(points, first.up(), first.size, 1.35, 48.0, first.lens)?;
    let w = f64::from(cam.intrinsics.width.max(cam.intrinsics.height));
    (z.scale < first.scale * 0.8 && z.side_px() < w * 2.0).then_some(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crop() -> UprightCrop {
        UprightCrop {
            size: 128,
            centre_px: DVec2::new(320.0, 240.0),
            x_axis: DVec2::new(1.0, 0.0),
            scale: 1.0,
            mirrored: false,
            lens: None,
        }
    }

    fn index(name: &str) -> usize {
        PAPER15.iter().position(|n| *n == name).unwrap()
    }

    #[test]
    fn the_zoom_overrides_only_refined_joints_it_scores_well_near_the_first_point() {
        let z = crop();
        let (wrist, ankle, elbow, head) = (
            index("right_wrist"),
            index("right_ankle"),
            index("left_elbow"),
            index("head_top"),
        );
        let mut first: [Scored; 15] = [None; 15];
        first[wrist] = Some((DVec2::new(300.0, 240.0), 0.8));
        first[ankle] = Some((DVec2::new(330.0, 240.0), 0.8));
        first[elbow] = Some((DVec2::new(340.0, 250.0), 0.8));
        first[head] = Some((DVec2::new(320.0, 200.0), 0.8));
        let mut zoomed: [Scored; 15] = [None; 15];
        // Near and confident: taken.
        zoomed[wrist] = Some((DVec2::new(303.0, 242.0), 0.7));
        // Not a refined joint: ignored.
        zoomed[ankle] = Some((DVec2::new(331.0, 240.0), 0.9));
        // Too weak (below 0.8 of the first score): ignored.
        zoomed[elbow] = Some((DVec2::new(341.0, 250.0), 0.5));
        // Beyond a quarter of the zoom's 128 px side: ignored.
        zoomed[head] = Some((DVec2::new(320.0, 160.0), 0.9));
        let before = first;
        let refined = override_refined(&mut first, &zoomed, &z, 0.8);
        assert!(refined[wrist] && first[wrist] == zoomed[wrist]);
        for j in [ankle, elbow, head] {
            assert!(!refined[j] && first[j] == before[j], "{}", PAPER15[j]);
        }
    }

    #[test]
    fn the_depth_zoom_frames_the_upper_body_at_a_finer_scale() {
        let cam = Camera::looking_at(
            "cam0",
            crate::geometry::camera::Intrinsics::l515_640x480(),
            nalgebra::Point3::new(0.0, -1.5, 2.5),
            nalgebra::Point3::new(0.0, 0.0, 0.2),
        );
        let first = UprightCrop {
            scale: 3.0,
            ..crop()
        };
        let mut pd: [Scored; 15] = [None; 15];
        for (i, name) in PAPER15.iter().enumerate() {
            let p = DVec2::new(280.0 + 6.0 * i as f64, 200.0 + 4.0 * i as f64);
            pd[i] = Some((p, if ZOOM_FRAMES.contains(name) { 0.9 } else { 0.1 }));
        }
        let z = depth_zoom_crop(&pd, &first, &cam, 128).unwrap();
        assert!(
            z.scale < first.scale * 0.8,
            "{} against {}",
            z.scale,
            first.scale
        );
        for (i, name) in PAPER15.iter().enumerate() {
            if ZOOM_FRAMES.contains(name) {
                let q = z.to_crop(pd[i].unwrap().0);
                assert!(
                    q.min_element() >= 0.0 && q.max_element() < 128.0,
                    "{name} {q}"
                );
            }
        }
        // Four points are too few to frame anything.
        let few: [Scored; 15] = std::array::from_fn(|i| if i < 4 { pd[i] } else { None });
        assert!(depth_zoom_crop(&few, &first, &cam, 128).is_none());
    }
}
