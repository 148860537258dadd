//! A simulated suite built from a scenario and a seed: the static scene (room, table, patient,
//! drape, arm boards, equipment, markers), the C-arm at any joint state, staff at any time, and
//! the rendering of framesets with their ground truth.

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::{Affine3A, Vec3};
use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use super::markers::{Marker, default_markers};
use super::patient::{self, PlacedPatient};
use super::render::{RenderedView, render_view};
use super::scenario::Scenario;
use super::truth::{self, GroundTruth};
use super::world::{self, Object, ObjectKind, World};
use crate::body::{Body, N_BETAS, PosedBody};
use crate::carm::plan::{PlanOptions, plan};
use crate::carm::protocol::{self, Protocol};
use crate::carm::system::{BuiltinCArm, Suite, SuiteState, builtin_table_path};
use crate::geometry::camera::{Camera, Intrinsics};
use crate::sensors::{DepthImage, FrameSet, RgbImage, View};
use crate::util::rng::Rng;

/// What can go wrong building a simulated suite.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A model could not be loaded.
    #[error("simulated suite: {0}")]
    Model(String),
    /// The scenario asks for something impossible.
    #[error("scenario '{scenario}': {reason}")]
    Scenario {
        /// The scenario.
        scenario: String,
        /// What is wrong.
        reason: String,
    },
}

/// How near the C-arm may stand to an obstacle where a suite starts, metres: nearer counts as
/// touching it ([`SimulatedSuite::start_contact`]).
pub const START_CONTACT_M: f64 = 0.01;

/// The simulated suite.
pub struct SimulatedSuite {
    /// The scenario.
    pub scenario: Scenario,
    /// The seed it was drawn with.
    pub seed: u64,
    /// The body model.
    pub body: Arc<Body>,
    /// The C-arm and the table.
    pub suite: Arc<Suite>,
    /// The cameras, with their true poses.
    pub cameras: Vec<Camera>,
    /// The calibration markers.
    pub markers: Vec<Marker>,
    /// The joint state the scenario starts in.
    pub initial_state: SuiteState,
    /// The scan protocol.
    pub protocol: Protocol,
    /// The patient as placed at the initial table state.
    pub patient: PlacedPatient,
    fixed: Vec<Object>,
    on_table: Vec<Object>,
    equipment_enabled: Vec<bool>,
    equipment_objects: Vec<(usize, Object)>,
    staff_betas: Vec<[f64; N_BETAS]>,
    surface_at_start: Isometry3<f64>,
}

impl SimulatedSuite {
    /// Builds the suite: draws everything the scenario leaves open from the seed.
    pub fn new(scenario: Scenario, seed: u64) -> Result<Self, SimError> {
        let body = Body::shared_default().map_err(|e| SimError::Model(e.to_string()))?;
        Self::with_body(scenario, seed, body)
    }

