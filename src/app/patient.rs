//! The patient model inside the console: the perception worker's tracker (2D keypoints,
//! triangulation, temporal consolidation, body, targets) and what the UI shows of it — the mesh
//! and skeleton in the 3D view, the detections and reprojections on the camera tiles.

use std::sync::Arc;

use crate::body::estimate::{BodyEstimator, Target};
use crate::body::regressor::{self, BodyRegressor};
use crate::body::{Body, PosedBody, RoiId};
use crate::carm::system::{Suite, SuiteState};
use crate::detect::{MultiViewDetector, PatientRegion, ViewDetections};
use crate::geometry::camera::Camera;
use crate::ml::ort_backend::OrtBackend;
use crate::render3d::scene::LineVertex;
use crate::render3d::{Geometry, Scene};
use crate::sensors::FrameSet;
use crate::track::position::PositionCheck;
use crate::track::{CameraUse, StageTimes, Tracker, TrackerOptions};

use super::camera_use::UseWindow;
use super::tiles::Overlay;

/// The layer of the live patient mesh.
pub const MESH_LAYER: &str = "30-patient";
/// The layer of the skeleton.
pub const SKELETON_LAYER: &str = "32-patient-skeleton";

/// A 3D joint projected into a view (pixel) with its distance to that view's detection.
pub type Reprojected = ([f64; 2], Option<f64>);

/// What one tracked frameset gives the UI.
#[derive(Clone, Debug)]
pub struct PatientSnapshot {
    /// The 2D detections per view.
    pub views: Vec<ViewDetections>,
    /// Per view, the consolidated 3D joints projected into it, with their reprojection error
    /// against that view's detection (pixels; `None` when the view did not detect the joint).
    pub reprojected: Vec<Vec<Option<Reprojected>>>,
    /// Per view, per joint: hidden from that view (its depth shows something in front of the
    /// joint), so the triangulation did not use its detection.
    pub hidden: Vec<[bool; 15]>,
    /// The consolidated 3D joints.
    pub joints: Vec<Option<[f64; 3]>>,
    /// Per joint: how far from where the model holds it the cameras keep seeing it, metres
    /// ([`crate::track::contest`]); its targets' radii are widened by as much.
    pub contested_m: Vec<Option<f64>>,
    /// The fitted body, when there is one.
    pub posed: Option<Arc<PosedBody>>,
    /// Its mesh, ready to draw (semi-transparent skin).
    pub mesh: Option<Geometry>,
    /// Its targets.
    pub targets: Vec<Target>,
    /// Why there is no body.
    pub body_error: Option<String>,
    /// The head top's refinement on depth, when it succeeded.
    pub crown: Option<crate::track::crown::Crown>,
    /// The radial arteries' refinements on depth (right, left), when they succeeded.
    pub forearms: [Option<crate::track::forearm::Forearm>; 2],
    /// Per camera (name): how often its detections were left out of the triangulation over the
    /// last [`super::camera_use::WINDOW_FRAMESETS`] framesets.
    pub camera_use: Vec<(String, CameraUse)>,
    /// Stage times (the position check's second look, when it ran, counted in the keypoints'
    /// time).
    pub times: StageTimes,
    /// The patient position set and its check against the cameras
    /// ([`crate::track::position`]).
    pub position: PositionCheck,
    /// The detections' noise per axis, pixels, as the triangulation estimates it.
    pub noise_px: Option<f64>,
}

impl PatientSnapshot {
    /// A target by id.
    pub fn target(&self, id: RoiId) -> Option<&Target> {
        self.targets.iter().find(|t| t.location.id == id)
    }
}

/// The tracker and what it needs, owned by the perception worker.
pub struct PatientTracking {
    tracker: Tracker,
    suite: Arc<Suite>,
    body: Arc<Body>,
    position: PositionCheck,
    /// The joints the previous frameset was tracked at (the position is checked only while
    /// they stay).
    last_state: Option<SuiteState>,
    camera_use: UseWindow,
}

impl PatientTracking {
    /// Loads the networks (ONNX Runtime, the shipped keypoint model and body regressor).
    pub fn open(cameras: Vec<Camera>, suite: Arc<Suite>, head_first: bool) -> Result<Self, String> {
        let rt = crate::ml::runtime::runtime(&|_| {}).map_err(|e| e.to_string())?;
        let backend = OrtBackend::new(rt, 1);
        let detector =
            MultiViewDetector::load_default(&backend, cameras.len()).map_err(|e| e.to_string())?;
        let body = Body::shared_default().map_err(|e| e.to_string())?;
        let regressor =
            BodyRegressor::load(&backend, &regressor::default_path()).map_err(|e| e.to_string())?;
        let estimator = BodyEstimator::new(body.clone(), regressor);
        Ok(Self {
            tracker: Tracker::new(detector, cameras, estimator, TrackerOptions::default()),
            suite,
            body,
            position: PositionCheck::new(head_first),
            last_state: None,
            camera_use: UseWindow::default(),
        })
    }

