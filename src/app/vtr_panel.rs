//! The virtual test run panel: runs the protocol's sweep against the dense room cloud on a
//! named background thread, animates it (timeline scrubber, play and pause), lists the
//! collision regions with their angles, the link that hits and what to do, draws them red in
//! the 3D view, each with its number on a plate ([`super::vtr_regions`]); **Show region N**
//! stops the sweep where the C-arm first meets that region and frames it. It holds "Start
//! scan" disabled while a collision stands. An override needs an
//! explicit confirmation and is logged. A run made without a camera that moved since its
//! calibration says so, and its "clear" needs the same explicit confirmation: what only that
//! camera sees was not checked. So does a run made while the triangulation kept leaving a camera
//! out ([`super::camera_use`]): that camera disagrees with the others, and its depth points in
//! the cloud may be misplaced.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, TryRecvError, sync_channel};
use std::time::Instant;

use super::camera_use::doubted_text;
use super::vtr_regions::{REGION_LIST_MAX_H, draw_regions, frame_box, region_card};
use crate::carm::protocol::Protocol;
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;
use crate::render3d::Scene;
use crate::render3d::view::Label3d;
use crate::vtr::{Verdict, VtrConfig, VtrResult, protocol_trajectory};

/// The layer of the collision voxels.
pub const COLLISION_LAYER: &str = "40-vtr-collisions";

/// A finished test run.
#[derive(Clone, Debug)]
pub struct VtrOutcome {
    /// The result.
    pub result: VtrResult,
    /// The protocol's trajectory from the start pose.
    pub trajectory: Vec<(f64, SuiteState)>,
    /// The protocol's name.
    pub protocol: String,
    /// Its physical duration, seconds.
    pub physical_s: f64,
    /// Wall time of the run, milliseconds.
    pub compute_ms: f64,
    /// The cameras whose views the room cloud lacked (moved since calibration).
    pub cameras_left_out: Vec<String>,
    /// The cameras in the cloud that disagreed with the others on the patient's joints when the
    /// run started (each with its share left out): their points may be misplaced.
    pub cameras_doubted: Vec<(String, f64)>,
}

/// What the operator asked for this frame.
#[derive(Clone, Debug, PartialEq)]
pub enum VtrAction {
    /// Nothing.
    None,
    /// Run the test again.
    RunAgain,
    /// Start the scan; `true` when a collision was overridden with confirmation.
    StartScan(bool),
    /// Frame this box (room frame, metres) in the 3D view: a region was asked to be shown.
    Frame(glam::Vec3, glam::Vec3),
}

/// The panel's state.
#[derive(Default)]
pub struct VtrPanel {
    job: Option<Receiver<Result<VtrOutcome, String>>>,
    /// The last finished run.
    pub outcome: Option<VtrOutcome>,
    /// Why the last run failed.
    pub error: Option<String>,
    /// The animation's time, seconds along the protocol.
    pub t_s: f64,
    /// The animation plays.
    pub playing: bool,
    confirm_override: bool,
    /// The operator confirmed a clear run made with a camera left out.
    pub partial_confirmed: bool,
    /// How many runs finished.
    pub runs: usize,
    /// Why "Start scan" is held apart from the run's own outcome (the camera source paused),
    /// set by the console every frame.
    pub held: Option<String>,
    /// The region shown (its id), the sweep stopped at its first contact.
    pub shown: Option<usize>,
}

