//! The console's input: the perception pipeline that turns a source (the simulated suite or a
//! recording) into snapshots for the UI — framesets, the fused room cloud, ground truth and stage
//! timings.
//!
//! In the running console the [`Worker`] runs it on a named thread; the UI reads the newest snapshot behind
//! an `Arc` and sends commands over a bounded channel, so it never waits on perception. Scripted UI
//! tests run the same pipeline inline, one frame per UI frame, so their screenshots are
//! deterministic.
//!
//! The pipeline's parallel work (the simulator's render, the keypoints of the three views, the
//! room cloud) runs on a thread pool of its own ([`perception_pool`]), not on the process's
//! global one, where the collision checks run: the route check, the move watch and the test
//! run. On the global pool each parallel step of the pipeline waited until a check's whole
//! parallel loop had drained, and a frameset beside the search for another way took 712 ms
//! (median) instead of 206 ms alone; with pools of their own, the operating system shares the
//! cores between the two, and it took 410–460 ms (`autocbct bench move-search`). The cost is
//! the checks': beside the pipeline the search took 2.2–2.3 s instead of 1.6 s, and the move
//! watch's check 490 ms instead of 340–420 ms, while the frameset it checks came about as soon
//! in the median and sooner in the tail (p95 630–720 ms instead of 730–1060 ms; `autocbct bench
//! move-watch-rw-beside`, three runs): the watch's verdict is as old either way, and a frameset
//! late enough to trip its 2 s silence is less likely.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

pub use super::worker::Worker;

use super::camera_watch::CameraWatch;
use super::patient::{PatientSnapshot, PatientTracking};
use crate::carm::system::{BuiltinCArm, Suite, SuiteState, builtin_table_path};
use crate::cloud::fuse::{FuseOptions, fuse};
use crate::cloud::{Aabb, PointCloud};
use crate::geometry::camera::Camera;
use crate::sensors::FrameSet;
use crate::sensors::recording::{self, Recording};
use crate::sim::truth::GroundTruth;
use crate::sim::{Scenario, SimulatedSuite};

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    /// A shipped scenario (or file) with a seed.
    Sim {
        /// Scenario name or path.
        scenario: String,
        /// Seed.
        seed: u64,
    },
    /// An MCAP recording, its cameras' poses from a calibration file (`cameras.toml`) when one is
    /// given, from the recording itself otherwise.
    Recording {
        /// The recording.
        path: PathBuf,
        /// The calibration file.
        calibration: Option<PathBuf>,
    },
}

/// Per-stage timings of one snapshot, milliseconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timings {
    /// Producing the frameset (rendering or decoding).
    pub source_ms: f64,
    /// Fusing the room cloud.
    pub cloud_ms: f64,
    /// The patient tracker's stages.
    pub patient: Option<crate::track::StageTimes>,
}

/// What the UI shows of one frame.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The frameset.
    pub frameset: FrameSet,
    /// The cameras used to fuse it.
    pub cameras: Vec<Camera>,
    /// The fused room cloud.
    pub cloud: Arc<PointCloud>,
    /// Ground truth, for simulated frames.
    pub truth: Option<Arc<GroundTruth>>,
    /// Stage timings.
    pub timings: Timings,
    /// The dense room cloud the collision checks use (5 mm, every pixel), refreshed every
    /// [`OBSTACLE_CLOUD_EVERY`] framesets and whenever the scene changed.
    pub obstacle_cloud: Arc<PointCloud>,
    /// How many scene changes (C-arm state, equipment) the pipeline had applied when it made
    /// this snapshot.
    pub generation: u64,
    /// The C-arm and table joints this frameset was captured at (when the suite is known).
    pub captured: Option<SuiteState>,
    /// The patient model of this frameset.
    pub patient: Option<Arc<PatientSnapshot>>,
    /// Why there is no patient model.
    pub patient_error: Option<String>,
    /// The last check of each camera against its calibration; the views of cameras that moved
    /// are left out of `cloud`, `obstacle_cloud` and `patient`.
    pub camera_checks: Arc<Vec<crate::calib::watch::CameraCheck>>,
    /// The camera being recalibrated, if one is.
    pub recalibrating: Option<String>,
    /// The last recalibration's end, numbered from 1 (a new number: a new end to report).
    pub recalibrated: Option<(u64, Arc<super::recalibrate::Outcome>)>,
}