    /// A new calibration: the tracker triangulates with these cameras from now on, its temporal
    /// history forgotten. The cameras' use over the last framesets is kept: which views the
    /// triangulation left out then still says how each camera saw the patient (a camera left
    /// out as moved was not offered, so it has no part in it).
    pub fn set_cameras(&mut self, cameras: Vec<Camera>) {
        self.tracker.set_cameras(cameras);
    }

    /// Sets the patient position: head toward the table's head end, or feet first. A change
    /// starts the tracking and the position's check afresh (the joints' history lies the other
    /// way round); the same position again changes nothing.
    pub fn set_head_first(&mut self, head_first: bool) {
        if self.position.head_first != head_first {
            self.position = PositionCheck::new(head_first);
            self.tracker.reset();
        }
    }

    /// The operator keeps the position set against the cameras' check.
    pub fn keep_position(&mut self) {
        self.position.keep();
    }

    /// The body model.
    pub fn body(&self) -> &Arc<Body> {
        &self.body
    }

    /// Tracks a frameset with the table where `state` puts it.
    pub fn step(&mut self, fs: &FrameSet, state: &SuiteState) -> Result<PatientSnapshot, String> {
        let region = PatientRegion::for_suite(&self.suite, state, self.position.head_first)
            .ok_or("the table model has no patient surface")?;
        let mut f = self.tracker.step(fs, &region).map_err(|e| e.to_string())?;
        let t = std::time::Instant::now();
        // Not while the C-arm or the table moves: the move watch wants its framesets soon, and
        // the check is made on the first still one. A check that fails (the detector's error)
        // is not a failed frameset: it is made again on the next one.
        if self.last_state.as_ref().is_some_and(|s| s != state) {
            self.position.skip();
        } else if let Err(e) = self.position.run(&mut self.tracker, fs, &region) {
            log::warn!("the patient position's check failed: {e}");
        }
        self.last_state = Some(state.clone());
        f.times.detect_ms += t.elapsed().as_secs_f64() * 1e3;
        self.camera_use.push(&f.camera_use);
        let camera_use = self
            .tracker
            .cameras()
            .iter()
            .map(|c| c.name.clone())
            .zip(self.camera_use.totals())
            .collect();
        let joints: Vec<Option<[f64; 3]>> = f
            .joints
            .iter()
            .map(|j| j.map(|s| [s.point.x, s.point.y, s.point.z]))
            .collect();
        let reprojected = f
            .views
            .iter()
            .map(|v| {
                let Some(cam) = self.tracker.cameras().iter().find(|c| c.name == v.camera) else {
                    return vec![None; 15];
                };
                joints
                    .iter()
                    .zip(&v.joints)
                    .map(|(j, d)| {
                        let p = j.and_then(|p| cam.project(&nalgebra::Point3::from(p)))?.0;
                        let err = (d.rho > 0.0 && d.uv_px[0].is_finite())
                            .then(|| (p.x - d.uv_px[0]).hypot(p.y - d.uv_px[1]));
                        Some(([p.x, p.y], err))
                    })
                    .collect()
            })
            .collect();
        let hidden = f
            .views
            .iter()
            .map(|v| {
                self.tracker
                    .cameras()
                    .iter()
                    .position(|c| c.name == v.camera)
                    .and_then(|i| f.hidden.get(i).copied())
                    .unwrap_or([false; 15])
            })
            .collect();
        let (posed, targets, body_error) = match &f.body {
            Ok(b) => {
                let mut posed = PosedBody::for_model(&self.body.model);
                self.body.model.forward(&b.fit.params, &mut posed);
                (Some(Arc::new(posed)), b.targets.clone(), None)
            }
            Err(e) => (None, Vec::new(), Some(e.clone())),
        };
        let mesh = posed
            .as_ref()
            .map(|p| super::body_panel::body_geometry(&self.body, p, [235, 190, 160, 150]));
        Ok(PatientSnapshot {
            noise_px: self.tracker.noise_px(),
            views: f.views,
            reprojected,
            hidden,
            joints,
            contested_m: f.contested_m,
            posed,
            mesh,
            targets,
            body_error,
            crown: f.crown,
            forearms: f.forearms,
            camera_use,
            times: f.times,
            position: self.position.clone(),
        })
    }
}