    /// Builds the suite with a given body model.
    pub fn with_body(scenario: Scenario, seed: u64, body: Arc<Body>) -> Result<Self, SimError> {
        let bad = |reason: String| SimError::Scenario {
            scenario: scenario.name.clone(),
            reason,
        };
        let carm_path = match scenario.carm.system.as_str() {
            "floor" => BuiltinCArm::Floor.path(),
            "ceiling" => BuiltinCArm::Ceiling.path(),
            other => other.into(),
        };
        let suite = Arc::new(
            Suite::load(&carm_path, &builtin_table_path())
                .map_err(|e| SimError::Model(e.to_string()))?,
        );
        let protocol = Protocol::by_name(&protocol::builtin_dir(), &scenario.carm.protocol)
            .map_err(|e| bad(e.to_string()))?;
        let mut rng = Rng::fork(seed, 1);
        let mut state = suite.home();
        for (name, range) in [
            ("table_height", scenario.table.height_m),
            ("table_longitudinal", scenario.table.longitudinal_m),
            ("table_lateral", scenario.table.lateral_m),
        ] {
            suite.set(&mut state, name, range.draw(&mut rng));
        }
        for (name, v) in &scenario.carm.joints_deg {
            if !suite.set(&mut state, name, v.draw(&mut rng).to_radians()) {
                return Err(bad(format!("the C-arm has no joint '{name}'")));
            }
        }
        for (name, v) in &scenario.carm.joints_m {
            if !suite.set(&mut state, name, v.draw(&mut rng)) {
                return Err(bad(format!("the C-arm has no joint '{name}'")));
            }
        }
        if let Some((j, by)) = suite.limit_violation(&state) {
            return Err(bad(format!("joint {j} is {by:+.3} past its limit")));
        }
        let pose = suite.pose(&state);
        let surface = suite
            .patient_surface(&pose)
            .ok_or_else(|| bad("the table has no patient surface".into()))?;
        let mut prng = Rng::fork(seed, 2);
        let placed = patient::place(
            &body,
            &scenario.patient,
            &mut prng,
            &surface,
            crate::detect::region::SURFACE_HEAD_END_Y_M,
            crate::detect::region::SURFACE_FOOT_END_Y_M,
        );
        let mut resting: Vec<(String, f64)> = Vec::new();
        if let Some(key) = &scenario.carm.positioned_on {
            let id = crate::body::RoiId::from_key(key)
                .ok_or_else(|| bad(format!("unknown target '{key}'")))?;
            let target = body
                .rois
                .locate(id, &placed.posed)
                .ok_or_else(|| bad(format!("target '{key}' is not on this model")))?;
            let p = target.position;
            let planned = plan(
                &suite,
                &state,
                Point3::new(p.x, p.y, p.z),
                &protocol,
                &PlanOptions::default(),
            )
            .map_err(|e| bad(format!("cannot position on {key}: {e}")))?;
            // Where the protocol's joints were before the plan set its start: where the C-arm
            // waits if the start is not a place it can stand (see `wait_clear`).
            resting = protocol
                .joints
                .keys()
                .filter_map(|j| Some((j.clone(), suite.get(&state, j)?)))
                .collect();
            state = planned.state;
        }
        // The scene at the state the suite starts in (the table may have moved with the plan).
        let pose = suite.pose(&state);
        let surface_start = suite
            .patient_surface(&pose)
            .ok_or_else(|| bad("the table has no patient surface".into()))?;
        let moved = surface_start.translation.vector - surface.translation.vector;
        let mut patient_now = placed.clone();
        for v in &mut patient_now.posed.vertices {
            *v += glam::DVec3::new(moved.x, moved.y, moved.z);
        }
        for j in &mut patient_now.posed.joints {
            *j += glam::DVec3::new(moved.x, moved.y, moved.z);
        }
        patient_now.sample.params.translation += glam::DVec3::new(moved.x, moved.y, moved.z);

        let mut fixed = World::default();
        world::room_objects(&mut fixed);
        let markers = if scenario.markers {
            default_markers()
        } else {
            Vec::new()
        };
        let mut on_table = World::default();
        patient::patient_object(&mut on_table, &body, &patient_now);
        let arms_on_boards =
            patient_now.sample.arms == crate::body::prior::ArmPlacement::OnArmBoards;
        if scenario.patient.arm_boards || arms_on_boards {
            patient::arm_boards(&mut on_table, &patient_now, &surface_start);
        }
        let head_top = body
            .rois
            .locate(crate::body::RoiId::HeadTop, &patient_now.posed)
            .map_or(0.0, |r| r.position.y);
        let head_top_local = head_top - surface_start.translation.y;
        patient::drape(
            &mut on_table,
            &patient_now,
            &scenario.drape,
            &surface_start,
            head_top_local,
            patient_now.sample.head_first,
        );
        world::marker_objects(
            &mut on_table,
            &markers
                .iter()
                .filter(|m| m.mount == super::markers::MarkerMount::TableTop)
                .cloned()
                .collect::<Vec<_>>(),
            &surface_start,
        );
        world::marker_objects(
            &mut fixed,
            &markers
                .iter()
                .filter(|m| m.mount == super::markers::MarkerMount::Room)
                .cloned()
                .collect::<Vec<_>>(),
            &surface_start,
        );
        let mut erng = Rng::fork(seed, 3);
        let mut equipment_objects = Vec::new();
        for (i, e) in scenario.equipment.iter().enumerate() {
            let mut w = World::default();
            let j = e.jitter_m;
            let pos = [
                e.position_m[0] + erng.range(-j, j),
                e.position_m[1] + erng.range(-j, j),
            ];
            world::equipment_objects(&mut w, i, e.kind, pos, e.yaw_deg.to_radians(), e.height_m);
            equipment_objects.extend(w.objects.into_iter().map(|o| (i, o)));
        }
        let mut srng = Rng::fork(seed, 4);
        let staff_betas = scenario
            .staff
            .iter()
            .map(|_| std::array::from_fn(|_| srng.normal() * 0.8))
            .collect();
        let cameras = scenario
            .camera
            .iter()
            .map(|c| {
                Camera::looking_at(
                    &c.name,
                    Intrinsics {
                        distortion: c.distortion,
                        ..Intrinsics::l515_640x480()
                    },
                    Point3::from(c.position_m),
                    Point3::from(c.look_at_m),
                )
            })
            .collect();
        let equipment_enabled = vec![true; scenario.equipment.len()];
        let mut sim = Self {
            scenario,
            seed,
            body,
            suite,
            cameras,
            markers,
            initial_state: state,
            protocol,
            patient: patient_now,
            fixed: fixed.objects,
            on_table: on_table.objects,
            equipment_enabled,
            equipment_objects,
            staff_betas,
            surface_at_start: surface_start,
        };
        sim.wait_clear(&resting);
        Ok(sim)
    }

