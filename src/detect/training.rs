//! Training data for a depth keypoint network, made by the simulated suite: upright height-map
//! crops of every view (the same crops the detector cuts at run time) with the true joints in
//! crop coordinates.
//!
//! `autocbct dev depth-crops` writes them as npz; the recipe in `assets/models/depth_keypoints/`
//! trains on that file. With `--zoom`, the crops are the second stage's instead: the upper body
//! framed from the true joints with the scatter of a first-stage detection, for the depth zoom
//! network in `assets/models/depth_zoom/`. With `--parts`, they are the second stage's part crops
//! (each forearm and the head, [`super::parts`]), framed the same way, for the part network in
//! `assets/models/depth_parts/`.

use glam::DVec2;

use super::crop::UprightCrop;
use super::parts::Part;
use super::region::PatientRegion;
use super::zoom::{ZOOM_FRAMES, upper_body_zoom};
use crate::body::joints::PAPER15;
use crate::sim::{Scenario, SimulatedSuite};
use crate::util::rng::Rng;

/// The height range the depth network reads, metres above the patient surface.
pub const HEIGHT_RANGE_M: [f64; 2] = [-0.1, 0.6];

/// One crop and its truth.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthSample {
    /// `size × size` heights above the patient surface, metres.
    pub height_m: Vec<f32>,
    /// The paper's 15 joints in the crop, (x, y) as fractions of its side.
    pub uv: [[f64; 2]; 15],
    /// Inside the image.
    pub in_frustum: [bool; 15],
    /// Hidden by something (drape, staff, C-arm, the patient's own body).
    pub occluded: [bool; 15],
    /// The scenario's name.
    pub scenario: String,
}

/// Which crops [`depth_crops`] cuts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CropKind {
    /// The first stage's crop of the whole patient region.
    Patient,
    /// The second stage's zoom on the upper body.
    UpperBody,
    /// The second stage's part crops: each forearm and the head, one sample each.
    Parts,
}

/// The second stage's crop as it is cut at run time from first-stage detections, made from the
/// true joints: each moved by Gaussian noise of 1 % of the first crop's side (the first stage's
/// scatter), then the crop scaled by ±10 % and moved by up to 4 % of its side.
fn zoom_from_truth(
    first: &UprightCrop,
    cam: &crate::geometry::camera::Camera,
    truth: &[crate::sim::truth::Joint2d],
    rng: &mut Rng,
) -> Option<UprightCrop> {
    let sd = first.side_px() * 0.01;
    let pts: Vec<DVec2> = PAPER15
        .iter()
        .zip(truth)
        .filter(|(n, j)| ZOOM_FRAMES.contains(n) && j.in_frustum)
        .map(|(_, j)| DVec2::new(j.uv[0] + rng.normal() * sd, j.uv[1] + rng.normal() * sd))
        .collect();
    Some(jittered(upper_body_zoom(&pts, first, cam)?, 0.04, rng))
}

/// A crop moved by up to `shift` of its side along each axis, then scaled by ±10 %: the spread of
/// a run-time crop around the one framed from the truth.
fn jittered(c: UprightCrop, shift: f64, rng: &mut Rng) -> UprightCrop {
    let s = f64::from(c.size);
    let moved = c.shifted(rng.range(-shift, shift) * s, rng.range(-shift, shift) * s);
    UprightCrop {
        scale: moved.scale * rng.range(0.9, 1.1),
        ..moved
    }
}

/// The part crops as they are cut at run time from the depth branch's points, made from the
/// true joints: each moved by Gaussian noise of 1 % of the first crop's side, then each crop
/// scaled by ±10 % and moved by up to 5 % of its side. Parts whose framing joints lie outside
/// the image are skipped.
fn parts_from_truth(
    first: &UprightCrop,
    truth: &[crate::sim::truth::Joint2d],
    rng: &mut Rng,
) -> Vec<UprightCrop> {
    let sd = first.side_px() * 0.01;
    let pts: [super::paper15::Scored; 15] = std::array::from_fn(|i| {
        let j = &truth[i];
        j.in_frustum.then(|| {
            let p = DVec2::new(j.uv[0] + rng.normal() * sd, j.uv[1] + rng.normal() * sd);
            (p, 1.0)
        })
    });
    Part::ALL
        .iter()
        .filter_map(|part| part.crop(&pts, first, first.size))
        .map(|c| jittered(c, 0.05, rng))
        .collect()
}

/// Renders `per_seed` framesets for each of `seeds` seeds of each scenario and cuts a crop of
/// every view (of the `kind` asked for). `progress` gets (done, total).
pub fn depth_crops(
    scenarios: &[Scenario],
    seeds: std::ops::Range<u64>,
    per_seed: u64,
    size: u32,
    kind: CropKind,
    progress: &dyn Fn(usize, usize),
) -> Result<Vec<DepthSample>, crate::sim::suite::SimError> {
    let total = scenarios.len() * seeds.clone().count();
    let mut out = Vec::new();
    let mut done = 0;
    let body = crate::body::Body::shared_default()
        .map_err(|e| crate::sim::suite::SimError::Model(e.to_string()))?;
    for sc in scenarios {
        for seed in seeds.clone() {
            let sim = SimulatedSuite::with_body(sc.clone(), seed, body.clone())?;
            let state = sim.initial_state.clone();
            let Some(region) =
                PatientRegion::for_suite(&sim.suite, &state, sim.patient.sample.head_first)
            else {
                continue;
            };
            for k in 0..per_seed {
                let (fs, truth) = sim.frame(k * 9 + seed % 5, &state);
                for (view, vt) in fs.views.iter().zip(&truth.views) {
                    let Some(cam) = sim.cameras.iter().find(|c| c.name == view.camera) else {
                        continue;
                    };
                    let Some(first) = UprightCrop::for_region(cam, &region, size) else {
                        continue;
                    };
                    let mut rng = Rng::new(seed.wrapping_mul(1_000_003) ^ out.len() as u64);
                    let crops = match kind {
                        CropKind::Patient => vec![first],
                        CropKind::UpperBody => zoom_from_truth(&first, cam, &vt.paper15, &mut rng)
                            .into_iter()
                            .collect(),
                        CropKind::Parts => parts_from_truth(&first, &vt.paper15, &mut rng),
                    };
                    for crop in crops {
                        let mut height_m = vec![0.0; (size * size) as usize];
                        crop.sample_height(
                            cam,
                            &region,
                            &view.depth,
                            HEIGHT_RANGE_M,
                            &mut height_m,
                        );
                        let mut s = DepthSample {
                            height_m,
                            uv: [[0.0; 2]; 15],
                            in_frustum: [false; 15],
                            occluded: [false; 15],
                            scenario: sc.name.clone(),
                        };
                        for (i, j) in vt.paper15.iter().enumerate() {
                            let q = crop.to_crop(glam::DVec2::new(j.uv[0], j.uv[1]));
                            s.uv[i] = [q.x / f64::from(size), q.y / f64::from(size)];
                            s.in_frustum[i] = j.in_frustum;
                            s.occluded[i] = j.occluded_by.is_some();
                        }
                        out.push(s);
                    }
                }
            }
            done += 1;
            progress(done, total);
        }
    }
    Ok(out)
}