impl VtrPanel {
    /// Starts a run on a background thread (a running one is superseded); `cameras_left_out`
    /// are the cameras whose views the cloud lacks, `cameras_doubted` those in it that the
    /// triangulation kept leaving out.
    pub fn start(
        &mut self,
        cloud: Arc<PointCloud>,
        suite: Arc<Suite>,
        start: SuiteState,
        protocol: Protocol,
        cameras_left_out: Vec<String>,
        cameras_doubted: Vec<(String, f64)>,
    ) {
        let (tx, rx) = sync_channel(1);
        let spawned = std::thread::Builder::new()
            .name("virtual-test-run".into())
            .spawn(move || {
                let t0 = Instant::now();
                let trajectory = protocol_trajectory(&suite, &start, &protocol);
                let r = crate::vtr::run(&cloud, &suite, &trajectory, &VtrConfig::default())
                    .map(|result| VtrOutcome {
                        result,
                        physical_s: trajectory.last().map_or(0.0, |(t, _)| *t),
                        trajectory,
                        protocol: protocol.name.clone(),
                        compute_ms: t0.elapsed().as_secs_f64() * 1e3,
                        cameras_left_out,
                        cameras_doubted,
                    })
                    .map_err(|e| e.to_string());
                let _ = tx.send(r);
            });
        match spawned {
            Ok(_) => {
                self.job = Some(rx);
                self.error = None;
            }
            Err(e) => self.error = Some(format!("the test run could not start: {e}")),
        }
    }

    /// True while a run is computing.
    pub fn running(&self) -> bool {
        self.job.is_some()
    }

