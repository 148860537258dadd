//! All camera views at once, each with network sessions of its own (two per depth network, see
//! [`super::twin`]), run in parallel: the first stage on the upright patient crop and the second
//! on a zoomed crop of the upper body, which refines the arms (the radial artery lies at the
//! wrist) and the head. Both branches have a second stage: the colour one runs its own network
//! on the zoom, the depth one a network fine-tuned on zoomed height maps (it sees through the
//! drapes, where the colour branch is blind). The depth branch then crops each forearm and the
//! head tightly, and a network fine-tuned on such crops refines the wrists, elbows, head top and
//! nose there ([`super::parts`]).

use std::path::Path;

use rayon::prelude::*;

use super::crop::UprightCrop;
use super::fusion::Fusion;
use super::onnx::VerifiedModel;
use super::region::PatientRegion;
use super::twin::TwinDetector;
use super::view::{DepthNets, detect_view};
use super::{DetectError, Detector, Keypoint2d};
use crate::geometry::camera::Camera;
use crate::ml::InferenceBackend;
use crate::sensors::FrameSet;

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
    /// The depth branch's part crops (forearms, head), those it cut.
    pub depth_parts: Vec<UprightCrop>,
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
    /// The colour branch's second stage (MoveNet again on the upper-body zoom) also runs when
    /// the branches are fused; alone, the colour branch always runs it (with
    /// [`DetectOptions::second_stage`]). On by default. Off, the three views took 90–99 ms
    /// instead of about 100 ms on a 2-core machine (before the depth networks had two sessions
    /// each, [`super::twin`]), the 2D PCK over five scenarios stayed the same (`autocbct eval
    /// keypoints2d --colour-zoom-fused false`) and the clinical suite repeated its figures; but
    /// in one lab run of 90 (seed 1806: the C-arm at the head, the table moved), the head top
    /// landed 15 cm from the truth instead of 4 cm: where depth cannot see the head, the colour
    /// zoom is what places it.
    pub colour_zoom_fused: bool,
    /// Runs of the depth zoom network on its upper-body crop, shifted as
    /// [`DetectOptions::depth_shifts`] are. Two: one gave the same 2D PCK over five scenarios
    /// (`autocbct eval keypoints2d --zoom-shifts 1`), but on the clinical suite (both with the
    /// colour zoom off when fused) the radial artery landed 1.14 cm from the truth against
    /// 1.06 cm, and the fitted mesh 1.10 against 1.08 cm, for one network run less per view.
    pub zoom_shifts: usize,
    /// The depth branch also runs on the mirror image of each crop, with left and right
    /// swapped back, and the runs are merged as the shifted ones are. Off by default: measured
    /// on the first stage alone, one run and its mirror gave 95.7 % PCK@0.1 in clutter against
    /// 94.5 % for two shifted runs, but 91.3 % under drapes against 91.6 %, at the same cost
    /// (`autocbct eval keypoints2d --depth-flip true`).
    pub depth_flip: bool,
    /// The depth branch's second stage also refines the forearms and the head on their own
    /// tight crops (when the part network is loaded).
    pub part_crops: bool,
    /// Runs of the part network per part crop, shifted as [`DetectOptions::depth_shifts`] are
    /// (its crops are fine enough that one run loses little to the heatmap's grid).
    pub part_shifts: usize,
    /// A part crop's point replaces the one so far when its score is at least this share of
    /// it.
    pub part_score_ratio: f64,
    /// A part crop's point replaces the one so far only within this share of the crop's side
    /// of it: the part crop corrects, it does not relocate.
    pub part_gate: f64,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            branches: Branches::Fused,
            second_stage: true,
            refine_score_ratio: 0.8,
            depth_shifts: 2,
            colour_zoom_fused: true,
            zoom_shifts: 2,
            depth_flip: false,
            part_crops: true,
            part_shifts: 1,
            part_score_ratio: 0.8,
            part_gate: 0.25,
        }
    }
}

