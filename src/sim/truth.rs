//! Ground truth: what the simulated suite knows about each frame (2D and 3D joints with
//! visibility, targets, markers, obstacles, the C-arm's state), and (re-exported from
//! `truth_collisions`) the true collision set of a protocol sweep or a move.

use std::collections::BTreeMap;

use glam::Vec3;
use nalgebra::Point3;

use super::render::RenderedView;
use super::suite::SimulatedSuite;
use super::world::{ObjectKind, World};
use crate::body::joints::KeypointSet;
use crate::carm::system::SuiteState;

/// A joint in one camera.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Joint2d {
    /// Pixel (x, y); meaningful when `in_frustum`.
    pub uv: [f64; 2],
    /// Depth along the optical axis, metres.
    pub depth_m: f64,
    /// In front of the camera and inside the image.
    pub in_frustum: bool,
    /// What hides it, when something does ("drape", "staff 0", "C-arm c_arc", "patient").
    pub occluded_by: Option<String>,
}

impl Joint2d {
    /// Inside the frustum and not occluded (the paper's visibility).
    pub fn visible(&self) -> bool {
        self.in_frustum && self.occluded_by.is_none()
    }
}

/// A marker's corners in one camera.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarkerTruth {
    /// The marker id.
    pub id: u32,
    /// Corners (top-left, top-right, bottom-right, bottom-left), pixels.
    pub corners: [[f64; 2]; 4],
    /// Its centre is seen (not hidden) and all corners are in the image.
    pub visible: bool,
}

/// One camera's truth.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewTruth {
    /// The camera.
    pub camera: String,
    /// The paper's 15 joints.
    pub paper15: Vec<Joint2d>,
    /// COCO-17.
    pub coco17: Vec<Joint2d>,
    /// The markers.
    pub markers: Vec<MarkerTruth>,
}

/// An obstacle's extent.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObstacleTruth {
    /// Its name.
    pub name: String,
    /// What it is.
    pub kind: ObjectKind,
    /// Bounding box corners, room frame.
    pub min_m: [f64; 3],
    /// Bounding box corners, room frame.
    pub max_m: [f64; 3],
}

/// Everything true about one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundTruth {
    /// The frame.
    pub frame: u64,
    /// Its time, seconds.
    pub t_s: f64,
    /// The paper's 15 joints, room frame.
    pub paper15: Vec<[f64; 3]>,
    /// COCO-17, room frame.
    pub coco17: Vec<[f64; 3]>,
    /// The 24 SMPL joints, room frame.
    pub smpl24: Vec<[f64; 3]>,
    /// Targets by key, room frame.
    pub rois: BTreeMap<String, [f64; 3]>,
    /// Shape coefficients.
    pub betas: Vec<f64>,
    /// Pose θ (72 values).
    pub theta: Vec<f64>,
    /// The C-arm's and table's joints.
    pub joints: BTreeMap<String, f64>,
    /// Per camera.
    pub views: Vec<ViewTruth>,
    /// Obstacles (everything but the room, the C-arm and markers).
    pub obstacles: Vec<ObstacleTruth>,
}

