//! The operator console: an eframe application with a top bar, a left workflow panel, the 3D
//! view in the centre and a status bar.
//!
//! The UI thread only draws and sends commands; loading and (later) the perception pipeline run
//! elsewhere. File dialogs go through [`files::FilePicker`] so that tests never open a native
//! dialog.

pub mod body_map;
pub mod body_panel;
pub mod camera_use;
pub mod camera_watch;
pub mod carm_panel;
pub mod contest_notice;
pub mod event_log;
pub mod files;
pub mod flow;
pub mod live;
pub mod motion_log;
pub mod move_watch;
mod panels;
pub mod patient;
pub mod patient_position;
pub mod patient_watch;
pub mod quit_guard;
pub mod recalibrate;
pub mod selftest_scene;
pub mod source;
pub mod status;
pub mod suite_view;
pub mod target_follow;
pub mod tiles;
pub mod vtr_panel;
pub mod vtr_regions;
mod vtr_timeline;
mod way_watch;
mod worker;
pub mod workflow;

use std::path::{Path, PathBuf};

use crate::cloud::{PointCloud, ply};
use crate::render3d::camera::ViewPreset;
use crate::render3d::view::Label3d;
use crate::render3d::{Scene, Viewport3d, primitives};

use files::FilePicker;
use status::{Severity, StatusLog};

/// Options the console starts with (from the command line).
#[derive(Clone, Debug, Default)]
pub struct ConsoleOptions {
    /// A PLY point cloud to show instead of the built-in scene.
    pub cloud: Option<PathBuf>,
    /// An SMPL-format body model to use instead of the shipped default.
    pub body_model: Option<PathBuf>,
    /// The C-arm system (`system.toml`) to use instead of the built-in floor C-arm (when the
    /// source does not bring its own).
    pub carm_system: Option<PathBuf>,
    /// The live source; none shows the render self-test scene.
    pub source: Option<source::SourceSpec>,
    /// Run the perception pipeline on the UI thread, one frame per UI frame (scripted tests).
    pub inline_pipeline: bool,
    /// The event log every message is appended to; none keeps them in the console only.
    pub event_log: Option<PathBuf>,
    /// An external controller to connect to at the start: its address and token.
    pub controller: Option<(String, String)>,
    /// How long "Move to target" may look for another way when the room refuses the planned
    /// one ([`carm_panel::OTHER_WAYS_BUDGET`] when none is given).
    pub other_ways_budget: Option<std::time::Duration>,
}

/// A point cloud shown in the view, with where it came from.
#[derive(Clone, Debug)]
pub struct LoadedCloud {
    /// The file.
    pub path: PathBuf,
    /// Number of points shown.
    pub points: usize,
    /// Points dropped for NaN or infinite coordinates.
    pub dropped: usize,
}

/// The console application.
pub struct ConsoleApp {
    scene: Scene,
    viewport: Viewport3d,
    gpu: bool,
    picker: Box<dyn FilePicker>,
    status: StatusLog,
    cloud: Option<LoadedCloud>,
    frame_times: status::FrameTimer,
    body: Option<body_panel::BodyPreview>,
    carm: Option<carm_panel::CArmPanel>,
    live: Option<live::LiveInput>,
    flow: flow::Flow,
    /// The room cloud the C-arm's collision hook checks against: written every frame with
    /// the newest cloud in sync with the C-arm. Beside the hook's panel, not in the workflow,
    /// which a new source resets: the hook and its slot are made together
    /// ([`Self::install_collision_hook`]) and go together.
    hook_cloud: Option<crate::vtr::hook::CloudSlot>,
    quit: quit_guard::QuitGuard,
    /// Cameras recalibrated in this session whose new pose is not saved.
    unsaved_poses: Vec<String>,
    messages_open: bool,
    /// Given to every C-arm panel set up (see [`ConsoleOptions::other_ways_budget`]).
    other_ways_budget: std::time::Duration,
    /// Why the console has no camera source, when one was asked for and could not be opened
    /// (shown in the source panel and over the 3D view until a source opens).
    source_error: Option<String>,
}