    /// A room cannot start with the C-arm through the table or the patient. Positioned on a
    /// target, the suite starts at the protocol's start (the spin's first angle); where the
    /// C-arm would be within [`START_CONTACT_M`] of anything there (6 % of the cluttered
    /// scenario's seeds: the detector in the table top at the head CBCT's -100°), it waits at
    /// the angles it was positioned at instead (`resting`), and the test run's sweep meets the
    /// table at its start.
    fn wait_clear(&mut self, resting: &[(String, f64)]) {
        if resting.is_empty() || self.start_contact().is_none() {
            return;
        }
        let mut state = self.initial_state.clone();
        for (joint, v) in resting {
            self.suite.set(&mut state, joint, *v);
        }
        self.initial_state = state;
    }

    /// What the C-arm touches (within [`START_CONTACT_M`]) where the suite starts, if anything:
    /// the obstacle's name.
    pub fn start_contact(&self) -> Option<String> {
        self.contact_at(&self.initial_state)
    }

    /// What the C-arm touches (within [`START_CONTACT_M`]) at `state`, the table and what lies
    /// on it where `state` has it, if anything: the obstacle's name. Staff are left out.
    pub fn contact_at(&self, state: &SuiteState) -> Option<String> {
        let at = [(0.0, state.clone())];
        super::truth::collisions_along(self, &at, START_CONTACT_M)
            .obstacles
            .into_iter()
            .find(|o| o.hit)
            .map(|o| o.name)
    }

