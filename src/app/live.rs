//! The live input of the console: the perception worker, the camera tiles, and the room cloud in
//! the 3D view; and the source panel (scenario, seed, play/pause, scenario controls).

use std::sync::Arc;

use super::carm_panel::CArmPanel;
use super::source::{Command, Pipeline, SimInfo, Snapshot, SourceSpec, Worker};
use super::tiles::Tiles;
use crate::carm::system::SuiteState;
use crate::render3d::{Scene, primitives};

/// The layer of the fused room cloud.
pub const CLOUD_LAYER: &str = "10-cloud";

/// The live input.
pub struct LiveInput {
    worker: Worker,
    /// The simulated source's facts, when it is one.
    pub sim: Option<SimInfo>,
    /// The camera tiles.
    pub tiles: Tiles,
    latest: Option<Arc<Snapshot>>,
    shown: Option<u64>,
    sent_state: Option<SuiteState>,
    /// Which equipment is in the room (scenario control).
    pub equipment_on: Vec<bool>,
    paused: bool,
    /// The operator paused (`true`) or resumed the cameras, and the messages have not said it.
    pause_toggled: Option<bool>,
    /// The source it was opened from.
    pub spec: SourceSpec,
    /// The tiles' overlays of the newest snapshot (detections and reprojections).
    pub overlays: Vec<Vec<super::tiles::Overlay>>,
    sent_generation: u64,
    received_at: Option<std::time::Instant>,
    recalibration_asked: Option<String>,
    recalibrated_seen: u64,
    recalibrated_new: Option<Arc<super::recalibrate::Outcome>>,
    /// Recalibrations that put a new pose in use.
    pub recalibrations: u64,
    notice: Option<String>,
}

impl LiveInput {
    /// Opens a source; `inline` runs the pipeline on the UI thread (scripted tests).
    pub fn open(spec: SourceSpec, inline: bool) -> Result<Self, String> {
        let pipeline = Pipeline::open(&spec)?;
        let sim = pipeline.sim_info();
        let notice = pipeline.notice.clone();
        let worker = if inline {
            Worker::inline(pipeline)
        } else {
            Worker::threaded(pipeline)?
        };
        let equipment_on = sim
            .as_ref()
            .map(|s| vec![true; s.equipment.len()])
            .unwrap_or_default();
        Ok(Self {
            worker,
            sim,
            tiles: Tiles::default(),
            latest: None,
            shown: None,
            sent_state: None,
            equipment_on,
            paused: false,
            spec,
            overlays: Vec::new(),
            sent_generation: 0,
            received_at: None,
            recalibration_asked: None,
            recalibrated_seen: 0,
            recalibrated_new: None,
            pause_toggled: None,
            recalibrations: 0,
            notice,
        })
    }

    /// What the operator must know about the source as it opened (a recording read only in
    /// part: [`super::source::recording_notice`]).
    pub fn notice(&self) -> Option<&str> {
        self.notice.as_deref()
    }

    /// A C-arm panel for the simulated source's C-arm, at the scenario's start.
    pub fn carm_panel(&self) -> Option<CArmPanel> {
        let s = self.sim.as_ref()?;
        Some(CArmPanel::with_state(
            s.suite.clone(),
            s.initial_state.clone(),
        ))
    }

    /// The newest snapshot.
    pub fn latest(&self) -> Option<&Arc<Snapshot>> {
        self.latest.as_ref()
    }

    /// A label for the status bar.
    pub fn label(&self) -> &str {
        &self.worker.label
    }

