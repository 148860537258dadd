//! The patient tracker: one frameset in, the patient out. 2D keypoints in every view, the
//! two-stage weighted triangulation, the temporal consolidation, the body regression with its
//! refinement, and the ROI targets, with the time each stage took.
//!
//! The console's perception worker and `autocbct track` both run it, so the headless numbers
//! are the console's numbers.

pub mod contest;
pub mod crown;
pub mod depth_samples;
pub mod forearm;
pub mod line_of_sight;
pub mod output;
pub mod position;

use std::sync::Arc;
use std::time::Instant;

use glam::DVec3;
use nalgebra::Point2;

use crate::body::RoiId;
use crate::body::estimate::{BodyEstimate, BodyEstimator};
use crate::body::fit::KeypointObs;
use crate::body::joints::smpl_index;
use crate::body::model::BodyParams;
use crate::body::subset::VertexSubset;
use crate::detect::{DetectError, MultiViewDetector, PatientRegion, ViewDetections};
use crate::geometry::camera::Camera;
use crate::sensors::FrameSet;
use crate::temporal::{Consolidator, Scored, TemporalOptions};
use crate::track::crown::{Crown, CrownOptions};
use crate::track::forearm::{Forearm, ForearmOptions};
use crate::track::line_of_sight::{LineOfSightOptions, triangulate_in_sight};
use crate::triangulate::two_stage::{Observation, Triangulated, Triangulator, TriangulatorOptions};

/// Below this confidence a 2D detection is not used.
pub const MIN_RHO: f64 = 0.15;
/// Below this visibility a 2D detection is not used.
pub const MIN_VISIBILITY: f64 = 0.25;

/// Wall time of each stage, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// 2D keypoints, all views.
    pub detect_ms: f64,
    /// Triangulation of the 15 joints.
    pub triangulate_ms: f64,
    /// Temporal consolidation.
    pub temporal_ms: f64,
    /// Body regression, refinement and targets.
    pub body_ms: f64,
    /// The targets refined on depth (head top, radial arteries).
    pub depth_refine_ms: f64,
}

/// How one camera's detections fared in one frameset's triangulation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraUse {
    /// Joints it detected that at least one other camera detected too.
    pub offered: u32,
    /// Of those, the joints triangulated without it (its detection disagreed) or refused.
    pub left_out: u32,
    /// Joints it detected but could not see: its depth showed something in front of the
    /// triangulated joint ([`line_of_sight`]). Not counted in `offered`.
    pub hidden: u32,
}

impl CameraUse {
    /// Adds another frameset's (or window's) counts, saturating.
    pub fn add(&mut self, other: &CameraUse) {
        self.offered = self.offered.saturating_add(other.offered);
        self.left_out = self.left_out.saturating_add(other.left_out);
        self.hidden = self.hidden.saturating_add(other.hidden);
    }

    /// The share of its detected joints hidden from its view, 0–1 (0 with no detections).
    pub fn hidden_share(&self) -> f64 {
        let all = u64::from(self.offered) + u64::from(self.hidden);
        if all == 0 {
            0.0
        } else {
            f64::from(self.hidden) / all as f64
        }
    }
}

/// One tracked frameset.
#[derive(Clone, Debug)]
pub struct TrackFrame {
    /// The frameset's index.
    pub index: u64,
    /// Its time, nanoseconds.
    pub stamp_ns: u64,
    /// The 2D detections per view.
    pub views: Vec<ViewDetections>,
    /// The triangulated joints before consolidation.
    pub raw: Vec<Option<Triangulated>>,
    /// The consolidated joints.
    pub joints: Vec<Option<Scored>>,
    /// Per joint: how far from where the model holds it the cameras keep seeing it, metres,
    /// when they have for a while ([`contest`]); the targets it places are widened by as much.
    pub contested_m: Vec<Option<f64>>,
    /// Per camera (in [`Tracker::cameras`]'s order): how its detections fared in this
    /// frameset's triangulation. A camera left out again and again has moved or sees badly.
    pub camera_use: Vec<CameraUse>,
    /// Per camera (in [`Tracker::cameras`]'s order) and joint: whether the line-of-sight check
    /// left that view out of the joint, its depth showing something in front of the joint.
    pub hidden: Vec<[bool; 15]>,
    /// The body and its targets, or why there is none.
    pub body: Result<BodyEstimate, String>,
    /// The head top's refinement on depth, when it succeeded (already applied to the target).
    pub crown: Option<Crown>,
    /// The radial arteries' refinements on depth (right, left), when they succeeded (already
    /// applied to the targets).
    pub forearms: [Option<Forearm>; 2],
    /// Stage times.
    pub times: StageTimes,
}

