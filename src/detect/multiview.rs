//! All camera views at once: one network session per view, run in parallel, the first stage on
//! the upright patient crop and the second on a zoomed crop of the upper body, which refines the
//! arms (the radial artery lies at the wrist) and the head. Both branches have a second stage:
//! the colour one runs its own network on the zoom, the depth one a network fine-tuned on
//! zoomed height maps (it sees through the drapes, where the colour branch is blind).

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

use super::crop::{PatientRegion, UprightCrop};
use super::depth_runs::depth_shifted;
use super::fusion::{Fusion, ViewContext};
use super::onnx::OnnxDetector;
use super::paper15::{Scored, to_paper15};
use super::visibility::visibility;
use super::zoom::{depth_zoom_crop, override_refined, upper_body_crop};
use super::{DetectError, Detector, Keypoint2d};
use crate::geometry::camera::Camera;
use crate::ml::InferenceBackend;
use crate::sensors::{FrameSet, View};

/// One view's detections.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewDetections {
    /// The camera.
    pub camera: String,
    /// The paper's 15 joints, in order.
    pub joints: Vec<Keypoint2d>,
    /// The first-stage crop (`None` when the patient region is not in view).
    pub crop: Option<UprightCrop>,
    /// The colour branch's second-stage crop, when it ran.
    pub zoom: Option<UprightCrop>,
    /// The depth branch's second-stage crop, when it ran.
    pub depth_zoom: Option<UprightCrop>,
    /// Wall time of this view, milliseconds.
    pub latency_ms: f64,
}

/// Which branches run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Branches {
    /// Colour alone.
    Rgb,
    /// Depth alone.
    Depth,
    /// Both, fused by reliability.
    Fused,
}

/// Options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectOptions {
    /// Which branches run (those loaded).
    pub branches: Branches,
    /// Run the second stage.
    pub second_stage: bool,
    /// The refined point replaces the first stage's when its score is at least this share of it.
    pub refine_score_ratio: f64,
    /// The depth branch runs on this many crops shifted by a fraction of its heatmap cell (1, 2
    /// or 4), and each joint is the score-weighted mean of the runs that agree: the heatmap's
    /// coarse grid then costs less precision. With the shipped 64-cell depth network, 2 runs
    /// gain a few tenths of a point of PCK@0.1 over 1 and lose as little to 4, at half the
    /// latency of 4 (`autocbct eval keypoints2d --depth-shifts N`).
    pub depth_shifts: usize,
    /// The depth branch also runs on the mirror image of each crop, with left and right
    /// swapped back, and the runs are merged as the shifted ones are. Off by default: measured
    /// on the first stage alone, one run and its mirror gave 95.7 % PCK@0.1 in clutter against
    /// 94.5 % for two shifted runs, but 91.3 % under drapes against 91.6 %, at the same cost
    /// (`autocbct eval keypoints2d --depth-flip true`).
    pub depth_flip: bool,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            branches: Branches::Fused,
            second_stage: true,
            refine_score_ratio: 0.8,
            depth_shifts: 2,
            depth_flip: false,
        }
    }
}

/// A detector per view.
pub struct MultiViewDetector {
    detectors: Vec<Box<dyn Detector>>,
    depth: Vec<Box<dyn Detector>>,
    depth_zoom: Vec<Box<dyn Detector>>,
    fusion: Option<Fusion>,
    /// Options.
    pub options: DetectOptions,
}

impl std::fmt::Debug for MultiViewDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MultiViewDetector")
            .field("views", &self.detectors.len())
            .field("options", &self.options)
            .finish()
    }
}

impl MultiViewDetector {
    /// Loads `views` sessions of the model a sidecar describes.
    pub fn load(
        backend: &dyn InferenceBackend,
        sidecar: &Path,
        views: usize,
    ) -> Result<Self, DetectError> {
        Ok(Self::new(sessions(backend, sidecar, views)?))
    }

    /// From ready detectors, one per view.
    pub fn new(detectors: Vec<Box<dyn Detector>>) -> Self {
        Self {
            detectors,
            depth: Vec::new(),
            depth_zoom: Vec::new(),
            fusion: None,
            options: DetectOptions::default(),
        }
    }