    /// Runs one UI frame's worth: feeds the C-arm's state, takes the newest snapshot, updates the
    /// cloud layer and the tiles. Returns true when a new snapshot arrived.
    pub fn tick(
        &mut self,
        ctx: &egui::Context,
        scene: &mut Scene,
        state: Option<SuiteState>,
    ) -> bool {
        if let Some(s) = state
            && self.sent_state.as_ref() != Some(&s)
        {
            // Not sent (the worker far behind): sent again on the next frame, so that the
            // snapshots' generation and the console's never part for good.
            if self.worker.send(Command::SetState(s.clone())) {
                self.sent_state = Some(s);
                self.sent_generation += 1;
            }
        }
        self.worker.wake(ctx);
        self.worker.tick();
        let Some(snap) = self.worker.latest() else {
            return false;
        };
        let index = snap.frameset.index;
        let fresh = self.shown != Some(index)
            || self.latest.as_ref().is_none_or(|l| !Arc::ptr_eq(l, &snap));
        if fresh {
            scene.set(CLOUD_LAYER, primitives::cloud_points(&snap.cloud));
            self.tiles.update(ctx, &snap.frameset);
            super::patient::update_scene(scene, snap.patient.as_deref());
            let names: Vec<String> = snap
                .frameset
                .views
                .iter()
                .map(|v| v.camera.clone())
                .collect();
            self.overlays = snap
                .patient
                .as_deref()
                .map(|p| super::patient::overlays(p, &names))
                .unwrap_or_default();
            if let Some((n, outcome)) = &snap.recalibrated
                && *n > self.recalibrated_seen
            {
                self.recalibrated_seen = *n;
                self.recalibration_asked = None;
                self.recalibrations += u64::from(outcome.result.is_ok());
                self.recalibrated_new = Some(outcome.clone());
            }
            self.shown = Some(index);
            self.latest = Some(snap);
            self.received_at = Some(std::time::Instant::now());
        }
        fresh
    }

    /// The newest snapshot, when it was made after every scene change sent so far (the C-arm's
    /// pose and the equipment are as the console knows them).
    pub fn in_sync(&self) -> Option<&Arc<Snapshot>> {
        self.latest
            .as_ref()
            .filter(|s| s.generation == self.sent_generation)
    }

    /// Recalibrates `camera` on the markers it sees now (its tile's button): the worker fits
    /// its pose over the next framesets and puts it in use, or says why not.
    pub fn recalibrate(&mut self, camera: &str) {
        if self.worker.send(Command::Recalibrate(camera.to_owned())) {
            self.recalibration_asked = Some(camera.to_owned());
        }
    }

    /// The camera being recalibrated: asked for and not yet ended.
    pub fn recalibrating(&self) -> Option<String> {
        self.recalibration_asked
            .clone()
            .or_else(|| self.latest.as_ref().and_then(|s| s.recalibrating.clone()))
    }

    /// A recalibration's end that was not reported yet (each is taken once).
    pub fn take_recalibrated(&mut self) -> Option<Arc<super::recalibrate::Outcome>> {
        self.recalibrated_new.take()
    }

    /// Sends a command to the worker; false when it was not taken (the worker far behind).
    pub fn send(&self, cmd: Command) -> bool {
        self.worker.send(cmd)
    }

    /// Pauses or resumes the cameras (unchanged when the worker did not take the command), as
    /// the operator asks: the messages say it ([`Self::take_pause_toggled`]).
    pub fn toggle_pause(&mut self) {
        if self.worker.send(Command::Pause(!self.paused)) {
            self.paused = !self.paused;
            self.pause_toggled = Some(self.paused);
        }
    }

    /// The operator's last pause (`true`) or resume, once, for the messages and the event log:
    /// a move or scan run held afterwards was held for it.
    pub fn take_pause_toggled(&mut self) -> Option<bool> {
        self.pause_toggled.take()
    }

    /// Resumes the cameras (nothing happens when they run).
    pub fn play(&mut self) {
        if self.paused {
            self.toggle_pause();
        }
    }

    /// True while the source is paused (or held on a frame).
    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Holds the source on frame `index`: it jumps there and stays paused, the pipeline running
    /// on that frame again each tick (Play resumes from it). A review of one moment, and what
    /// the screenshot tests use so that the tiles' sensor noise does not depend on how many
    /// frames a background test run took.
    pub fn hold_frame(&mut self, index: u64) {
        if self.worker.send(Command::Pause(true)) {
            self.paused = true;
        }
        self.worker.send(Command::Seek(index));
    }