/// The tracker's settings.
#[derive(Clone, Debug)]
pub struct TrackerOptions {
    /// Triangulation.
    pub triangulation: TriangulatorOptions,
    /// Temporal consolidation.
    pub temporal: TemporalOptions,
    /// Consolidate over time (off: each frameset's own triangulation, for the ablation).
    pub consolidate: bool,
    /// Use the detectors' ρ and v (off: every detection counts fully, for the ablation).
    pub auxiliary_scores: bool,
    /// Move the head top onto the crown seen in depth (`None`, the default: the fitted body's
    /// head top). Off by default since the depth second stage: on the lab suite the fitted
    /// body's head top was 0.89 cm off, and the crown moved it to 1.04 cm (crown within 2 cm)
    /// or 1.24 cm (within 5 cm). `autocbct track --head-on-crown` turns it on.
    pub crown: Option<CrownOptions>,
    /// Refine the radial arteries sideways onto the forearm seen in depth (off: the mesh's, for
    /// the ablation).
    pub forearm: Option<ForearmOptions>,
    /// Joints are triangulated only inside the patient region grown by this much, metres
    /// (`None`: anywhere).
    pub joint_bounds_slack_m: Option<f64>,
    /// Triangulate a joint again without the views whose depth shows something in front of it
    /// (`None`: no check).
    pub line_of_sight: Option<LineOfSightOptions>,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self {
            triangulation: TriangulatorOptions::default(),
            temporal: TemporalOptions::default(),
            consolidate: true,
            auxiliary_scores: true,
            crown: None,
            forearm: Some(ForearmOptions::default()),
            joint_bounds_slack_m: Some(0.15),
            line_of_sight: Some(LineOfSightOptions::default()),
        }
    }
}

/// Consolidates a frameset's joints in the table top's frame and hands them back in the room
/// frame. The patient lies on the table: when the table moves (the planner moves it to bring a
/// target into reach), the joints move with it, and in the table's frame their history stays
/// where it was. Consolidated in the room, the same move would look like a jump of every joint,
/// held off as noise until the drift test confirmed it a window later, the patient model left
/// behind where the table was.
fn consolidate_on_table(
    consolidator: &mut Consolidator,
    room: &[Option<Scored>],
    region: &PatientRegion,
) -> Vec<Option<Scored>> {
    let room_from_table = region.room_from_surface;
    let on_table: Vec<Option<Scored>> = room
        .iter()
        .map(|j| {
            j.map(|s| Scored {
                point: room_from_table.inverse_transform_point(&s.point),
                ..s
            })
        })
        .collect();
    consolidator
        .push(&on_table)
        .into_iter()
        .map(|j| {
            j.map(|s| Scored {
                point: room_from_table * s.point,
                ..s
            })
        })
        .collect()
}

/// The patient tracker.
pub struct Tracker {
    detector: MultiViewDetector,
    cameras: Vec<Camera>,
    triangulator: Triangulator,
    consolidator: Consolidator,
    temporal: TemporalOptions,
    estimator: BodyEstimator,
    options: TrackerOptions,
    /// The model's forearm vertices and its elbow and wrist joints (right, left), for the
    /// radial arteries' refinement.
    arm_vertices: [(Vec<u32>, [usize; 2]); 2],
    /// Both forearms' vertices, posed per frame (not the whole mesh).
    arms: VertexSubset,
}

