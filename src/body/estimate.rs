//! The patient model from triangulated keypoints: the regressor's (θ, β), the refinement, and
//! every target with its 95 % radius. The targets are posed on their own ([`MeshPoints`]:
//! their surface points and the faces around them), not with the whole mesh; whoever shows the
//! mesh poses it from the fit's parameters.
//!
//! Missing keypoints (fewer than two views) are filled for the network from the previous
//! estimate, or from a lying body at rest oriented by what is seen, and left out of the fit. Both
//! hips are required: they anchor the body.

use std::sync::Arc;

use glam::DVec3;

use super::Body;
use super::fit::{Fit, FitOptions, KeypointObs, fit, place, radius95};
use super::joints::{KeypointSet, PAPER15};
use super::kpforward::PointForward;
use super::model::BodyParams;
use super::regressor::BodyRegressor;
use super::roi::{RoiId, RoiLocation};
use super::subset::{MeshPoints, VertexSubset};
use crate::ml::MlError;

/// What can stop an estimate.
#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// A keypoint the body cannot do without was not triangulated.
    #[error("the {0} is not seen by two cameras: the body cannot be placed")]
    Missing(&'static str),
    /// The network failed.
    #[error(transparent)]
    Network(#[from] MlError),
}

/// A target on the fitted body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Where, with its surface normal.
    pub location: RoiLocation,
    /// The 95 % radius of its position, metres.
    pub radius95_m: f64,
}

/// One estimate.
#[derive(Clone, Debug)]
pub struct BodyEstimate {
    /// The network's prediction, placed on the observed hips.
    pub network: BodyParams,
    /// The network's keypoint RMS against the observations, metres.
    pub network_keypoint_rms_m: f64,
    /// The refinement.
    pub fit: Fit,
    /// The targets on the fitted body, in [`RoiId::ALL`] order (those the model has).
    pub targets: Vec<Target>,
    /// How many of the 15 keypoints were observed.
    pub observed: usize,
}

/// Estimates bodies frame after frame.
pub struct BodyEstimator {
    body: Arc<Body>,
    regressor: BodyRegressor,
    keypoints: PointForward,
    /// The targets' surface points (one per target, in `target_ids` order).
    targets: MeshPoints,
    target_ids: Vec<RoiId>,
    /// The refinement's settings.
    pub options: FitOptions,
    /// The vertices of the faces the targets' normals come from.
    target_faces: VertexSubset,
    previous: Option<Vec<DVec3>>,
}

fn index(name: &str) -> usize {
    PAPER15.iter().position(|p| *p == name).unwrap_or(0)
}

impl BodyEstimator {
    /// An estimator for a body model and its regressor.
    pub fn new(body: Arc<Body>, regressor: BodyRegressor) -> Self {
        let keypoints = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let defs = body.rois.defs();
        let rows: Vec<Vec<(u32, f64)>> = defs.iter().map(|d| d.vertices.clone()).collect();
        let targets = MeshPoints::new(&body.model, &rows);
        let target_ids = defs.iter().map(|d| d.id).collect();
        let target_faces = VertexSubset::new(&body.model, body.rois.face_vertices());
        Self {
            body,
            regressor,
            keypoints,
            targets,
            target_ids,
            options: FitOptions::default(),
            target_faces,
            previous: None,
        }
    }

    /// The model.
    pub fn body(&self) -> &Arc<Body> {
        &self.body
    }

    /// Forgets the previous frame (a new patient).
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// Estimates the body from the 15 keypoints (PAPER15 order).
    pub fn estimate(
        &mut self,
        obs: &[Option<KeypointObs>; 15],
    ) -> Result<BodyEstimate, EstimateError> {
        let (lh, rh) = (index("left_hip"), index("right_hip"));
        let (Some(l), Some(r)) = (obs[lh], obs[rh]) else {
            return Err(EstimateError::Missing(if obs[lh].is_none() {
                "left hip"
            } else {
                "right hip"
            }));
        };
        let mid = 0.5 * (l.position + r.position);
        let filled = self.fill(obs, mid);
        let mut centred = [DVec3::ZERO; 15];
        for (c, p) in centred.iter_mut().zip(&filled) {
            *c = *p - mid;
        }
        let pred = self.regressor.predict(&centred)?;
        let mut network = BodyParams {
            betas: pred.betas,
            ..BodyParams::default()
        };
        network.set_theta72(&pred.theta);
        place(&self.keypoints, &mut network, mid, (lh, rh));
        let mut kp = vec![DVec3::ZERO; 15];
        self.keypoints.evaluate(&network, &mut kp);
        let observed = obs.iter().filter(|o| o.is_some()).count();
        let network_keypoint_rms_m = (obs
            .iter()
            .zip(&kp)
            .filter_map(|(o, k)| o.map(|o| (o.position - *k).length_squared()))
            .sum::<f64>()
            / observed as f64)
            .sqrt();
        let fitted = fit(&self.keypoints, obs, &network, &self.options);
        let radii = radius95(self.targets.forward(), &fitted);
        let surfaces = self.targets.pose(&self.body.model, &fitted.params);
        let faces = self.target_faces.pose(&self.body.model, &fitted.params);
        let targets = self
            .target_ids
            .iter()
            .zip(&surfaces.points)
            .zip(&radii)
            .filter_map(|((id, surface), r)| {
                Some(Target {
                    location: self
                        .body
                        .rois
                        .locate_at(*id, *surface, |v| faces.vertex(v))?,
                    radius95_m: *r,
                })
            })
            .collect();
        self.keypoints.evaluate(&fitted.params, &mut kp);
        self.previous = Some(kp);
        Ok(BodyEstimate {
            network,
            network_keypoint_rms_m,
            fit: fitted,
            targets,
            observed,
        })
    }

    /// All 15 positions: observed ones as they are, the others from the previous estimate or a
    /// resting body laid the way the observed keypoints run.
    fn fill(&self, obs: &[Option<KeypointObs>; 15], mid: DVec3) -> [DVec3; 15] {
        let mut out = [DVec3::ZERO; 15];
        let rest = if obs.iter().all(Option::is_some) || self.previous.is_some() {
            None
        } else {
            // Head toward +Y unless the observed upper-body points lie toward -Y.
            let upper: Vec<f64> = [
                "neck",
                "head_top",
                "nose",
                "left_shoulder",
                "right_shoulder",
            ]
            .iter()
            .filter_map(|n| obs[index(n)].map(|o| o.position.y - mid.y))
            .collect();
            let head_first = upper.is_empty() || upper.iter().sum::<f64>() >= 0.0;
            let mut p = BodyParams::default();
            if !head_first {
                p.pose[0] = DVec3::new(0.0, 0.0, std::f64::consts::PI);
            }
            place(
                &self.keypoints,
                &mut p,
                mid,
                (index("left_hip"), index("right_hip")),
            );
            let mut kp = vec![DVec3::ZERO; 15];
            self.keypoints.evaluate(&p, &mut kp);
            Some(kp)
        };
        for (k, slot) in out.iter_mut().enumerate() {
            *slot = match (&obs[k], &self.previous, &rest) {
                (Some(o), _, _) => o.position,
                (None, Some(prev), _) => prev[k],
                (None, None, Some(rest)) => rest[k],
                (None, None, None) => mid,
            };
        }
        out
    }
}