    /// Adds the depth branch (one session per view) and, to fuse it with the colour branch, the
    /// fusion's parameters (without them, [`Branches::Fused`] runs the colour branch alone).
    pub fn with_depth(
        mut self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
        fusion: Option<Fusion>,
    ) -> Result<Self, DetectError> {
        self.depth = sessions(backend, sidecar, self.detectors.len())?;
        self.fusion = fusion;
        Ok(self)
    }

    /// Adds the depth branch's second stage: a depth network for the upper-body zoom (one
    /// session per view). It runs only with the depth branch.
    pub fn with_depth_zoom(
        mut self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
    ) -> Result<Self, DetectError> {
        self.depth_zoom = sessions(backend, sidecar, self.detectors.len())?;
        Ok(self)
    }

    /// Adds the shipped depth zoom when it ships (unchanged when its model is absent).
    pub fn with_shipped_depth_zoom(
        self,
        backend: &dyn InferenceBackend,
    ) -> Result<Self, DetectError> {
        let zoom = super::onnx::default_depth_zoom_sidecar();
        if zoom.is_file() {
            self.with_depth_zoom(backend, &zoom)
        } else {
            Ok(self)
        }
    }

    /// Loads the shipped colour and depth models, the depth zoom and the fusion (colour alone
    /// when the depth model or the fusion file is absent; no depth second stage when its model
    /// is).
    pub fn load_default(backend: &dyn InferenceBackend, views: usize) -> Result<Self, DetectError> {
        let rgb = Self::load(backend, &super::onnx::default_rgb_sidecar(), views)?;
        let depth = super::onnx::default_depth_sidecar();
        let fusion = super::fusion::default_path();
        if depth.is_file() && fusion.is_file() {
            rgb.with_depth(backend, &depth, Some(Fusion::read(&fusion)?))?
                .with_shipped_depth_zoom(backend)
        } else {
            Ok(rgb)
        }
    }

    /// True when the depth branch has its second stage.
    pub fn has_depth_zoom(&self) -> bool {
        !self.depth_zoom.is_empty()
    }

    /// True when the depth branch is loaded.
    pub fn has_depth(&self) -> bool {
        !self.depth.is_empty()
    }

    /// True when these branches can run as asked (the depth branch loaded; for fusion, also the
    /// fusion's parameters).
    pub fn supports(&self, branches: Branches) -> bool {
        match branches {
            Branches::Rgb => true,
            Branches::Depth => self.has_depth(),
            Branches::Fused => self.has_depth() && self.fusion.is_some(),
        }
    }

    /// The first detector's name.
    pub fn name(&self) -> &str {
        self.detectors.first().map_or("none", |d| d.name())
    }

    /// Detects in every view of a frameset; `cameras` are matched to views by name.
    pub fn detect(
        &mut self,
        frames: &FrameSet,
        cameras: &[Camera],
        region: &PatientRegion,
    ) -> Result<Vec<ViewDetections>, DetectError> {
        if frames.views.len() > self.detectors.len() {
            return Err(DetectError::Input(format!(
                "{} views but {} detector sessions",
                frames.views.len(),
                self.detectors.len()
            )));
        }
        let mut jobs = Vec::with_capacity(frames.views.len());
        for view in &frames.views {
            let cam = cameras
                .iter()
                .find(|c| c.name == view.camera)
                .ok_or_else(|| {
                    DetectError::Input(format!(
                        "view {} has no calibration (calibrated: {})",
                        view.camera,
                        cameras
                            .iter()
                            .map(|c| c.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                })?;
            jobs.push((view, cam));
        }
        let options = self.options;
        let fusion = self.fusion.as_ref();
        let mut depth: Vec<Option<&mut Box<dyn Detector>>> =
            self.depth.iter_mut().map(Some).collect();
        depth.resize_with(self.detectors.len(), || None);
        let mut zoom: Vec<Option<&mut Box<dyn Detector>>> =
            self.depth_zoom.iter_mut().map(Some).collect();
        zoom.resize_with(self.detectors.len(), || None);
        self.detectors
            .par_iter_mut()
            .zip(depth)
            .zip(zoom)
            .zip(jobs)
            .map(|(((det, depth), zoom), (view, cam))| {
                let depth = DepthNets {
                    first: depth.map(|d| d.as_mut()),
                    zoom: zoom.map(|d| d.as_mut()),
                };
                detect_view(det.as_mut(), depth, fusion, view, cam, region, options)
            })
            .collect()
    }
}

/// `views` sessions of the model a sidecar describes.
fn sessions(
    backend: &dyn InferenceBackend,
    sidecar: &Path,
    views: usize,
) -> Result<Vec<Box<dyn Detector>>, DetectError> {
    (0..views)
        .map(|_| OnnxDetector::load(backend, sidecar).map(|d| Box::new(d) as Box<dyn Detector>))
        .collect()
}

/// One view's depth networks: the first stage's and the zoom's.
struct DepthNets<'a> {
    first: Option<&'a mut (dyn Detector + 'static)>,
    zoom: Option<&'a mut (dyn Detector + 'static)>,
}