/// One forearm of the fitted mesh, room frame.
struct PosedArm {
    vertices_room: Vec<DVec3>,
    elbow_wrist_room: [DVec3; 2],
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("detector", &self.detector)
            .field("cameras", &self.cameras.len())
            .finish()
    }
}

impl Tracker {
    /// A tracker for calibrated cameras.
    pub fn new(
        detector: MultiViewDetector,
        cameras: Vec<Camera>,
        estimator: BodyEstimator,
        options: TrackerOptions,
    ) -> Self {
        let model = &estimator.body().model;
        let arm_vertices =
            [["right_elbow", "right_wrist"], ["left_elbow", "left_wrist"]].map(|names| {
                let joints = names.map(|n| smpl_index(n).unwrap_or(0));
                let vertices: Vec<u32> = (0..model.surface_vertex_count())
                    .filter(|i| joints.contains(&model.dominant_joint(*i)))
                    .filter_map(|i| u32::try_from(i).ok())
                    .collect();
                (vertices, joints)
            });
        let arms = VertexSubset::new(
            model,
            arm_vertices.iter().flat_map(|(v, _)| v.iter().copied()),
        );
        Self {
            arm_vertices,
            arms,
            triangulator: Triangulator::new(cameras.clone(), options.triangulation.clone()),
            consolidator: Consolidator::new(15, options.temporal.clone()),
            temporal: options.temporal.clone(),
            options,
            detector,
            cameras,
            estimator,
        }
    }

    /// The cameras, in triangulation order.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// Per camera: its name, how often it was left out, and how often it could have been used.
    pub fn exclusion_rates(&self) -> Vec<(String, f64, u64)> {
        self.triangulator.exclusion_rates()
    }

    /// The running estimate of the detections' noise per axis, pixels
    /// ([`Triangulator::noise_px`]).
    pub fn noise_px(&self) -> Option<f64> {
        self.triangulator.noise_px()
    }

    /// The detector, to change its options.
    pub fn detector_mut(&mut self) -> &mut MultiViewDetector {
        &mut self.detector
    }

    /// New cameras (another room or a new calibration); forgets the history and the exclusion
    /// statistics.
    pub fn set_cameras(&mut self, cameras: Vec<Camera>) {
        self.triangulator = Triangulator::new(cameras.clone(), self.options.triangulation.clone());
        self.cameras = cameras;
        self.reset();
    }

    /// Changes the settings (the ablation); forgets the history.
    pub fn set_options(&mut self, options: TrackerOptions) {
        self.temporal = options.temporal.clone();
        self.options = options;
        let cams = self.cameras.clone();
        self.set_cameras(cams);
    }

    /// Forgets the temporal history and the previous body (a new patient or a new session).
    pub fn reset(&mut self) {
        self.consolidator = Consolidator::new(15, self.temporal.clone());
        self.estimator.reset();
    }

    /// Detects in every view with this region and these options, and nothing else: no history
    /// is touched and the detector's own options stay (the position check,
    /// [`position::PositionCheck::run`]).
    pub fn detect_only(
        &mut self,
        fs: &FrameSet,
        region: &PatientRegion,
        options: crate::detect::multiview::DetectOptions,
    ) -> Result<Vec<ViewDetections>, DetectError> {
        let own = std::mem::replace(&mut self.detector.options, options);
        let out = self.detector.detect(fs, &self.cameras, region);
        self.detector.options = own;
        out
    }

