//! One view's detection: the colour branch (its first stage and, unless turned off when fused,
//! its zoom) and the depth branch (its first stage, zoom and part crops) run side by side on
//! the thread pool, since neither needs the other until the fusion; then each joint gets its
//! visibility. With three views on two cores, six branch tasks balance better than three view
//! tasks.

use std::time::Instant;

use super::crop::UprightCrop;
use super::depth_runs::depth_shifted;
use super::fusion::{Fusion, ViewContext};
use super::multiview::{Branches, DetectOptions, ViewDetections};
use super::paper15::{Scored, to_paper15};
use super::parts::refine_parts;
use super::region::PatientRegion;
use super::visibility::visibility;
use super::zoom::{depth_zoom_crop, override_refined, upper_body_crop};
use super::{DetectError, Detector, Keypoint2d};
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// One view's depth networks: the first stage's, the zoom's and the parts'.
pub(super) struct DepthNets<'a> {
    pub first: Option<&'a mut (dyn Detector + 'static)>,
    pub zoom: Option<&'a mut (dyn Detector + 'static)>,
    pub parts: Option<&'a mut (dyn Detector + 'static)>,
}

/// What a branch found in one view: the paper-15 points, which of them a second stage refined,
/// and the second-stage crops it cut.
#[derive(Default)]
struct BranchOut {
    points: [Scored; 15],
    refined: [bool; 15],
    zoom: Option<UprightCrop>,
    parts: Vec<UprightCrop>,
}

/// The colour branch: the network on the upright crop, then (with `zoom`) on its upper-body
/// zoom.
fn colour_branch(
    det: &mut dyn Detector,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    crop: &UprightCrop,
    zoom: bool,
    ratio: f64,
) -> Result<BranchOut, DetectError> {
    let names = det.joints().to_vec();
    let raw = det.detect(view, cam, region, crop)?;
    let mut out = BranchOut {
        points: to_paper15(&names, &raw),
        ..BranchOut::default()
    };
    if zoom && let Some(z) = upper_body_crop(&names, &raw, crop, cam) {
        let raw2 = det.detect(view, cam, region, &z)?;
        let p2 = to_paper15(&names, &raw2);
        out.refined = override_refined(&mut out.points, &p2, &z, ratio);
        out.zoom = Some(z);
    }
    Ok(out)
}

/// The depth branch: the height-map network on the patient crop, then on its upper-body zoom,
/// then on the part crops. `None` when its first network is not loaded or the region is not in
/// view.
fn depth_branch(
    depth: DepthNets<'_>,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    options: DetectOptions,
) -> Result<Option<BranchOut>, DetectError> {
    let Some(d) = depth.first else {
        return Ok(None);
    };
    let Some(dcrop) = UprightCrop::for_region(cam, region, d.input_size()) else {
        return Ok(None);
    };
    let names = d.joints().to_vec();
    let shifts = (options.depth_shifts, options.depth_flip);
    let ratio = options.refine_score_ratio;
    let mut out = BranchOut {
        points: depth_shifted(d, view, cam, region, &dcrop, shifts, &names)?,
        ..BranchOut::default()
    };
    if options.second_stage
        && let Some(z) = depth.zoom
        && let Some(zc) = depth_zoom_crop(&out.points, &dcrop, cam, z.input_size())
    {
        let names = z.joints().to_vec();
        let zoom_shifts = (options.zoom_shifts, options.depth_flip);
        let pz = depth_shifted(z, view, cam, region, &zc, zoom_shifts, &names)?;
        out.refined = override_refined(&mut out.points, &pz, &zc, ratio);
        out.zoom = Some(zc);
    }
    if options.second_stage
        && options.part_crops
        && let Some(net) = depth.parts
    {
        let part_shifts = (options.part_shifts, options.depth_flip);
        let (took, crops) = refine_parts(
            net,
            view,
            cam,
            region,
            &dcrop,
            &mut out.points,
            part_shifts,
            (options.part_score_ratio, options.part_gate),
        )?;
        for (r, t) in out.refined.iter_mut().zip(took) {
            *r |= t;
        }
        out.parts = crops;
    }
    Ok(Some(out))
}

/// Detects the paper's 15 joints in one view with the branches `options` asks for (as far as
/// they are loaded), fused by reliability when both ran.
pub(super) fn detect_view(
    det: &mut dyn Detector,
    depth: DepthNets<'_>,
    fusion: Option<&Fusion>,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    options: DetectOptions,
) -> Result<ViewDetections, DetectError> {
    let t = Instant::now();
    let none = Keypoint2d {
        uv_px: [f64::NAN; 2],
        rho: 0.0,
        visibility: 0.0,
        refined: false,
    };
    let Some(crop) = UprightCrop::for_region(cam, region, det.input_size()) else {
        return Ok(ViewDetections {
            camera: view.camera.clone(),
            joints: vec![none; 15],
            crop: None,
            zoom: None,
            depth_zoom: None,
            depth_parts: Vec::new(),
            latency_ms: t.elapsed().as_secs_f64() * 1e3,
        });
    };
    // What runs: the branches asked for, as far as they are loaded.
    let branches = match (depth.first.is_some(), fusion.is_some(), options.branches) {
        (false, _, _) | (true, false, Branches::Fused) => Branches::Rgb,
        (true, _, b) => b,
    };
    let colour_zoom =
        options.second_stage && (branches == Branches::Rgb || options.colour_zoom_fused);
    let ratio = options.refine_score_ratio;
    let (colour, depth) = rayon::join(
        || match branches {
            Branches::Depth => Ok(BranchOut::default()),
            _ => colour_branch(det, view, cam, region, &crop, colour_zoom, ratio),
        },
        || match branches {
            Branches::Rgb => Ok(None),
            _ => depth_branch(depth, view, cam, region, options),
        },
    );
    let BranchOut {
        mut points,
        mut refined,
        zoom,
        ..
    } = colour?;
    let (mut depth_zoom, mut depth_parts) = (None, Vec::new());
    if let Some(d) = depth? {
        let context = ViewContext::new(cam, &view.depth, region, &crop);
        for (i, slot) in points.iter_mut().enumerate() {
            *slot = match fusion.filter(|_| branches == Branches::Fused) {
                None => {
                    refined[i] = d.refined[i];
                    d.points[i]
                }
                Some(f) => f
                    .fuse(i, *slot, d.points[i], refined[i], Some(&context))
                    .map(|x| {
                        if x.rgb_share < 0.5 {
                            refined[i] = d.refined[i];
                        }
                        (x.uv_px, x.score)
                    }),
            };
        }
        depth_zoom = d.zoom;
        depth_parts = d.parts;
    }
    let joints = points
        .iter()
        .zip(refined)
        .map(|(k, refined): (&Scored, bool)| match k {
            Some((uv, s)) => Keypoint2d {
                uv_px: [uv.x, uv.y],
                rho: *s,
                visibility: visibility(cam, &view.depth, region, *uv),
                refined,
            },
            None => none,
        })
        .collect();
    Ok(ViewDetections {
        camera: view.camera.clone(),
        joints,
        crop: Some(crop),
        zoom,
        depth_zoom,
        depth_parts,
        latency_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}