    /// Knocks camera `index` (its true pose, which renders the views): turns it by `yaw_deg`
    /// about its image's vertical axis. Whoever kept the old pose as the calibration now has a
    /// camera that moved since calibration.
    pub fn nudge_camera(&mut self, index: usize, yaw_deg: f64) {
        if let Some(c) = self.cameras.get_mut(index) {
            let turn = nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::y_axis(),
                yaw_deg.to_radians(),
            );
            c.room_from_cam.rotation *= turn;
        }
    }

    /// Removes or restores a piece of equipment (a scenario control).
    pub fn set_equipment_enabled(&mut self, index: usize, enabled: bool) {
        if let Some(e) = self.equipment_enabled.get_mut(index) {
            *e = enabled;
        }
    }

    /// Which equipment is in the room.
    pub fn equipment_enabled(&self) -> &[bool] {
        &self.equipment_enabled
    }

    /// How far the table top has moved from the scenario's start, room frame.
    pub fn table_shift(&self, state: &SuiteState) -> Vec3 {
        let pose = self.suite.pose(state);
        let now = self
            .suite
            .patient_surface(&pose)
            .unwrap_or(self.surface_at_start);
        let d = now.translation.vector - self.surface_at_start.translation.vector;
        Vec3::new(d.x as f32, d.y as f32, d.z as f32)
    }

    /// How far the patient has shifted on the table at time `t` (the scenario's
    /// [`super::scenario::PatientShift`]), metres, room frame.
    pub fn patient_shift(&self, t: f64) -> glam::DVec3 {
        let Some(shift) = &self.scenario.patient.shift else {
            return glam::DVec3::ZERO;
        };
        let [x, y] = shift.at(t);
        let v = self.surface_at_start.rotation * nalgebra::Vector3::new(x, y, 0.0);
        glam::DVec3::new(v.x, v.y, v.z)
    }

    /// The patient at time `t` with the table at a joint state (it moves with the table, and
    /// shifts on it as the scenario says).
    pub fn patient_at(&self, t: f64, state: &SuiteState) -> PosedBody {
        let d = self.table_shift(state).as_dvec3() + self.patient_shift(t);
        let mut p = self.patient.posed.clone();
        p.vertices.iter_mut().for_each(|v| *v += d);
        p.joints.iter_mut().for_each(|v| *v += d);
        for t in &mut p.world_from_joint {
            t.translation += d;
        }
        p
    }

    /// The world at time `t` with the C-arm and table at `state`.
    pub fn world_at(&self, t: f64, state: &SuiteState) -> World {
        let mut w = World {
            objects: self.fixed.clone(),
        };
        let shift = self.table_shift(state);
        let on_patient = shift + self.patient_shift(t).as_vec3();
        for o in &self.on_table {
            // The patient and the drape on them shift on the table; the rest is the table's.
            let by = match o.kind {
                ObjectKind::Patient | ObjectKind::Drape => on_patient,
                _ => shift,
            };
            if by.length() < 1e-7 {
                w.objects.push(o.clone());
            } else {
                w.objects.push(Object {
                    mesh: Arc::new(o.mesh.transformed(&Affine3A::from_translation(by))),
                    ..o.clone()
                });
            }
        }
        for (i, o) in &self.equipment_objects {
            if self.equipment_enabled[*i] {
                w.objects.push(o.clone());
            }
        }
        world::robot_objects(&mut w, &self.suite, state);
        let mut posed = PosedBody::for_model(&self.body.model);
        super::staff::staff_objects(
            &mut w,
            &self.body,
            &self.scenario.staff,
            &self.staff_betas,
            t,
            &mut posed,
        );
        w
    }

    /// The time of a frame.
    pub fn time_of(&self, index: u64) -> f64 {
        index as f64 / self.scenario.frames_per_second
    }

    /// Renders every camera for frame `index` with the C-arm at `state`.
    pub fn render(&self, index: u64, state: &SuiteState) -> (FrameSet, Vec<RenderedView>, World) {
        let t = self.time_of(index);
        let world = self.world_at(t, state);
        let views: Vec<RenderedView> = self
            .cameras
            .par_iter()
            .enumerate()
            .map(|(ci, cam)| {
                render_view(
                    &world,
                    cam,
                    &self.scenario.sensor,
                    crate::util::rng::Rng::fork(self.seed, 1000 + index * 16 + ci as u64)
                        .next_u64(),
                )
            })
            .collect();
        let stamp_ns = (t * 1e9) as u64;
        let names = self.suite.joint_names();
        let joints: BTreeMap<String, f64> =
            names.into_iter().zip(self.suite.flatten(state)).collect();
        let fs = FrameSet {
            index,
            stamp_ns,
            views: views
                .iter()
                .zip(&self.cameras)
                .map(|(v, c)| View {
                    camera: c.name.clone(),
                    stamp_ns,
                    rgb: Arc::new(RgbImage {
                        width: v.width,
                        height: v.height,
                        data: v.rgb.clone(),
                    }),
                    depth: Arc::new(DepthImage {
                        width: v.width,
                        height: v.height,
                        depth_mm: v.depth_mm.clone(),
                    }),
                })
                .collect(),
            joints: Some(joints),
        };
        (fs, views, world)
    }

    /// Renders a frame and computes its ground truth.
    pub fn frame(&self, index: u64, state: &SuiteState) -> (FrameSet, GroundTruth) {
        let (fs, views, world) = self.render(index, state);
        let gt = truth::frame_truth(self, index, state, &views, &world);
        (fs, gt)
    }

    /// Objects that count as obstacles, with their kinds.
    pub fn obstacle_kinds(world: &World) -> Vec<(usize, ObjectKind)> {
        world
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.kind.is_obstacle())
            .map(|(i, o)| (i, o.kind.clone()))
            .collect()
    }
}