    /// Tracks one frameset.
    pub fn step(
        &mut self,
        fs: &FrameSet,
        region: &PatientRegion,
    ) -> Result<TrackFrame, DetectError> {
        let t0 = Instant::now();
        let views = self.detector.detect(fs, &self.cameras, region)?;
        let t1 = Instant::now();
        self.triangulator.set_bounds(
            self.options
                .joint_bounds_slack_m
                .map(|s| region.joint_bounds(s)),
        );
        let before = self.triangulator.exclusion_counts();
        let (raw, hidden) = self.triangulate(&views, fs);
        let camera_use = self
            .triangulator
            .exclusion_counts()
            .iter()
            .zip(&before)
            .zip(&hidden)
            .map(
                |(((seen, excluded), (seen0, excluded0)), hidden)| CameraUse {
                    offered: u32::try_from(seen - seen0).unwrap_or(u32::MAX),
                    left_out: u32::try_from(excluded - excluded0).unwrap_or(u32::MAX),
                    hidden: hidden.iter().map(|h| u32::from(*h)).sum(),
                },
            )
            .collect();
        let t2 = Instant::now();
        let candidates: Vec<Option<Scored>> = raw
            .iter()
            .map(|r| {
                r.as_ref().map(|t| Scored {
                    point: t.point,
                    scores: t.scores(),
                })
            })
            .collect();
        let (joints, contested_m) = if self.options.consolidate {
            let joints = consolidate_on_table(&mut self.consolidator, &candidates, region);
            (joints, self.consolidator.contested_m())
        } else {
            (candidates, vec![None; 15])
        };
        let t3 = Instant::now();
        let mut body = self.body(&joints);
        let t4 = Instant::now();
        let crown = match (&mut body, &self.options.crown) {
            (Ok(est), Some(opt)) => self.refine_head_top(est, fs, region, opt),
            _ => None,
        };
        let arms = match &body {
            Ok(est) if self.options.forearm.is_some() => Some(self.pose_arms(&est.fit.params)),
            _ => None,
        };
        let forearms = match (&mut body, &self.options.forearm, &arms) {
            (Ok(est), Some(opt), Some(arms)) => {
                [0, 1].map(|side| self.refine_forearm(est, fs, region, opt, side, &arms[side]))
            }
            _ => [None, None],
        };
        if let Ok(est) = &mut body {
            contest::widen_targets(&mut est.targets, &contested_m, |id| match id {
                RoiId::HeadTop => crown.is_some(),
                RoiId::RadialArteryRight => forearms[0].is_some(),
                RoiId::RadialArteryLeft => forearms[1].is_some(),
                _ => false,
            });
        }
        let t5 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(TrackFrame {
            index: fs.index,
            stamp_ns: fs.stamp_ns,
            views,
            raw,
            joints,
            contested_m,
            camera_use,
            hidden,
            body,
            crown,
            forearms,
            times: StageTimes {
                detect_ms: ms(t0, t1),
                triangulate_ms: ms(t1, t2),
                temporal_ms: ms(t2, t3),
                body_ms: ms(t3, t4),
                depth_refine_ms: ms(t4, t5),
            },
        })
    }

    /// Triangulates the 15 joints from the views' detections (views matched to cameras by name),
    /// then again without the views that the frameset's depth shows could not see the joint.
    /// Returns the joints and, per camera and joint, whether it was hidden from that view.
    pub fn triangulate(
        &mut self,
        views: &[ViewDetections],
        fs: &FrameSet,
    ) -> (Vec<Option<Triangulated>>, Vec<[bool; 15]>) {
        let mut hidden = vec![[false; 15]; self.cameras.len()];
        let aux = self.options.auxiliary_scores;
        let order: Vec<Option<&ViewDetections>> = self
            .cameras
            .iter()
            .map(|c| views.iter().find(|v| v.camera == c.name))
            .collect();
        let depths: Vec<Option<&crate::sensors::DepthImage>> = self
            .cameras
            .iter()
            .map(|c| {
                fs.views
                    .iter()
                    .find(|v| v.camera == c.name)
                    .map(|v| &*v.depth)
            })
            .collect();
        let joints = (0..15)
            .map(|j| {
                let obs: Vec<Option<Observation>> = order
                    .iter()
                    .zip(&self.cameras)
                    .map(|(v, cam)| {
                        let k = (*v)?.joints.get(j)?;
                        let found = k.rho > 0.0 && k.uv_px.iter().all(|x| x.is_finite());
                        // The detector reads the raw image; the triangulator works in the
                        // undistorted one.
                        let uv = || {
                            let raw = Point2::new(k.uv_px[0], k.uv_px[1]);
                            cam.intrinsics.undistort_px(&raw)
                        };
                        if !aux {
                            return found.then(|| Observation {
                                uv: uv(),
                                confidence: 1.0,
                                visibility: 1.0,
                            });
                        }
                        let ok = found && k.rho >= MIN_RHO && k.visibility >= MIN_VISIBILITY;
                        ok.then(|| Observation {
                            uv: uv(),
                            confidence: k.rho,
                            visibility: k.visibility,
                        })
                    })
                    .collect();
                let joint = triangulate_in_sight(
                    &mut self.triangulator,
                    &obs,
                    &depths,
                    self.options.line_of_sight.as_ref(),
                );
                for &c in &joint.hidden_from {
                    hidden[c][j] = true;
                }
                joint.point
            })
            .collect();
        (joints, hidden)
    }