    /// How long the source has sent nothing new, seconds (None while paused, or before its
    /// first snapshot).
    pub fn silent_for_s(&self) -> Option<f64> {
        if self.paused {
            return None;
        }
        self.received_at.map(|at| at.elapsed().as_secs_f64())
    }

    /// The status bar's view of the source: stage times, and a warning when the newest snapshot
    /// is older than two seconds (a stale source), a camera has moved since calibration, or
    /// there is no patient model.
    pub fn source_status(&self) -> super::status::SourceStatus {
        let mut out = super::status::SourceStatus::default();
        let Some(s) = &self.latest else {
            out.warning = Some("no frames from the source yet".into());
            return out;
        };
        let t = &s.timings;
        out.stages = format!("source {:.0} ms · cloud {:.0} ms", t.source_ms, t.cloud_ms);
        if let Some(p) = t.patient {
            out.stages.push_str(&format!(
                " · keypoints {:.0} ms · 3D {:.1} ms · body {:.1} ms · depth {:.1} ms",
                p.detect_ms,
                p.triangulate_ms + p.temporal_ms,
                p.body_ms,
                p.depth_refine_ms
            ));
        }
        let age = self
            .received_at
            .map_or(0.0, |at| at.elapsed().as_secs_f64());
        let moved = s
            .camera_checks
            .iter()
            .find(|c| c.verdict == crate::calib::watch::Verdict::Moved);
        if !self.paused && age > 2.0 {
            out.warning = Some(format!("source stale: no new frames for {age:.0} s"));
        } else if let Some(c) = moved {
            out.warning = Some(c.message());
        } else if let Some(e) = &s.patient_error {
            out.warning = Some(e.clone());
        }
        out
    }

    /// Removes or restores a piece of equipment (simulated sources).
    pub fn set_equipment(&mut self, index: usize, on: bool) {
        if let Some(e) = self.equipment_on.get_mut(index)
            && self.worker.send(Command::SetEquipment(index, on))
        {
            *e = on;
            self.sent_generation += 1;
        }
    }

    /// The source panel.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        ui.label(self.worker.label.clone());
        if let Some(s) = &self.latest {
            let t = &s.timings;
            ui.label(
                egui::RichText::new(format!(
                    "frame {} · {} points · render {:.0} ms · cloud {:.0} ms{}",
                    s.frameset.index,
                    s.cloud.len(),
                    t.source_ms,
                    t.cloud_ms,
                    t.patient
                        .map(|p| format!(
                            " · keypoints {:.0} ms · 3D + body {:.1} ms",
                            p.detect_ms,
                            p.triangulate_ms + p.temporal_ms + p.body_ms
                        ))
                        .unwrap_or_default()
                ))
                .small()
                .weak(),
            );
        }
        ui.horizontal(|ui| {
            let label = if self.paused { "Play" } else { "Pause" };
            if ui
                .button(label)
                .on_hover_text("Pause or resume the cameras (Space)")
                .clicked()
            {
                self.toggle_pause();
            }
        });
        if let Some(sim) = &self.sim {
            if !sim.equipment.is_empty() {
                ui.label(egui::RichText::new("Equipment in the room").small());
            }
            let names = sim.equipment.clone();
            for (i, name) in names.iter().enumerate() {
                let mut on = self.equipment_on.get(i).copied().unwrap_or(true);
                if ui
                    .checkbox(&mut on, name.as_str())
                    .on_hover_text("Scenario control: take it out of the room or bring it back")
                    .changed()
                {
                    self.set_equipment(i, on);
                }
            }
            if ui
                .button("Knock cam1")
                .on_hover_text(
                    "Scenario control: turn camera cam1 by 2° while its calibration stays; the \
                     console should catch it within two seconds",
                )
                .clicked()
            {
                self.nudge_camera(1, 2.0);
            }
        }
    }

    /// Knocks a simulated camera (a scenario control).
    pub fn nudge_camera(&mut self, index: usize, yaw_deg: f64) {
        if self.worker.send(Command::NudgeCamera(index, yaw_deg)) {
            self.sent_generation += 1;
        }
    }
}