fn detect_view(
    det: &mut dyn Detector,
    depth: DepthNets<'_>,
    fusion: Option<&Fusion>,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    options: DetectOptions,
) -> Result<ViewDetections, DetectError> {
    let t = Instant::now();
    let size = det.input_size();
    let none = Keypoint2d {
        uv_px: [f64::NAN; 2],
        rho: 0.0,
        visibility: 0.0,
        refined: false,
    };
    let Some(crop) = UprightCrop::for_region(cam, region, size) else {
        return Ok(ViewDetections {
            camera: view.camera.clone(),
            joints: vec![none; 15],
            crop: None,
            zoom: None,
            depth_zoom: None,
            latency_ms: t.elapsed().as_secs_f64() * 1e3,
        });
    };
    // What runs: the branches asked for, as far as they are loaded.
    let branches = match (depth.first.is_some(), fusion.is_some(), options.branches) {
        (false, _, _) | (true, false, Branches::Fused) => Branches::Rgb,
        (true, _, b) => b,
    };
    let depth_alone = branches == Branches::Depth;
    let names = det.joints().to_vec();
    let raw = if depth_alone {
        Vec::new()
    } else {
        det.detect(view, cam, region, &crop)?
    };
    let mut p15 = to_paper15(&names, &raw);
    let mut refined = [false; 15];
    let mut zoom = None;
    if options.second_stage
        && !depth_alone
        && let Some(z) = upper_body_crop(&names, &raw, &crop, cam)
    {
        let raw2 = det.detect(view, cam, region, &z)?;
        let p2 = to_paper15(&names, &raw2);
        refined = override_refined(&mut p15, &p2, &z, options.refine_score_ratio);
        zoom = Some(z);
    }
    let mut depth_zoom = None;
    if branches != Branches::Rgb
        && let Some(d) = depth.first
        && let Some(dcrop) = UprightCrop::for_region(cam, region, d.input_size())
    {
        let names = d.joints().to_vec();
        let shifts = (options.depth_shifts, options.depth_flip);
        let mut pd = depth_shifted(d, view, cam, region, &dcrop, shifts, &names)?;
        let mut depth_refined = [false; 15];
        if options.second_stage
            && let Some(z) = depth.zoom
            && let Some(zc) = depth_zoom_crop(&pd, &dcrop, cam, z.input_size())
        {
            let names = z.joints().to_vec();
            let pz = depth_shifted(z, view, cam, region, &zc, shifts, &names)?;
            depth_refined = override_refined(&mut pd, &pz, &zc, options.refine_score_ratio);
            depth_zoom = Some(zc);
        }
        let context = ViewContext::new(cam, &view.depth, region, &crop);
        for (i, slot) in p15.iter_mut().enumerate() {
            *slot = match fusion.filter(|_| branches == Branches::Fused) {
                None => {
                    refined[i] = depth_refined[i];
                    pd[i]
                }
                Some(f) => f
                    .fuse(i, *slot, pd[i], refined[i], Some(&context))
                    .map(|x| {
                        if x.rgb_share < 0.5 {
                            refined[i] = depth_refined[i];
                        }
                        (x.uv_px, x.score)
                    }),
            };
        }
    }
    let joints = p15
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
        latency_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}