impl Snapshot {
    /// The cameras whose views make this frameset's room cloud: those with a view in the
    /// frameset and a calibration, less those left out as moved since calibration.
    pub fn cameras_in_cloud(&self) -> Vec<String> {
        self.frameset
            .views
            .iter()
            .map(|v| &v.camera)
            .filter(|name| self.cameras.iter().any(|c| &c.name == *name))
            .filter(|name| !self.camera_moved(name))
            .cloned()
            .collect()
    }

    /// True when the last check found this camera moved since calibration (its view is left
    /// out).
    pub fn camera_moved(&self, camera: &str) -> bool {
        self.camera_checks
            .iter()
            .any(|c| c.camera == camera && c.verdict == crate::calib::watch::Verdict::Moved)
    }
}

/// A simulated source's fixed facts.
#[derive(Clone, Debug)]
pub struct SimInfo {
    /// The C-arm and table models.
    pub suite: Arc<crate::carm::Suite>,
    /// The joint state the scenario starts in.
    pub initial_state: SuiteState,
    /// The equipment, by index.
    pub equipment: Vec<String>,
    /// The scenario's name.
    pub scenario: String,
    /// Its protocol.
    pub protocol: String,
}

/// Commands to the worker.
#[derive(Clone, Debug)]
pub enum Command {
    /// The C-arm and table as the driver reports them (the simulator renders them there).
    SetState(SuiteState),
    /// Removes or restores a piece of the scenario's equipment.
    SetEquipment(usize, bool),
    /// Pauses or resumes.
    Pause(bool),
    /// Jumps to a frame.
    Seek(u64),
    /// Knocks a simulated camera: turns it by this many degrees, its calibration unchanged (a
    /// scenario control, to see the console catch it).
    NudgeCamera(usize, f64),
    /// Recalibrates the named camera on the markers it sees ([`super::recalibrate`]).
    Recalibrate(String),
    /// Sets the patient position: head first (`true`) or feet first.
    SetHeadFirst(bool),
    /// Keeps the patient position set against the cameras' check.
    KeepPosition,
}

enum Source {
    Sim(Box<SimulatedSuite>),
    Recording(Recording),
}

/// The perception pipeline: source, fusion (and later the patient model).
pub struct Pipeline {
    source: Source,
    state: Option<SuiteState>,
    next: u64,
    paused: bool,
    /// A label for the status bar.
    pub label: String,
    patient: Result<PatientTracking, String>,
    suite: Option<Arc<Suite>>,
    /// The dense cloud for the collision checks: the frameset it was fused from, the cameras
    /// it was fused from, and the cloud.
    obstacle_cloud: Option<(u64, Vec<String>, Arc<PointCloud>)>,
    /// The joints the previous frameset was captured at.
    last_captured: Option<SuiteState>,
    generation: u64,
    /// The cameras' calibration: what the views are fused and triangulated with.
    calibration: Vec<Camera>,
    watch: CameraWatch,
    recalibrating: Option<super::recalibrate::Recalibrating>,
    /// The last recalibration's end, numbered from 1.
    recalibrated: Option<(u64, Arc<super::recalibrate::Outcome>)>,
    /// Where the pipeline's parallel work runs (`None`: the global pool, if this one could not
    /// be made).
    pool: Option<Arc<rayon::ThreadPool>>,
    /// What the operator must know about the source as it opened (a recording read only in
    /// part), for the session's messages.
    pub notice: Option<String>,
}

/// What a recording's reading leaves to say: that it stopped early (the file damaged after so
/// many messages), or that framesets were dropped for a missing or late view; and what is
/// replayed instead. `None` when the whole file was read.
pub fn recording_notice(
    path: &std::path::Path,
    report: &recording::ReadReport,
    framesets: usize,
) -> Option<String> {
    let name = path.display().to_string();
    let mut what = Vec::new();
    if let Some(e) = &report.error {
        // The reader's error names the file already.
        let e = e.strip_prefix(&format!("{name}: ")).unwrap_or(e);
        what.push(format!("the reading stopped early ({e})"));
    }
    if report.dropped_frames > 0 {
        what.push(format!(
            "{} frame(s) were dropped for a camera's view missing or too far off in time",
            report.dropped_frames
        ));
    }
    (!what.is_empty()).then(|| {
        format!(
            "The recording {name} was read in part: {}; the console replays the {framesets} complete frameset(s) read",
            what.join(", and ")
        )
    })
}

/// The perception's own thread pool, as many threads as the machine has cores, named
/// `perception-N`; `None` (with a log line) if the system will not start them, and the
/// pipeline then runs on the global pool.
pub fn perception_pool() -> Option<Arc<rayon::ThreadPool>> {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    match rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("perception-{i}"))
        .build()
    {
        Ok(pool) => Some(Arc::new(pool)),
        Err(e) => {
            log::warn!(
                "the perception's thread pool could not be started ({e}); it shares the global one"
            );
            None
        }
    }
}