/// Whether `key` was pressed this frame (without Ctrl or Cmd, as egui's `consume_key`
/// matches), not held: its key-repeat events do not count (a held Space would pause and resume
/// the cameras 25 times a second). Consumes it.
fn pressed_not_held(i: &mut egui::InputState, key: egui::Key) -> bool {
    let fresh = i.events.iter().any(|e| {
        matches!(e, egui::Event::Key { key: k, pressed: true, repeat: false, modifiers, .. }
            if *k == key && modifiers.matches_logically(egui::Modifiers::NONE))
    });
    i.consume_key(egui::Modifiers::NONE, key) && fresh
}

/// Names of the layers the console manages.
pub mod layers {
    /// The floor grid.
    pub const GRID: &str = "00-grid";
    /// The room axes at the isocenter.
    pub const AXES: &str = "01-axes";
    /// The room point cloud.
    pub const CLOUD: &str = "10-cloud";
    /// Prefix of the self-test scene's layers.
    pub const SELFTEST: &str = "20-selftest";
}

impl ConsoleApp {
    /// Creates the console inside eframe; installs the 3D renderer when wgpu is available.
    pub fn new(
        cc: &eframe::CreationContext<'_>,
        options: ConsoleOptions,
        picker: Box<dyn FilePicker>,
    ) -> Self {
        let gpu = match &cc.wgpu_render_state {
            Some(rs) => {
                crate::render3d::gpu::Render3dResources::install(rs);
                true
            }
            None => false,
        };
        let mut app = Self {
            scene: Scene::new(),
            viewport: Viewport3d::new(1),
            gpu,
            picker,
            status: StatusLog::default(),
            cloud: None,
            frame_times: status::FrameTimer::default(),
            body: None,
            carm: None,
            live: None,
            flow: flow::Flow::default(),
            hook_cloud: None,
            quit: quit_guard::QuitGuard::default(),
            unsaved_poses: Vec::new(),
            messages_open: false,
            other_ways_budget: options
                .other_ways_budget
                .unwrap_or(carm_panel::OTHER_WAYS_BUDGET),
            source_error: None,
        };
        if let Some(path) = &options.event_log {
            match event_log::EventLog::open(path) {
                Ok(l) => app.status.attach(l),
                Err(e) => app.status.push(
                    Severity::Warning,
                    format!("{e}; the messages are kept in the console's Messages only"),
                ),
            }
        }
        if let Some(spec) = options.source.clone() {
            match live::LiveInput::open(spec, options.inline_pipeline) {
                Ok(l) => {
                    app.carm = l.carm_panel();
                    app.status
                        .push(Severity::Info, format!("Source: {}", l.label()));
                    if let Some(n) = l.notice() {
                        app.status.push(Severity::Warning, n.to_owned());
                    }
                    app.live = Some(l);
                }
                Err(e) => {
                    app.status.push(
                        Severity::Error,
                        format!("The source could not be opened: {e}"),
                    );
                    app.source_error = Some(e.to_string());
                }
            }
        }
        let carm_system = options
            .carm_system
            .clone()
            .unwrap_or_else(|| crate::carm::BuiltinCArm::Floor.path());
        if app.carm.is_none() {
            match crate::carm::system::Suite::load(
                &carm_system,
                &crate::carm::system::builtin_table_path(),
            ) {
                Ok(s) => app.carm = Some(carm_panel::CArmPanel::new(s)),
                Err(e) => app
                    .status
                    .push(Severity::Error, format!("No C-arm model: {e}")),
            }
        }
        let body_path = options
            .body_model
            .clone()
            .unwrap_or_else(crate::body::default_model_path);
        match crate::body::Body::load(&body_path) {
            Ok(b) => app.body = Some(body_panel::BodyPreview::new(std::sync::Arc::new(b))),
            Err(e) => app
                .status
                .push(Severity::Error, format!("No patient model: {e}")),
        }
        app.install_collision_hook();
        if let Some((addr, token)) = &options.controller
            && let Some(c) = &mut app.carm
        {
            c.set_controller_link(addr, token);
            c.connect();
        }
        app.scene
            .set(layers::GRID, primitives::floor_grid(-1.05, 4.0, 0.25));
        app.scene.set(layers::AXES, primitives::axes(0.5));
        match (&options.cloud, &app.live) {
            (Some(path), _) => app.open_cloud(path),
            (None, Some(_)) => {}
            // A source that failed leaves the room as it is, with the failure over it; the
            // self-test scene is for a console asked for no source at all.
            (None, None) if app.source_error.is_some() => {}
            (None, None) => {
                selftest_scene::add_to(&mut app.scene);
                app.status
                    .push(Severity::Info, "Showing the render self-test scene");
            }
        }
        app
    }