    /// Collects a finished run and draws its regions; returns true when one just finished.
    pub fn poll(&mut self, scene: &mut Scene) -> bool {
        let Some(rx) = &self.job else { return false };
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => return false,
            Err(TryRecvError::Disconnected) => Err("the test run stopped unexpectedly".into()),
        };
        self.job = None;
        self.runs += 1;
        // A confirmation holds for the run it was given for only.
        self.confirm_override = false;
        self.partial_confirmed = false;
        self.shown = None;
        match r {
            Ok(o) => {
                draw_regions(scene, &o.result);
                self.t_s = 0.0;
                self.playing = true;
                self.outcome = Some(o);
            }
            Err(e) => {
                scene.remove(COLLISION_LAYER);
                self.outcome = None;
                self.error = Some(e);
            }
        }
        true
    }

    /// True when the last run found a collision.
    pub fn collision_stands(&self) -> bool {
        self.outcome
            .as_ref()
            .is_some_and(|o| o.result.verdict == Verdict::Collision)
    }

    /// True when the last run is clear.
    pub fn clear(&self) -> bool {
        self.outcome
            .as_ref()
            .is_some_and(|o| o.result.verdict == Verdict::Clear)
    }

    /// True when the last run lacked a camera's view or used one that was in doubt: a clear
    /// verdict then needs the operator's confirmation.
    pub fn partial(&self) -> bool {
        self.outcome
            .as_ref()
            .is_some_and(|o| !o.cameras_left_out.is_empty() || !o.cameras_doubted.is_empty())
    }

    /// Forgets the result (the pose or the room changed).
    pub fn invalidate(&mut self, scene: &mut Scene) {
        self.outcome = None;
        self.partial_confirmed = false;
        self.playing = false;
        self.shown = None;
        scene.remove(COLLISION_LAYER);
    }

    /// Shows collision region `id`: the sweep stops at the time the C-arm first meets it, so
    /// that the 3D view draws the C-arm there; the box to frame, or `None` when the last run has
    /// no such region.
    pub fn show_region(&mut self, id: usize) -> Option<(glam::Vec3, glam::Vec3)> {
        let o = self.outcome.as_ref()?;
        let g = o
            .result
            .regions
            .iter()
            .find(|g| g.id == id && g.confirmed)?;
        self.t_s = g.time_range_s[0];
        self.playing = false;
        self.shown = Some(id);
        Some(frame_box(g))
    }

    /// The numbered plates of the collision regions for the 3D view (none unless the last run
    /// found collisions): red, the one shown amber.
    pub fn region_labels(&self) -> Vec<Label3d> {
        self.outcome
            .as_ref()
            .map(|o| super::vtr_regions::plates(&o.result, self.shown))
            .unwrap_or_default()
    }

    /// Advances the animation; the pose to show, while it plays or is scrubbed.
    pub fn animate(&mut self, dt: f64) -> Option<SuiteState> {
        let o = self.outcome.as_ref()?;
        let end = o.physical_s.max(1e-3);
        if self.playing {
            self.t_s += dt;
            if self.t_s >= end {
                self.t_s = end;
                self.playing = false;
            }
        }
        // At either end of a sweep that stopped, the C-arm itself is what to see; a region
        // shown keeps its ghost even there (one first met at the sweep's end).
        if self.shown.is_none() && !self.playing && (self.t_s <= 0.0 || self.t_s >= end) {
            return None;
        }
        crate::vtr::trajectory::state_at(&o.trajectory, self.t_s)
    }

    /// The panel. `can_scan` is false while the C-arm is not in position.
    pub fn ui(&mut self, ui: &mut egui::Ui, can_scan: bool) -> VtrAction {
        let mut action = VtrAction::None;
        if self.running() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("Virtual test run…");
            });
        }
        if let Some(e) = &self.error {
            ui.colored_label(egui::Color32::from_rgb(235, 90, 80), e);
        }
        match &self.outcome {
            None if !self.running() => {
                ui.label(egui::RichText::new("Runs when the C-arm arrives at the target").weak());
            }
            None => {}
            Some(o) => {
                let r = &o.result;
                let (color, text) = match r.verdict {
                    Verdict::Clear => (
                        egui::Color32::from_rgb(90, 200, 110),
                        format!("Clear: no collision in the {} sweep", o.protocol),
                    ),
                    Verdict::Collision => (
                        egui::Color32::from_rgb(235, 90, 80),
                        format!(
                            "{} in the {} sweep",
                            crate::util::count(
                                r.regions.iter().filter(|g| g.confirmed).count(),
                                "collision region"
                            ),
                            o.protocol
                        ),
                    ),
                };
                ui.colored_label(color, text);
                if !o.cameras_left_out.is_empty() {
                    ui.colored_label(
                        egui::Color32::from_rgb(240, 180, 60),
                        format!(
                            "Checked without {}: moved since calibration, left out. What only it sees was not checked.",
                            o.cameras_left_out.join(", ")
                        ),
                    );
                }
                if !o.cameras_doubted.is_empty() {
                    ui.colored_label(
                        egui::Color32::from_rgb(240, 180, 60),
                        format!(
                            "Checked with {}: it disagreed with the other cameras on the patient, so its points may be misplaced. Check its view and calibration.",
                            doubted_text(&o.cameras_doubted)
                        ),
                    );
                }
            }
        }
        if self.outcome.is_some() {
            action = self.controls(ui, can_scan);
        }
        if let Some(o) = &self.outcome {
            let r = &o.result;
            let what = if o.physical_s > 0.0 {
                format!("the {:.0} s rotation", o.physical_s)
            } else {
                "a fixed view (no rotation)".to_owned()
            };
            ui.label(
                egui::RichText::new(format!("computed in {:.0} ms for {what}", o.compute_ms))
                    .small()
                    .weak(),
            );
            let mut asked = None;
            if let Some((t, angle)) = r.first_collision {
                ui.horizontal_wrapped(|ui| {
                    ui.label(match angle {
                        Some(a) => format!("First contact at {t:.1} s, propeller {a:.0}°"),
                        None => format!("First contact at {t:.1} s"),
                    });
                    // The region met first, one click away.
                    let first = r
                        .regions
                        .iter()
                        .filter(|g| g.confirmed)
                        .min_by(|a, b| a.time_range_s[0].total_cmp(&b.time_range_s[0]));
                    if let Some(g) = first
                        && ui
                            .link(format!("(region {})", g.id + 1))
                            .on_hover_text("Show the C-arm where it first meets the room")
                            .clicked()
                    {
                        asked = Some(g.id);
                    }
                });
            }
            let end = o.physical_s.max(1e-3);
            if o.physical_s > 0.0 {
                ui.horizontal(|ui| {
                    let label = if self.playing { "Pause" } else { "Play" };
                    if ui
                        .button(label)
                        .on_hover_text("Play or pause the animated sweep")
                        .clicked()
                    {
                        if !self.playing && self.t_s >= end {
                            self.t_s = 0.0;
                        }
                        self.playing = !self.playing;
                        self.shown = None;
                    }
                    let mut t = self.t_s;
                    if ui
                        .add(
                            egui::Slider::new(&mut t, 0.0..=end)
                                .suffix(" s")
                                // Shown to 0.1 s; the value is not rounded (a rounded value
                                // would count as a change and leave a region shown).
                                .custom_formatter(|v, _| format!("{v:.1}"))
                                .text("Sweep time"),
                        )
                        .changed()
                    {
                        self.t_s = t;
                        self.playing = false;
                        self.shown = None;
                    }
                });
                // Where along the sweep it is tight, and the regions' stretches: a click or a
                // drag shows the C-arm there.
                if let Some(t) = super::vtr_timeline::timeline(
                    ui,
                    r,
                    end,
                    self.t_s,
                    self.shown,
                    crate::vtr::VtrConfig::default().margin_m,
                ) {
                    self.t_s = t;
                    self.playing = false;
                    self.shown = None;
                }
            }
            // The regions in a list of their own, a few at a time (eight of them once ran the
            // panel far past the window's bottom).
            egui::ScrollArea::vertical()
                .id_salt("vtr-regions")
                .max_height(REGION_LIST_MAX_H)
                .show(ui, |ui| {
                    for g in r.regions.iter().filter(|g| g.confirmed) {
                        if region_card(ui, g, self.shown == Some(g.id)) {
                            asked = Some(g.id);
                        }
                    }
                });
            if let Some((min, max)) = asked.and_then(|id| self.show_region(id)) {
                action = VtrAction::Frame(min, max);
            }
        }
        if self.outcome.is_none() {
            action = self.controls(ui, can_scan);
        }
        action
    }

    /// "Run test again", "Start scan" and the override: right under the verdict, so that they
    /// stay in sight above the details and the list of regions.
    fn controls(&mut self, ui: &mut egui::Ui, can_scan: bool) -> VtrAction {
        let mut action = VtrAction::None;
        ui.horizontal(|ui| {
            if ui
                .add_enabled(!self.running(), egui::Button::new("Run test again"))
                .on_hover_text("Run the virtual test run again on the newest room cloud (R)")
                .clicked()
            {
                action = VtrAction::RunAgain;
            }
        });
        let clear = self.clear();
        let partial = self.partial();
        let scan = ui
            .add_enabled(
                can_scan
                    && clear
                    && (!partial || self.partial_confirmed)
                    && !self.running()
                    && self.held.is_none(),
                egui::Button::new(egui::RichText::new("Start scan").strong()),
            )
            .on_hover_text("Send the protocol's rotation to the C-arm")
            .on_disabled_hover_text(match &self.held {
                Some(why) => format!("Held: {why}"),
                None if !can_scan => "The C-arm is not at the target".into(),
                None if clear && partial => {
                    "The test run lacked a camera or used one in doubt: confirm below".into()
                }
                None => "Disabled while a collision stands or the test run has not run".into(),
            });
        if can_scan && let Some(why) = &self.held {
            ui.colored_label(
                egui::Color32::from_rgb(230, 180, 60),
                format!("Start scan is held: {why}"),
            );
        }
        if scan.clicked() {
            action = VtrAction::StartScan(false);
        }
        if can_scan && clear && partial {
            let lacked = self
                .outcome
                .as_ref()
                .is_some_and(|o| !o.cameras_left_out.is_empty());
            ui.checkbox(
                &mut self.partial_confirmed,
                if lacked {
                    "I have checked what the left-out camera sees: the scan may start"
                } else {
                    "I have checked the camera in doubt: the scan may start"
                },
            );
        }
        if can_scan && self.collision_stands() {
            ui.checkbox(
                &mut self.confirm_override,
                "I have checked the room: override the collision warning",
            );
            // Not while a re-run computes (the override is of the outcome shown) or a hold
            // stands.
            let ready = self.confirm_override && !self.running() && self.held.is_none();
            if ui
                .add_enabled(ready, egui::Button::new("Start scan despite the warning"))
                .on_hover_text("Logged: the operator overrode the virtual test run")
                .on_disabled_hover_text(if self.running() {
                    "The test run is running again: its new outcome first"
                } else if self.held.is_some() {
                    "Start scan is held (above)"
                } else {
                    "Tick the box above first"
                })
                .clicked()
            {
                action = VtrAction::StartScan(true);
                self.confirm_override = false;
            }
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::super::vtr_regions::SHOW_SIDE_M;
    use super::*;

    fn state(propeller_deg: f64, table_z_m: f64) -> SuiteState {
        SuiteState {
            carm: vec![propeller_deg.to_radians(), 1.2],
            table: vec![table_z_m],
        }
    }

    /// A panel holding a head spin's run (8 s, propeller -100° to 100°) with one region, first
    /// met at `first_s`.
    fn panel_with_a_region(first_s: f64, confirmed: bool) -> VtrPanel {
        let region = crate::vtr::Region {
            id: 0,
            centroid_m: [0.3, 0.1, 0.8],
            min_m: [0.25, 0.0, 0.75],
            max_m: [0.35, 0.2, 0.85],
            voxels: 40,
            time_range_s: [first_s, 8.0],
            angle_range_deg: Some([-100.0 + 25.0 * first_s, 100.0]),
            links: vec!["detector".into()],
            confirmed,
            exact_distance_m: 0.01,
            suggestion: String::new(),
            what: Default::default(),
            piece_boxes_m: Vec::new(),
        };
        let result = VtrResult {
            verdict: Verdict::Collision,
            regions: vec![region],
            steps: Vec::new(),
            first_collision: Some((first_s, None)),
            hit_voxels: Vec::new(),
            obstacle_voxels: 0,
            carm_points_removed: 0,
            warnings: Vec::new(),
            voxel_m: [0.01; 3],
            timings: Default::default(),
        };
        VtrPanel {
            outcome: Some(VtrOutcome {
                result,
                trajectory: vec![(0.0, state(-100.0, 0.8)), (8.0, state(100.0, 0.8))],
                protocol: "head-cbct-200".into(),
                physical_s: 8.0,
                compute_ms: 1.0,
                cameras_left_out: Vec::new(),
                cameras_doubted: Vec::new(),
            }),
            playing: true,
            ..VtrPanel::default()
        }
    }

    #[test]
    fn a_region_shown_stops_the_sweep_at_its_first_contact_even_at_the_end() {
        let deg = |s: Option<SuiteState>| s.map(|s| s.carm[0].to_degrees());
        let mut p = panel_with_a_region(2.0, true);
        let (min, max) = p.show_region(0).expect("the region is there");
        assert!(!p.playing);
        assert_eq!(p.shown, Some(0));
        assert!(
            (max - min).min_element() >= SHOW_SIDE_M - 1e-6,
            "framed with room around"
        );
        let at = deg(p.animate(0.1)).unwrap();
        assert!((at + 50.0).abs() < 1e-9, "2 s into the spin: {at}");
        assert_eq!(p.t_s, 2.0, "a stopped sweep does not run on");
        // One first met at the sweep's very end keeps its ghost there.
        let mut p = panel_with_a_region(8.0, true);
        p.show_region(0).unwrap();
        assert!((deg(p.animate(0.1)).unwrap() - 100.0).abs() < 1e-9);
        // Unshown, a sweep that has ended shows the C-arm itself (no pose).
        p.shown = None;
        assert!(p.animate(0.1).is_none());
        // A region the exact check did not confirm is not listed, and not shown.
        let mut p = panel_with_a_region(2.0, false);
        assert!(p.show_region(0).is_none());
        assert!(p.region_labels().is_empty());
        assert!(p.playing, "nothing changed");
    }
}