/// How often (framesets) the dense obstacle cloud is fused again.
pub const OBSTACLE_CLOUD_EVERY: u64 = 10;

/// The box the room cloud is cropped to (the suite, without walls and ceiling).
pub fn room_crop() -> Aabb {
    Aabb {
        min_m: [-3.3, -4.0, -1.04],
        max_m: [3.3, 4.3, 1.7],
    }
}

impl Pipeline {
    /// Opens a source.
    pub fn open(spec: &SourceSpec) -> Result<Self, String> {
        match spec {
            SourceSpec::Sim { scenario, seed } => {
                let s = Scenario::by_name_or_path(scenario).map_err(|e| e.to_string())?;
                let sim = SimulatedSuite::new(s, *seed).map_err(|e| e.to_string())?;
                let label = format!("simulated suite: {} (seed {seed})", sim.scenario.name);
                let patient = PatientTracking::open(
                    sim.cameras.clone(),
                    sim.suite.clone(),
                    sim.patient.sample.head_first,
                );
                Ok(Self {
                    calibration: sim.cameras.clone(),
                    watch: CameraWatch::new(sim.markers.clone()),
                    suite: Some(sim.suite.clone()),
                    source: Source::Sim(Box::new(sim)),
                    state: None,
                    next: 0,
                    paused: false,
                    label,
                    patient,
                    obstacle_cloud: None,
                    last_captured: None,
                    recalibrating: None,
                    recalibrated: None,
                    generation: 0,
                    pool: perception_pool(),
                    notice: None,
                })
            }
            SourceSpec::Recording { path, calibration } => {
                let mut rec = recording::read(path, 20_000_000).map_err(|e| e.to_string())?;
                if let Some(file) = calibration {
                    let cameras: Vec<Camera> = crate::calib::files::read_cameras(file)
                        .map_err(|e| e.to_string())?
                        .into_iter()
                        .map(|c| c.camera)
                        .collect();
                    rec.use_calibration(&cameras)
                        .map_err(|e| format!("{} with {}: {e}", path.display(), file.display()))?;
                }
                if rec.framesets.is_empty() {
                    return Err(format!(
                        "{}: no complete framesets{}",
                        path.display(),
                        rec.report
                            .error
                            .as_ref()
                            .map(|e| format!(" ({e})"))
                            .unwrap_or_default()
                    ));
                }
                let cameras: Vec<Camera> = rec.cameras.iter().filter_map(|c| c.camera()).collect();
                if cameras.len() != rec.cameras.len() {
                    return Err(format!(
                        "{}: some cameras have no pose in the recording; calibrate them first (`autocbct calibrate --input {} --out cameras.toml`) and open it with `--calib cameras.toml`",
                        path.display(),
                        path.display()
                    ));
                }
                let n = rec.framesets.len();
                let label = format!(
                    "recording {} ({n} frameset{}, replayed in a loop)",
                    path.file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    if n == 1 { "" } else { "s" }
                );
                let notice = recording_notice(path, &rec.report, n);
                let system = rec
                    .metadata
                    .get("autocbct.simulation")
                    .and_then(|m| m.get("carm_system"))
                    .map_or("floor", String::as_str);
                // The position the recording was made with, when it says (a simulated one
                // does); head first otherwise, and the cameras' check says if not.
                let head_first = rec.head_first().unwrap_or(true);
                let system_path = match system {
                    "ceiling" => BuiltinCArm::Ceiling.path(),
                    "floor" => BuiltinCArm::Floor.path(),
                    other => PathBuf::from(other),
                };
                let suite = Suite::load(&system_path, &builtin_table_path())
                    .map(Arc::new)
                    .map_err(|e| e.to_string());
                let patient = suite
                    .clone()
                    .and_then(|s| PatientTracking::open(cameras.clone(), s, head_first));
                // The shipped marker layout is the simulated suite's: a recording of it is checked
                // against it; one of another room is not checked (its tiles say so), rather than
                // checked against markers that are not its own.
                let markers = if rec.metadata.contains_key("autocbct.simulation") {
                    crate::calib::rig::read_markers(
                        &crate::doctor::assets_dir().join("markers/default.toml"),
                    )
                    .unwrap_or_default()
                } else {
                    Vec::new()
                };
                Ok(Self {
                    calibration: cameras.clone(),
                    watch: CameraWatch::new(markers),
                    source: Source::Recording(rec),
                    state: None,
                    next: 0,
                    paused: false,
                    label,
                    patient,
                    suite: suite.ok(),
                    obstacle_cloud: None,
                    last_captured: None,
                    recalibrating: None,
                    recalibrated: None,
                    generation: 0,
                    pool: perception_pool(),
                    notice,
                })
            }
        }
    }