    /// The scene (for tests and tools).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The status log.
    pub fn status(&self) -> &StatusLog {
        &self.status
    }

    /// The body preview, when a body model is loaded.
    pub fn body_preview(&mut self) -> Option<&mut body_panel::BodyPreview> {
        self.body.as_mut()
    }

    /// The live input, when a source is open.
    pub fn live(&mut self) -> Option<&mut live::LiveInput> {
        self.live.as_mut()
    }

    /// The C-arm panel, when a C-arm model is loaded.
    pub fn carm_panel(&mut self) -> Option<&mut carm_panel::CArmPanel> {
        self.carm.as_mut()
    }

    /// The watch over the patient after the arrival.
    pub fn patient_watch(&self) -> &patient_watch::PatientWatch {
        &self.flow.following.watch
    }

    /// Replaces the C-arm system.
    pub fn set_carm(&mut self, panel: carm_panel::CArmPanel) {
        self.scene.remove_prefix(suite_view::CARM_PREFIX);
        self.scene.remove_prefix(suite_view::TABLE_PREFIX);
        self.carm = Some(panel);
        self.install_collision_hook();
    }

    /// Shows or hides a layer.
    pub fn set_layer_visible(&mut self, name: &str, visible: bool) {
        self.scene.set_visible(name, visible);
    }

    /// Removes the render self-test layers.
    pub fn hide_selftest_scene(&mut self) {
        self.scene.remove_prefix(layers::SELFTEST);
        self.status
            .push(Severity::Info, "Render self-test scene hidden");
    }

    /// Moves the camera to a preset viewpoint.
    pub fn apply_view_preset(&mut self, preset: ViewPreset) {
        self.viewport.apply_preset(preset);
    }

    /// Points the camera at everything visible.
    pub fn frame_scene(&mut self) {
        if let Some((min, max)) = self.scene.bounds() {
            self.viewport.camera.fit(min, max);
        }
    }

    /// Points the camera at the C-arm and the table.
    pub fn frame_equipment(&mut self) {
        if let Some((min, max)) = self.scene.bounds_where(|n| {
            n.starts_with(suite_view::CARM_PREFIX) || n.starts_with(suite_view::TABLE_PREFIX)
        }) {
            self.viewport.camera.fit(min, max);
        }
    }

    /// The 3D view's camera.
    pub fn view_camera(&self) -> &crate::render3d::OrbitCamera {
        &self.viewport.camera
    }

    /// Points the camera at one layer.
    pub fn frame_layer(&mut self, name: &str) {
        if let Some((min, max)) = self.scene.bounds_where(|n| n == name) {
            self.viewport.camera.fit(min, max);
        }
    }

    /// The cloud shown, if one was loaded.
    pub fn loaded_cloud(&self) -> Option<&LoadedCloud> {
        self.cloud.as_ref()
    }

    /// Loads a PLY file into the cloud layer; a bad file is reported in the status bar and leaves
    /// the current view as it was.
    pub fn open_cloud(&mut self, path: &Path) {
        match ply::read_ply(path) {
            Ok((cloud, report)) => self.show_cloud(path, &cloud, report.non_finite_dropped),
            Err(e) => self.status.push(Severity::Error, e.to_string()),
        }
    }

    fn show_cloud(&mut self, path: &Path, cloud: &PointCloud, dropped: usize) {
        self.scene.remove_prefix(layers::SELFTEST);
        self.scene
            .set(layers::CLOUD, primitives::cloud_points(cloud));
        if let Some(b) = cloud.bounds() {
            self.viewport
                .camera
                .fit(glam::Vec3::from(b.min_m), glam::Vec3::from(b.max_m));
        }
        let mut msg = format!("Loaded {} points from {}", cloud.len(), path.display());
        if dropped > 0 {
            msg.push_str(&format!(" ({dropped} points with NaN coordinates dropped)"));
        }
        self.status.push(
            if dropped > 0 {
                Severity::Warning
            } else {
                Severity::Info
            },
            msg,
        );
        self.cloud = Some(LoadedCloud {
            path: path.to_owned(),
            points: cloud.len(),
            dropped,
        });
    }
}

