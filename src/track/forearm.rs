//! The radial artery refined on depth: the middle of the forearm, from the depth images.
//!
//! The fitted mesh puts the radial artery on its forearm, and the forearm sits where a few
//! pixels of 2D error in two or three views put it: 1–2 cm off to the side. In depth the
//! forearm is a ridge on the mattress or the arm board whose two edges are plain to see. So a
//! slice across the forearm (the mesh's elbow-to-wrist direction) at the target is cut from the
//! depth samples and from the mesh's forearm; the run of occupied bins under the mesh's forearm
//! gives the real forearm's middle, and the target moves sideways by the difference. The mesh
//! keeps the artery's place on the forearm (the thumb side, which depends on how the hand lies)
//! and its place along it.
//!
//! Finding the wrist along the forearm from the fingertips' end in depth was tried: it halved
//! the error on some patients and doubled it on others (a fingertip's end is thin and noisy in
//! depth), so it is not done.
//!
//! A forearm resting against the thigh has no gap beside it: the run is then wider than any
//! forearm, and the mesh's target stands.

use glam::DVec3;
use nalgebra::Point3;

use super::depth_samples;
use crate::detect::PatientRegion;
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// How the forearm is searched for.
#[derive(Clone, Debug, PartialEq)]
pub struct ForearmOptions {
    /// Half thickness of the slice along the forearm, metres.
    pub slice_half_m: f64,
    /// Half width of the search across the forearm, around the mesh's, metres.
    pub search_half_width_m: f64,
    /// Samples this close to the mattress are the mattress, metres.
    pub min_height_m: f64,
    /// Samples this far above the target are not the forearm, metres.
    pub max_above_m: f64,
    /// The bins across the forearm, metres.
    pub bin_m: f64,
    /// Samples a bin needs to count.
    pub min_samples_per_bin: usize,
    /// A forearm's width at the wrist: narrower or wider runs are not trusted, metres.
    pub width_range_m: [f64; 2],
    /// A shift beyond this is not trusted, metres.
    pub max_shift_m: f64,
}

impl Default for ForearmOptions {
    fn default() -> Self {
        Self {
            slice_half_m: 0.015,
            search_half_width_m: 0.10,
            min_height_m: 0.01,
            max_above_m: 0.08,
            bin_m: 0.005,
            min_samples_per_bin: 2,
            width_range_m: [0.035, 0.10],
            max_shift_m: 0.04,
        }
    }
}

/// The forearm found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forearm {
    /// The refined target, room frame, metres.
    pub position_room: DVec3,
    /// How far it moved across the forearm, metres.
    pub shift_m: f64,
    /// The forearm's width in the slice, metres.
    pub width_m: f64,
}

/// Finds the forearm under the mesh's target `target_room`; `arm_room` are the posed mesh's
/// forearm vertices, `elbow_wrist_room` its elbow and wrist joints (room frame). `None` when the
/// slice does not show one forearm clearly.
#[allow(clippy::too_many_arguments)]
pub fn refine_radial_artery(
    views: &[View],
    cameras: &[Camera],
    region: &PatientRegion,
    arm_room: &[DVec3],
    elbow_wrist_room: [DVec3; 2],
    target_room: DVec3,
    opt: &ForearmOptions,
) -> Option<Forearm> {
    let surf = |v: DVec3| {
        let q = region.surface(&Point3::new(v.x, v.y, v.z));
        DVec3::new(q.x, q.y, q.z)
    };
    let t = surf(target_room);
    if !t.is_finite() {
        return None;
    }
    // The forearm's direction on the mattress (the mesh's elbow to wrist), and across it.
    let [elbow, wrist] = elbow_wrist_room.map(surf);
    let along = (wrist - elbow).with_z(0.0).try_normalize()?;
    let slice = Slice {
        t,
        along,
        across: DVec3::new(-along.y, along.x, 0.0),
    };
    // The mesh's forearm in the slice: its extent across the forearm.
    let mesh_u: Vec<f64> = arm_room
        .iter()
        .map(|v| slice.coords(surf(*v)))
        .filter(|(a, _)| a.abs() <= opt.slice_half_m)
        .map(|(_, u)| u)
        .collect();
    if mesh_u.len() < 4 {
        return None;
    }
    let (mlo, mhi) = mesh_u
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), u| (a.min(*u), b.max(*u)));
    let mesh_mid = 0.5 * (mlo + mhi);
    // The depth samples in the slice, binned across the forearm around the mesh's.
    let bins = (2.0 * opt.search_half_width_m / opt.bin_m).ceil() as usize;
    let mut count = vec![0usize; bins];
    let z_max = (t.z + opt.max_above_m).min(region.height_m);
    let mut corners = Vec::with_capacity(8);
    for du in [-opt.search_half_width_m, opt.search_half_width_m] {
        for da in [-opt.slice_half_m, opt.slice_half_m] {
            for z in [0.0, z_max] {
                let c = slice.t + slice.across * (mesh_mid + du) + slice.along * da;
                corners.push(Point3::new(c.x, c.y, z));
            }
        }
    }
    depth_samples::for_each(views, cameras, region, &corners, 1, |q| {
        let (a, u) = slice.coords(DVec3::new(q.x, q.y, q.z));
        let u = u - mesh_mid + opt.search_half_width_m;
        if a.abs() <= opt.slice_half_m
            && u >= 0.0
            && u < 2.0 * opt.search_half_width_m
            && q.z >= opt.min_height_m
            && q.z <= z_max
            && let Some(c) = count.get_mut((u / opt.bin_m) as usize)
        {
            *c += 1;
        }
    });
    // The run of occupied bins under the mesh's forearm (or the nearest one to its middle).
    let occupied = |b: usize| count[b] >= opt.min_samples_per_bin;
    let centre = bins / 2;
    let seed = (0..bins)
        .filter(|b| occupied(*b))
        .min_by_key(|b| b.abs_diff(centre))?;
    if seed.abs_diff(centre) as f64 * opt.bin_m > 0.5 * (mhi - mlo) + opt.bin_m {
        return None;
    }
    let (mut lo, mut hi) = (seed, seed);
    while lo > 0 && occupied(lo - 1) {
        lo -= 1;
    }
    while hi + 1 < bins && occupied(hi + 1) {
        hi += 1;
    }
    if lo == 0 || hi + 1 == bins {
        // The run reaches the end of the search: not one forearm.
        return None;
    }
    let width = (hi + 1 - lo) as f64 * opt.bin_m;
    if width < opt.width_range_m[0] || width > opt.width_range_m[1] {
        return None;
    }
    let mid = mesh_mid - opt.search_half_width_m + 0.5 * (lo + hi + 1) as f64 * opt.bin_m;
    let shift = mid - mesh_mid;
    if shift.abs() > opt.max_shift_m {
        return None;
    }
    let moved = t + slice.across * shift;
    let p = region.room(moved.x, moved.y, moved.z);
    Some(Forearm {
        position_room: DVec3::new(p.x, p.y, p.z),
        shift_m: shift,
        width_m: width,
    })
}

/// A slice across the forearm at the target, in the patient surface frame.
struct Slice {
    t: DVec3,
    along: DVec3,
    across: DVec3,
}

impl Slice {
    /// A surface-frame point's offsets from the target along and across the forearm, metres.
    fn coords(&self, q: DVec3) -> (f64, f64) {
        let d = (q - self.t).with_z(0.0);
        (d.dot(self.along), d.dot(self.across))
    }
}