    /// The simulated suite, when the source is one.
    pub fn sim(&self) -> Option<&SimulatedSuite> {
        match &self.source {
            Source::Sim(s) => Some(s),
            Source::Recording(_) => None,
        }
    }

    /// What the console needs to know about a simulated source before the pipeline moves to its
    /// thread.
    pub fn sim_info(&self) -> Option<SimInfo> {
        let s = self.sim()?;
        Some(SimInfo {
            suite: s.suite.clone(),
            initial_state: s.initial_state.clone(),
            equipment: s
                .scenario
                .equipment
                .iter()
                .map(|e| crate::sim::equipment::label(e.kind).to_owned())
                .collect(),
            scenario: s.scenario.name.clone(),
            protocol: s.protocol.name.clone(),
        })
    }

    /// Frames per second of the source.
    pub fn fps(&self) -> f64 {
        match &self.source {
            Source::Sim(s) => s.scenario.frames_per_second,
            Source::Recording(rec) => {
                let f = &rec.framesets;
                if f.len() > 1 {
                    let span = (f[f.len() - 1].stamp_ns - f[0].stamp_ns) as f64 * 1e-9;
                    ((f.len() - 1) as f64 / span.max(1e-3)).clamp(0.5, 60.0)
                } else {
                    10.0
                }
            }
        }
    }

    /// Applies a command.
    pub fn apply(&mut self, cmd: Command) {
        match cmd {
            Command::SetState(s) => {
                self.generation += 1;
                if self.state.as_ref() != Some(&s) {
                    self.obstacle_cloud = None;
                }
                self.state = Some(s);
            }
            Command::SetEquipment(i, on) => {
                self.generation += 1;
                if let Source::Sim(s) = &mut self.source {
                    s.set_equipment_enabled(i, on);
                }
                self.obstacle_cloud = None;
            }
            Command::Pause(p) => self.paused = p,
            Command::Seek(i) => self.next = i,
            Command::Recalibrate(camera) => {
                self.recalibrating = Some(super::recalibrate::Recalibrating::new(&camera));
            }
            Command::SetHeadFirst(head_first) => {
                if let Ok(p) = &mut self.patient {
                    p.set_head_first(head_first);
                }
            }
            Command::KeepPosition => {
                if let Ok(p) = &mut self.patient {
                    p.keep_position();
                }
            }
            Command::NudgeCamera(i, deg) => {
                self.generation += 1;
                if let Source::Sim(s) = &mut self.source {
                    s.nudge_camera(i, deg);
                }
                self.obstacle_cloud = None;
                self.watch.recheck();
            }
        }
    }