    /// Moves the estimate's head top onto the crown seen in depth, when it is seen.
    fn refine_head_top(
        &self,
        est: &mut BodyEstimate,
        fs: &FrameSet,
        region: &PatientRegion,
        opt: &CrownOptions,
    ) -> Option<Crown> {
        let target = est
            .targets
            .iter_mut()
            .find(|t| t.location.id == RoiId::HeadTop)?;
        let crown = crown::refine_head_top(
            &fs.views,
            &self.cameras,
            region,
            target.location.position,
            opt,
        )?;
        target.location.position = crown.position_room;
        Some(crown)
    }

    /// Each forearm's vertices and its elbow and wrist (right, left), posed for `params`.
    fn pose_arms(&mut self, params: &BodyParams) -> [PosedArm; 2] {
        let body = Arc::clone(self.estimator.body());
        let posed = self.arms.pose(&body.model, params);
        self.arm_vertices
            .each_ref()
            .map(|(vertices, joints)| PosedArm {
                vertices_room: vertices.iter().filter_map(|v| posed.vertex(*v)).collect(),
                elbow_wrist_room: joints.map(|j| posed.joint(j).unwrap_or(DVec3::NAN)),
            })
    }

    /// Moves a radial artery target sideways onto the forearm seen in depth (`side` 0:
    /// right, 1: left), when it is seen clearly.
    fn refine_forearm(
        &self,
        est: &mut BodyEstimate,
        fs: &FrameSet,
        region: &PatientRegion,
        opt: &ForearmOptions,
        side: usize,
        arm: &PosedArm,
    ) -> Option<Forearm> {
        let id = [RoiId::RadialArteryRight, RoiId::RadialArteryLeft][side];
        let target = est.targets.iter_mut().find(|t| t.location.id == id)?;
        let found = forearm::refine_radial_artery(
            &fs.views,
            &self.cameras,
            region,
            &arm.vertices_room,
            arm.elbow_wrist_room,
            target.location.position,
            opt,
        )?;
        target.location.position = found.position_room;
        Some(found)
    }

    fn body(&mut self, joints: &[Option<Scored>]) -> Result<BodyEstimate, String> {
        let focal = self.cameras.iter().map(|c| c.intrinsics.fx).sum::<f64>()
            / self.cameras.len().max(1) as f64;
        let mut obs = [None; 15];
        for (o, j) in obs.iter_mut().zip(joints) {
            if let Some(s) = j {
                let p = DVec3::new(s.point.x, s.point.y, s.point.z);
                let range = self
                    .cameras
                    .iter()
                    .map(|c| (c.room_from_cam.translation.vector - s.point.coords).norm())
                    .sum::<f64>()
                    / self.cameras.len().max(1) as f64;
                *o = Some(KeypointObs::from_scores(p, s.scores, range, focal));
            }
        }
        self.estimator.estimate(&obs).map_err(|e| e.to_string())
    }
}