/// A detector per view.
pub struct MultiViewDetector {
    detectors: Vec<Box<dyn Detector>>,
    depth: Vec<Box<dyn Detector>>,
    depth_zoom: Vec<Box<dyn Detector>>,
    depth_parts: Vec<Box<dyn Detector>>,
    fusion: Option<Fusion>,
    /// Whether the depth networks get two sessions per view ([`super::twin`]).
    twin: bool,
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
        Ok(Self::new(sessions(backend, sidecar, views, false)?))
    }

    /// From ready detectors, one per view.
    pub fn new(detectors: Vec<Box<dyn Detector>>) -> Self {
        Self {
            detectors,
            depth: Vec::new(),
            depth_zoom: Vec::new(),
            depth_parts: Vec::new(),
            fusion: None,
            twin: true,
            options: DetectOptions::default(),
        }
    }

    /// Adds the depth branch (a pair of sessions per view, see [`super::twin`]) and, to fuse it
    /// with the colour branch, the fusion's parameters (without them, [`Branches::Fused`] runs
    /// the colour branch alone).
    pub fn with_depth(
        mut self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
        fusion: Option<Fusion>,
    ) -> Result<Self, DetectError> {
        self.depth = self.depth_sessions(backend, sidecar)?;
        self.fusion = fusion;
        Ok(self)
    }

    /// Adds the depth branch's second stage: a depth network for the upper-body zoom (a pair
    /// of sessions per view). It runs only with the depth branch.
    pub fn with_depth_zoom(
        mut self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
    ) -> Result<Self, DetectError> {
        self.depth_zoom = self.depth_sessions(backend, sidecar)?;
        Ok(self)
    }

    /// Adds the shipped depth zoom when it ships (unchanged when its model is absent).
    pub fn with_shipped_depth_zoom(
        self,
        backend: &dyn InferenceBackend,
    ) -> Result<Self, DetectError> {
        let sidecar = super::onnx::default_depth_zoom_sidecar();
        self.with_if_shipped(&sidecar, |d| d.with_depth_zoom(backend, &sidecar))
    }

    /// Adds the depth branch's part network, for the tight crops of the forearms and the head
    /// (a pair of sessions per view). It runs only with the depth branch.
    pub fn with_depth_parts(
        mut self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
    ) -> Result<Self, DetectError> {
        self.depth_parts = self.depth_sessions(backend, sidecar)?;
        Ok(self)
    }

    /// Adds the shipped part network when it ships (unchanged when its model is absent).
    pub fn with_shipped_depth_parts(
        self,
        backend: &dyn InferenceBackend,
    ) -> Result<Self, DetectError> {
        let sidecar = super::onnx::default_depth_parts_sidecar();
        self.with_if_shipped(&sidecar, |d| d.with_depth_parts(backend, &sidecar))
    }

    /// `add` applied when the shipped `sidecar` exists; unchanged otherwise.
    fn with_if_shipped(
        self,
        sidecar: &Path,
        add: impl FnOnce(Self) -> Result<Self, DetectError>,
    ) -> Result<Self, DetectError> {
        if sidecar.is_file() {
            add(self)
        } else {
            Ok(self)
        }
    }

    /// Loads the shipped colour and depth models, the depth zoom and part networks and the
    /// fusion (colour alone when the depth model or the fusion file is absent; no depth second
    /// stage when its models are).
    pub fn load_default(backend: &dyn InferenceBackend, views: usize) -> Result<Self, DetectError> {
        Self::load_default_with(backend, views, true)
    }

    /// [`Self::load_default`] with one session per depth network and view instead of two: the
    /// set-up the benchmark compares the shipped one with. The keypoints are the same.
    pub fn load_default_single_sessions(
        backend: &dyn InferenceBackend,
        views: usize,
    ) -> Result<Self, DetectError> {
        Self::load_default_with(backend, views, false)
    }

    fn load_default_with(
        backend: &dyn InferenceBackend,
        views: usize,
        twin: bool,
    ) -> Result<Self, DetectError> {
        let mut rgb = Self::load(backend, &super::onnx::default_rgb_sidecar(), views)?;
        rgb.twin = twin;
        let depth = super::onnx::default_depth_sidecar();
        let fusion = super::fusion::default_path();
        if depth.is_file() && fusion.is_file() {
            rgb.with_depth(backend, &depth, Some(Fusion::read(&fusion)?))?
                .with_shipped_depth_zoom(backend)?
                .with_shipped_depth_parts(backend)
        } else {
            Ok(rgb)
        }
    }

    /// A depth network's sessions, one detector per view: a pair each unless turned off.
    fn depth_sessions(
        &self,
        backend: &dyn InferenceBackend,
        sidecar: &Path,
    ) -> Result<Vec<Box<dyn Detector>>, DetectError> {
        sessions(backend, sidecar, self.detectors.len(), self.twin)
    }

    /// True when the depth branch has its second stage.
    pub fn has_depth_zoom(&self) -> bool {
        !self.depth_zoom.is_empty()
    }

    /// True when the depth branch has its part network.
    pub fn has_depth_parts(&self) -> bool {
        !self.depth_parts.is_empty()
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
        let views = self.detectors.len();
        let depth = per_view(&mut self.depth, views);
        let zoom = per_view(&mut self.depth_zoom, views);
        let parts = per_view(&mut self.depth_parts, views);
        self.detectors
            .par_iter_mut()
            .zip(depth)
            .zip(zoom)
            .zip(parts)
            .zip(jobs)
            .map(|((((det, depth), zoom), parts), (view, cam))| {
                let depth = DepthNets {
                    first: depth.map(|d| d.as_mut()),
                    zoom: zoom.map(|d| d.as_mut()),
                    parts: parts.map(|d| d.as_mut()),
                };
                detect_view(det.as_mut(), depth, fusion, view, cam, region, options)
            })
            .collect()
    }
}

/// One optional session per view: those loaded, then `None` up to `views`.
fn per_view(
    sessions: &mut [Box<dyn Detector>],
    views: usize,
) -> Vec<Option<&mut Box<dyn Detector>>> {
    let mut out: Vec<_> = sessions.iter_mut().map(Some).collect();
    out.resize_with(views, || None);
    out
}

/// `views` detectors of the model a sidecar describes. With `twin`, each is a [`TwinDetector`]
/// of two sessions when the network takes a batch (so a view's crops can be split across the
/// cores); otherwise, and for a network whose batch is fixed, a single session.
fn sessions(
    backend: &dyn InferenceBackend,
    sidecar: &Path,
    views: usize,
    twin: bool,
) -> Result<Vec<Box<dyn Detector>>, DetectError> {
    let model = VerifiedModel::read(sidecar)?;
    (0..views)
        .map(|_| {
            let first = model.session(backend)?;
            if !twin || first.max_batch() < 2 {
                return Ok(Box::new(first) as Box<dyn Detector>);
            }
            let second = model.session(backend)?;
            Ok(Box::new(TwinDetector::new(Box::new(first), Box::new(second))) as Box<dyn Detector>)
        })
        .collect()
}