/// The layer groups the operator can toggle, by name prefix.
pub const LAYER_GROUPS: &[(&str, &str)] = &[
    ("Floor grid", layers::GRID),
    ("Room axes", layers::AXES),
    ("Room point cloud", layers::CLOUD),
    ("Patient mesh", body_panel::LAYER),
    ("Targets on the patient", body_panel::ROI_LAYER),
    ("Patient skeleton", patient::SKELETON_LAYER),
    ("Picked target", flow::TARGET_LAYER),
    ("Collision regions", vtr_panel::COLLISION_LAYER),
    ("C-arm", suite_view::CARM_PREFIX),
    ("Table", suite_view::TABLE_PREFIX),
    ("Render self-test", layers::SELFTEST),
];

impl eframe::App for ConsoleApp {
    /// The event log's last line of a session the operator closed (one that crashed or was
    /// killed has none).
    fn on_exit(&mut self) {
        self.status
            .push(Severity::Info, "Session ended: the console was closed");
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.frame_times.tick(ui.input(|i| i.time));
        self.guard_the_close(ui.ctx());
        if ui.input_mut(|i| i.consume_key(egui::Modifiers::COMMAND, egui::Key::O)) {
            self.pick_cloud();
        }
        if let Some(b) = &mut self.body
            && self.live.is_none()
        {
            b.update_scene(&mut self.scene);
        }
        let dt = f64::from(ui.input(|i| i.stable_dt).min(0.25));
        // The real time since the last frame, for what counts how long something lasted (the
        // source paused, the cameras silent while the C-arm moves): `stable_dt` is a guess
        // after a frame that asked for no immediate repaint (1/60 s, three times too short at
        // the 20 frames/s of a paused console), and the capped `dt` undercounts a stalled frame.
        let wall_dt = f64::from(ui.input(|i| i.unstable_dt)).max(0.0);
        if ui.input_mut(|i| i.consume_key(egui::Modifiers::NONE, egui::Key::Escape))
            && let Some(c) = &mut self.carm
        {
            c.stop();
        }
        if let Some(c) = &mut self.carm {
            c.tick(dt, &mut self.scene);
            if c.is_moving() || c.is_checking() {
                ui.ctx().request_repaint();
            }
        }
        if let Some(l) = &mut self.live {
            let state = self.carm.as_ref().map(|c| c.state());
            l.tick(ui.ctx(), &mut self.scene, state);
            // A new snapshot wakes the UI by itself; a timer is for what moves between them (the
            // C-arm, a route check's progress, a recalibration), and, slower, for the clocks
            // that count a silent or paused source. Drawing on the CPU (no GPU), redrawing every
            // 50 ms at rest took two thirds of the machine: the release console on lab-radial
            // made a frameset every 467 ms (keypoints 189–200 ms), and 345 ms (155–165 ms) with
            // the snapshots waking it and a 500 ms timer.
            let busy = self
                .carm
                .as_ref()
                .is_some_and(|c| c.is_moving() || c.is_checking())
                || l.recalibrating().is_some();
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(if busy {
                    50
                } else {
                    500
                }));
        }
        let typing = ui.ctx().egui_wants_keyboard_input();
        if !typing && ui.input_mut(|i| pressed_not_held(i, egui::Key::R)) {
            self.run_test_again();
        }
        if !typing
            && ui.input_mut(|i| pressed_not_held(i, egui::Key::Space))
            && let Some(l) = &mut self.live
        {
            l.toggle_pause();
        }
        self.flow_tick(dt, wall_dt);
        if self.flow.vtr.running() || self.flow.vtr.playing {
            ui.ctx().request_repaint();
        }
        egui::Panel::top("top_bar").show(ui, |ui| self.top_bar(ui));
        if self.live.is_some() {
            let (states, details) = self.workflow_states();
            egui::Panel::top("workflow_strip").show(ui, |ui| {
                workflow::strip(ui, &states, &details);
            });
        }
        egui::Panel::bottom("status_bar").show(ui, |ui| {
            let source = self
                .live
                .as_ref()
                .map(|l| l.source_status())
                .unwrap_or_default();
            status::status_bar(
                ui,
                &self.status,
                &self.frame_times,
                &source,
                &mut self.messages_open,
            );
        });
        if let Some(l) = &mut self.live {
            if let Some(paused) = l.take_pause_toggled() {
                self.status.push(
                    Severity::Info,
                    if paused {
                        format!(
                            "The cameras are paused: the views stand still, and a move or scan run is held once they have been paused for {:.0} s",
                            target_follow::SILENT_S
                        )
                    } else {
                        "The cameras run again".to_owned()
                    },
                );
            }
            if let Some(o) = l.take_recalibrated() {
                let severity = if o.result.is_ok() {
                    Severity::Info
                } else {
                    Severity::Warning
                };
                if o.result.is_ok() && !self.unsaved_poses.contains(&o.camera) {
                    self.unsaved_poses.push(o.camera.clone());
                }
                self.status.push(severity, o.message());
            }
            let running = l.recalibrating();
            let held = self
                .carm
                .as_ref()
                .is_some_and(|c| c.is_moving())
                .then_some("not while the C-arm moves: its markers and its view change");
            egui::Panel::bottom("camera_tiles")
                .resizable(true)
                .show(ui, |ui| {
                    let checks = l
                        .latest()
                        .map(|s| s.camera_checks.clone())
                        .unwrap_or_default();
                    let usage = l
                        .latest()
                        .and_then(|s| s.patient.as_ref())
                        .map(|p| p.camera_use.clone())
                        .unwrap_or_default();
                    let offer = tiles::RecalibrationOffer {
                        running: running.as_deref(),
                        held,
                    };
                    if let Some(camera) = l.tiles.ui(ui, &l.overlays, &checks, &usage, offer) {
                        l.recalibrate(&camera);
                    }
                });
        }
        if self.live.is_some() {
            egui::Panel::right("clinical")
                .resizable(true)
                .default_size(270.0)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| self.flow_panels(ui));
                });
        }
        egui::Panel::left("workflow")
            .resizable(true)
            .default_size(230.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.workflow_panel(ui));
            });
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| {
                let mut labels = vec![
                    Label3d::plain(
                        glam::Vec3::X * 0.55,
                        "X",
                        egui::Color32::from_rgb(230, 70, 60),
                    ),
                    Label3d::plain(
                        glam::Vec3::Y * 0.55,
                        "Y",
                        egui::Color32::from_rgb(80, 200, 90),
                    ),
                    Label3d::plain(
                        glam::Vec3::Z * 0.55,
                        "Z",
                        egui::Color32::from_rgb(70, 130, 240),
                    ),
                ];
                labels.extend(self.flow.vtr.region_labels());
                self.viewport.show(ui, &self.scene, &labels, self.gpu);
                if self.live.is_none()
                    && let Some(e) = &self.source_error
                {
                    panels::no_source_banner(ui, e);
                }
            });
        status::messages_window(ui.ctx(), &self.status, &mut self.messages_open);
        self.close_dialog(ui.ctx());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What `pressed_not_held` says of Space on each of a console's frames, each with its
    /// events. egui marks a press of a key already down as a repeat itself.
    fn frames_with(frames: Vec<Vec<egui::Event>>) -> Vec<bool> {
        let ctx = egui::Context::default();
        frames
            .into_iter()
            .map(|events| {
                let mut pressed = false;
                let input = egui::RawInput {
                    events,
                    ..Default::default()
                };
                let mut output = ctx.run_ui(input, |ui| {
                    pressed = ui.input_mut(|i| pressed_not_held(i, egui::Key::Space));
                });
                // No painter here: the font atlas is not uploaded anywhere.
                output.textures_delta.clear();
                pressed
            })
            .collect()
    }

    fn space(pressed: bool, modifiers: egui::Modifiers) -> egui::Event {
        egui::Event::Key {
            key: egui::Key::Space,
            physical_key: None,
            pressed,
            repeat: false,
            modifiers,
        }
    }

    #[test]
    fn a_held_key_acts_once_not_on_every_repeat() {
        let none = egui::Modifiers::NONE;
        // Pressed, held (the platform sends it again: egui calls those repeats), released,
        // pressed again; then with Ctrl.
        let got = frames_with(vec![
            vec![space(true, none)],
            vec![space(true, none)],
            vec![space(true, none)],
            vec![space(false, none)],
            vec![],
            vec![space(true, none)],
            vec![space(false, none)],
            vec![space(true, egui::Modifiers::CTRL)],
        ]);
        assert_eq!(got, [true, false, false, false, false, true, false, false]);
    }
}