    /// Produces the next snapshot (the same frame again while paused), on the perception's
    /// thread pool.
    pub fn step(&mut self) -> Snapshot {
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.step_here()),
            None => self.step_here(),
        }
    }

    /// Runs the pipeline's parallel work on the process's global thread pool, as it did before
    /// it had one of its own: for the benchmark that compares the two
    /// (`autocbct bench move-watch-rw-beside`).
    pub fn share_the_global_pool(&mut self) {
        self.pool = None;
    }

    /// [`Self::step`] on the pool it is called from.
    fn step_here(&mut self) -> Snapshot {
        let index = self.next;
        let t0 = Instant::now();
        let (frameset, truth) = match &self.source {
            Source::Sim(sim) => {
                let state = self
                    .state
                    .clone()
                    .unwrap_or_else(|| sim.initial_state.clone());
                let (fs, gt) = sim.frame(index, &state);
                (fs, Some(Arc::new(gt)))
            }
            Source::Recording(rec) => {
                let i = (index as usize) % rec.framesets.len();
                (rec.framesets[i].clone(), None)
            }
        };
        let cameras = self.calibration.clone();
        let source_ms = t0.elapsed().as_secs_f64() * 1e3;
        // The C-arm and table as this frameset saw them.
        let captured = self.suite.as_ref().map(|suite| {
            let mut s = match &self.source {
                Source::Sim(sim) => sim.initial_state.clone(),
                Source::Recording(_) => suite.home(),
            };
            for (name, v) in frameset.joints.iter().flatten() {
                suite.set(&mut s, name, *v);
            }
            s
        });
        let table_top = self
            .suite
            .as_ref()
            .zip(captured.as_ref())
            .and_then(|(suite, s)| suite.patient_surface(&suite.pose(s)));
        let cameras = if self.recalibration_step(&frameset, table_top.as_ref()) {
            self.calibration.clone()
        } else {
            cameras
        };
        // While the C-arm or the table moves, every frameset: the move watch must not rely
        // on a camera knocked on the way (a check costs about 11 ms, `bench camera-watch`).
        if captured.is_some() && captured != self.last_captured {
            if self.last_captured.is_some() {
                self.watch.recheck();
            }
            self.last_captured = captured.clone();
        }
        self.watch.update(&frameset, &cameras, table_top.as_ref());
        let trusted = self.watch.trusted(&frameset);
        let t1 = Instant::now();
        let pairs: Vec<_> = trusted
            .views
            .iter()
            .filter_map(|v| Some((v, cameras.iter().find(|c| c.name == v.camera)?)))
            .collect();
        let cloud = fuse(
            &pairs,
            &FuseOptions {
                voxel_m: 0.015,
                crop: Some(room_crop()),
                stride: 2,
                max_range_m: 8.0,
                ..FuseOptions::default()
            },
        );
        // Fused again every few framesets, and at once when the cameras trusted change (one
        // the watch found moved must not stay in the collision checks' cloud until then).
        let fused_from: Vec<String> = pairs.iter().map(|(v, _)| v.camera.clone()).collect();
        let stale = self.obstacle_cloud.as_ref().is_none_or(|(at, from, _)| {
            index >= at + OBSTACLE_CLOUD_EVERY || index < *at || *from != fused_from
        });
        if stale {
            let dense = fuse(&pairs, &FuseOptions::for_collision_checks());
            self.obstacle_cloud = Some((index, fused_from, Arc::new(dense)));
        }
        let obstacle_cloud = self
            .obstacle_cloud
            .as_ref()
            .map(|(_, _, c)| c.clone())
            .unwrap_or_default();
        let cloud_ms = t1.elapsed().as_secs_f64() * 1e3;
        let (patient, patient_error) = match (&mut self.patient, &captured) {
            (Ok(p), Some(state)) => match p.step(&trusted, state) {
                Ok(s) => (Some(Arc::new(s)), None),
                Err(e) => (None, Some(e)),
            },
            (Err(e), _) => (None, Some(format!("patient model unavailable: {e}"))),
            (Ok(_), None) => (None, Some("no table model for the patient".into())),
        };
        if !self.paused {
            self.next += 1;
        }
        Snapshot {
            frameset,
            cameras,
            cloud: Arc::new(cloud),
            truth,
            timings: Timings {
                source_ms,
                cloud_ms,
                patient: patient.as_ref().map(|p| p.times),
            },
            obstacle_cloud,
            generation: self.generation,
            captured,
            patient,
            patient_error,
            camera_checks: self.watch.checks(),
            recalibrating: self.recalibrating.as_ref().map(|r| r.camera.clone()),
            recalibrated: self.recalibrated.clone(),
        }
    }

    /// Feeds a recalibration under way this frameset's view; once it has enough, fits the new
    /// pose and puts it in use (the room cloud, the patient model, the watch). Returns true when
    /// the calibration changed.
    fn recalibration_step(
        &mut self,
        frameset: &FrameSet,
        room_from_table_top: Option<&nalgebra::Isometry3<f64>>,
    ) -> bool {
        let Some(r) = &mut self.recalibrating else {
            return false;
        };
        let result = match r.add(frameset) {
            Ok(false) => return false,
            Ok(true) => {
                let corners =
                    crate::calib::watch::marker_corners(self.watch.markers(), room_from_table_top);
                r.fit(&self.calibration, &corners)
            }
            Err(e) => Err(e),
        };
        let camera = r.camera.clone();
        self.recalibrating = None;
        let changed = if let Ok(fit) = &result {
            self.calibration = super::recalibrate::replaced(&self.calibration, &fit.camera);
            if let Ok(p) = &mut self.patient {
                p.set_cameras(self.calibration.clone());
            }
            self.watch.recheck();
            self.obstacle_cloud = None;
            true
        } else {
            false
        };
        let n = self.recalibrated.as_ref().map_or(1, |(n, _)| n + 1);
        self.recalibrated = Some((n, Arc::new(super::recalibrate::Outcome { camera, result })));
        changed
    }
}