fn p3(v: glam::DVec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Computes the truth of a rendered frame.
pub fn frame_truth(
    sim: &SimulatedSuite,
    index: u64,
    state: &SuiteState,
    views: &[RenderedView],
    world: &World,
) -> GroundTruth {
    let posed = sim.patient_at(sim.time_of(index), state);
    let kp = &sim.body.keypoints;
    let paper = kp.keypoints(KeypointSet::Paper15, &posed);
    let coco = kp.keypoints(KeypointSet::Coco17, &posed);
    let pose = sim.suite.pose(state);
    let surface = sim
        .suite
        .patient_surface(&pose)
        .unwrap_or_else(nalgebra::Isometry3::identity);
    let view_truth = sim
        .cameras
        .iter()
        .zip(views)
        .map(|(cam, rv)| {
            let joint = |p: &glam::DVec3| -> Joint2d {
                let q = Point3::new(p.x, p.y, p.z);
                match cam.project(&q) {
                    Some((px, d)) if cam.intrinsics.contains(&px) => {
                        let idx = px.y as usize * rv.width as usize + px.x as usize;
                        let oi = rv.object[idx];
                        let surface_d = f64::from(rv.true_depth_m[idx]);
                        let occluded_by = if oi == u32::MAX {
                            None
                        } else {
                            let o = &world.objects[oi as usize];
                            match o.kind {
                                ObjectKind::Patient if d - surface_d < 0.2 => None,
                                _ if d - surface_d < 0.02 => None,
                                _ => Some(o.name.clone()),
                            }
                        };
                        Joint2d {
                            uv: [px.x, px.y],
                            depth_m: d,
                            in_frustum: true,
                            occluded_by,
                        }
                    }
                    Some((px, d)) => Joint2d {
                        uv: [px.x, px.y],
                        depth_m: d,
                        in_frustum: false,
                        occluded_by: None,
                    },
                    None => Joint2d {
                        uv: [f64::NAN, f64::NAN],
                        depth_m: 0.0,
                        in_frustum: false,
                        occluded_by: None,
                    },
                }
            };
            let markers = sim
                .markers
                .iter()
                .map(|m| {
                    let corners = m.corners().map(|c| match m.mount {
                        super::markers::MarkerMount::Room => c,
                        super::markers::MarkerMount::TableTop => {
                            let r = surface
                                * Point3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z));
                            Vec3::new(r.x as f32, r.y as f32, r.z as f32)
                        }
                    });
                    let px: Vec<Option<nalgebra::Point2<f64>>> = corners
                        .iter()
                        .map(|c| {
                            cam.project(&Point3::new(
                                f64::from(c.x),
                                f64::from(c.y),
                                f64::from(c.z),
                            ))
                            .map(|(p, _)| p)
                        })
                        .collect();
                    let all_in = px
                        .iter()
                        .all(|p| p.is_some_and(|p| cam.intrinsics.contains(&p)));
                    let uv: [[f64; 2]; 4] =
                        std::array::from_fn(|i| px[i].map_or([f64::NAN; 2], |p| [p.x, p.y]));
                    let centre = [(uv[0][0] + uv[2][0]) * 0.5, (uv[0][1] + uv[2][1]) * 0.5];
                    let seen = all_in && {
                        let idx = centre[1] as usize * rv.width as usize + centre[0] as usize;
                        rv.object.get(idx).is_some_and(|oi| {
                            *oi != u32::MAX
                                && world.objects[*oi as usize].kind == ObjectKind::Marker(m.id)
                        })
                    };
                    MarkerTruth {
                        id: m.id,
                        corners: uv,
                        visible: seen,
                    }
                })
                .collect();
            ViewTruth {
                camera: cam.name.clone(),
                paper15: paper.iter().map(joint).collect(),
                coco17: coco.iter().map(joint).collect(),
                markers,
            }
        })
        .collect();
    let rois = sim
        .body
        .rois
        .locate_all(&posed)
        .into_iter()
        .map(|r| (r.id.key().to_owned(), p3(r.position)))
        .collect();
    let obstacles = world
        .objects
        .iter()
        .filter(|o| o.kind.is_obstacle())
        .filter_map(|o| {
            let (lo, hi) = o.mesh.bounds()?;
            Some(ObstacleTruth {
                name: o.name.clone(),
                kind: o.kind.clone(),
                min_m: lo.as_dvec3().to_array(),
                max_m: hi.as_dvec3().to_array(),
            })
        })
        .collect();
    let names = sim.suite.joint_names();
    GroundTruth {
        frame: index,
        t_s: sim.time_of(index),
        paper15: paper.iter().map(|p| p3(*p)).collect(),
        coco17: coco.iter().map(|p| p3(*p)).collect(),
        smpl24: posed.joints.iter().map(|p| p3(*p)).collect(),
        rois,
        betas: sim.patient.sample.params.betas.to_vec(),
        theta: sim.patient.sample.params.theta72().to_vec(),
        joints: names.into_iter().zip(sim.suite.flatten(state)).collect(),
        views: view_truth,
        obstacles,
    }
}

pub use super::truth_collisions::{
    CollisionTruth, ObstacleHit, collisions, collisions_along, collisions_along_with_staff,
    path_states, protocol_states,
};