/// The tiles' overlays: the second stage's zoom crops (amber: depth, violet: colour) and the
/// depth branch's part crops of the forearms and the head (pale yellow), blue
/// detections shaded by ρ (ringed in white where the zoom refined them; hollow grey where the
/// joint was hidden from the view, so not used), green reprojections shaded by their error
/// (bright green = on the detection, dark = 15 px or more off).
pub fn overlays(p: &PatientSnapshot, cameras: &[String]) -> Vec<Vec<Overlay>> {
    cameras
        .iter()
        .map(|name| {
            let mut out = Vec::new();
            let Some(i) = p.views.iter().position(|v| &v.camera == name) else {
                return out;
            };
            let v = &p.views[i];
            let part = egui::Color32::from_rgb(250, 225, 120);
            let zooms = [
                (v.depth_zoom, egui::Color32::from_rgb(240, 170, 40)),
                (v.zoom, egui::Color32::from_rgb(170, 110, 240)),
            ]
            .into_iter()
            .filter_map(|(z, color)| z.map(|z| (z, color)))
            .chain(v.depth_parts.iter().map(|z| (*z, part)));
            for (z, color) in zooms {
                let s = f64::from(z.size);
                let corners = [(0.0, 0.0), (s, 0.0), (s, s), (0.0, s)].map(|(x, y)| {
                    let q = z.to_image(glam::DVec2::new(x, y));
                    [q.x as f32, q.y as f32]
                });
                out.push(Overlay::Outline { corners, color });
            }
            let hidden = p.hidden.get(i).copied().unwrap_or([false; 15]);
            for (d, hidden) in v.joints.iter().zip(hidden) {
                if hidden && d.uv_px.iter().all(|x| x.is_finite()) {
                    out.push(Overlay::Ring {
                        uv: [d.uv_px[0] as f32, d.uv_px[1] as f32],
                        color: egui::Color32::from_gray(235),
                        radius: 4.0,
                    });
                } else if d.rho > 0.0 && d.uv_px[0].is_finite() {
                    let a = (80.0 + 175.0 * d.rho.clamp(0.0, 1.0)) as u8;
                    out.push(Overlay::Dot {
                        uv: [d.uv_px[0] as f32, d.uv_px[1] as f32],
                        color: egui::Color32::from_rgba_unmultiplied(40, 110, 255, a),
                        radius: 3.0,
                        ring: d.refined,
                    });
                }
            }
            for (uv, err) in p.reprojected[i].iter().flatten() {
                let q = 1.0 - (err.unwrap_or(15.0) / 15.0).clamp(0.0, 1.0);
                let g = (90.0 + 165.0 * q) as u8;
                out.push(Overlay::Dot {
                    uv: [uv[0] as f32, uv[1] as f32],
                    color: egui::Color32::from_rgb(30, g, 60),
                    radius: 2.0,
                    ring: false,
                });
            }
            out
        })
        .collect()
}

/// Puts the patient mesh and skeleton into the scene (or clears them).
pub fn update_scene(scene: &mut Scene, p: Option<&PatientSnapshot>) {
    let Some(p) = p else {
        scene.remove(MESH_LAYER);
        scene.remove(SKELETON_LAYER);
        return;
    };
    match &p.mesh {
        Some(mesh) => scene.set(MESH_LAYER, mesh.clone()),
        None => scene.remove(MESH_LAYER),
    }
    let mut segs = Vec::new();
    for (a, b) in SKELETON {
        if let (Some(pa), Some(pb)) = (p.joints[a], p.joints[b]) {
            segs.push((
                glam::Vec3::new(pa[0] as f32, pa[1] as f32, pa[2] as f32),
                glam::Vec3::new(pb[0] as f32, pb[1] as f32, pb[2] as f32),
            ));
        }
    }
    scene.set(SKELETON_LAYER, skeleton_geometry(&segs));
}

/// The paper's 15 joints as bones (indices into `PAPER15`).
pub const SKELETON: [(usize, usize); 14] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 4),
    (4, 5),
    (6, 7),
    (7, 8),
    (8, 12),
    (12, 9),
    (9, 10),
    (10, 11),
    (12, 13),
    (12, 14),
    (2, 8),
];

fn skeleton_geometry(segs: &[(glam::Vec3, glam::Vec3)]) -> Geometry {
    let color = [60, 220, 90, 255];
    let v = segs
        .iter()
        .flat_map(|(a, b)| {
            [
                LineVertex {
                    pos: a.to_array(),
                    color,
                },
                LineVertex {
                    pos: b.to_array(),
                    color,
                },
            ]
        })
        .collect();
    Geometry::Lines(Arc::new(v))
}
