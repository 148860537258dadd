//! The console's menu bar (File, View, Source) and its left panel (the source, the C-arm, the
//! patient model, the layers and the view), drawn for [`ConsoleApp`]. Split from the app's
//! module, which keeps its state, its set-up and its frame.

use super::*;

impl ConsoleApp {
    /// The menu bar: File, View and Source, and the console's name.
    pub(super) fn top_bar(&mut self, ui: &mut egui::Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui
                    .button("Open point cloud…")
                    .on_hover_text("Ctrl+O: a PLY file in the room frame, metres")
                    .clicked()
                {
                    self.pick_cloud();
                    ui.close();
                }
                if ui
                    .add_enabled(self.live.is_some(), egui::Button::new("Save calibration…"))
                    .on_hover_text(
                        "The cameras' poses in use (a recalibrated camera's new one) as cameras.toml, \
                         the format `autocbct calibrate` writes",
                    )
                    .clicked()
                {
                    self.save_calibration();
                    ui.close();
                }
                ui.separator();
                if ui.button("Quit").clicked() {
                    ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
            ui.menu_button("View", |ui| {
                for preset in ViewPreset::ALL {
                    if ui.button(preset.label()).clicked() {
                        self.viewport.apply_preset(preset);
                        ui.close();
                    }
                }
            });
            ui.menu_button("Source", |ui| {
                let at_rest = !self.carm.as_ref().is_some_and(|c| c.is_moving());
                const HELD: &str = "Not while the C-arm moves: its watch needs the cameras it began with";
                for name in crate::sim::scenario::list() {
                    if ui
                        .add_enabled(
                            at_rest,
                            egui::Button::new(format!("Simulated suite: {name}")),
                        )
                        .on_hover_text("The built-in simulated angio suite with this scenario")
                        .on_disabled_hover_text(HELD)
                        .clicked()
                    {
                        self.open_source(
                            source::SourceSpec::Sim {
                                scenario: name.clone(),
                                seed: crate::sim::Scenario::by_name_or_path(&name)
                                    .map_or(1, |s| s.seed),
                            },
                            false,
                        );
                        ui.close();
                    }
                }
                ui.separator();
                if ui
                    .add_enabled(at_rest, egui::Button::new("Open recording…"))
                    .on_hover_text("An MCAP recording with calibrated cameras")
                    .on_disabled_hover_text(HELD)
                    .clicked()
                {
                    self.pick_recording();
                    ui.close();
                }
            });
            ui.separator();
            ui.strong("AutoCBCT");
            ui.label(egui::RichText::new("operator console").weak());
        });
    }

    /// Asks for an MCAP recording and opens it as the source.
    pub(super) fn pick_recording(&mut self) {
        if let Some(path) = self
            .picker
            .pick_file("Open recording", &[("MCAP recording", &["mcap"])])
        {
            self.open_source(
                source::SourceSpec::Recording {
                    path,
                    calibration: None,
                },
                false,
            );
        }
    }

    /// Asks for a PLY point cloud and opens it.
    pub(super) fn pick_cloud(&mut self) {
        if let Some(path) = self
            .picker
            .pick_file("Open point cloud", &[("PLY point cloud", &["ply"])])
        {
            self.open_cloud(&path);
        }
    }

    /// The left panel: the source, the C-arm, the patient model, the layers and the view.
    pub(super) fn workflow_panel(&mut self, ui: &mut egui::Ui) {
        ui.heading("Source");
        match &mut self.live {
            Some(l) => l.ui(ui),
            None => {
                ui.colored_label(RED, NO_SOURCE);
                if let Some(e) = &self.source_error {
                    ui.label(e.as_str());
                }
                ui.label(egui::RichText::new(NO_SOURCE_HINT).weak());
                if ui.button("Open recording…").clicked() {
                    self.pick_recording();
                }
            }
        }
        ui.separator();
        ui.heading("C-arm");
        match &mut self.carm {
            Some(c) => c.ui(ui),
            None => {
                ui.colored_label(
                    egui::Color32::from_rgb(235, 90, 80),
                    "No C-arm model loaded",
                );
            }
        }
        ui.separator();
        ui.heading("Patient model");
        if let Some(l) = &self.live {
            live_patient_ui(ui, l);
            let check = self.patient_position();
            if let Some(a) = super::patient_position::ui(ui, check.as_ref()) {
                self.position_action(a);
            }
        } else {
            match &mut self.body {
                Some(b) => b.ui(ui),
                None => {
                    ui.colored_label(egui::Color32::from_rgb(235, 90, 80), "No body model loaded");
                }
            }
        }
        if let Some(c) = &self.cloud {
            ui.separator();
            ui.heading("Point cloud");
            ui.label(format!("{} points", c.points));
            ui.label(
                egui::RichText::new(
                    c.path
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                )
                .monospace(),
            );
        }
        ui.separator();
        egui::CollapsingHeader::new(egui::RichText::new("Layers").heading())
            .default_open(self.live.is_none())
            .show(ui, |ui| {
                for (label, prefix) in LAYER_GROUPS {
                    let members: Vec<(String, bool)> = self
                        .scene
                        .layers()
                        .filter(|(n, _)| n.starts_with(prefix))
                        .map(|(n, l)| (n.to_owned(), l.visible))
                        .collect();
                    if members.is_empty() {
                        continue;
                    }
                    let mut visible = members.iter().any(|(_, v)| *v);
                    if ui
                        .checkbox(&mut visible, *label)
                        .on_hover_text(format!("{} layer(s)", members.len()))
                        .changed()
                    {
                        for (n, _) in &members {
                            self.scene.set_visible(n, visible);
                        }
                    }
                }
            });
        ui.separator();
        ui.heading("View");
        ui.horizontal_wrapped(|ui| {
            for preset in ViewPreset::ALL {
                if ui.button(preset.label()).clicked() {
                    self.viewport.apply_preset(preset);
                }
            }
        });
    }
}

/// The console's red, for what stops the work.
const RED: egui::Color32 = egui::Color32::from_rgb(235, 90, 80);

/// What the console says without a camera source.
const NO_SOURCE: &str =
    "No camera source: the room and the patient are not watched, and no move can be checked";

/// Where a source is opened.
const NO_SOURCE_HINT: &str = "Open a recording, or a simulated suite from the Source menu.";

/// Over the 3D view when the source asked for could not be opened: that there is none and why,
/// at the top of the view, so that the room drawn under it is not taken for a watched one.
pub(super) fn no_source_banner(ui: &egui::Ui, why: &str) {
    let rect = ui.max_rect().shrink(16.0);
    let text = format!("{NO_SOURCE}.\n{why}\n{NO_SOURCE_HINT}");
    let galley = ui.painter().layout(
        text,
        egui::FontId::proportional(15.0),
        egui::Color32::WHITE,
        (rect.width() - 24.0).min(640.0),
    );
    let size = galley.size() + egui::vec2(24.0, 18.0);
    let frame =
        egui::Rect::from_min_size(egui::pos2(rect.center().x - size.x / 2.0, rect.top()), size);
    let painter = ui.painter();
    painter.rect_filled(
        frame,
        6.0,
        egui::Color32::from_rgba_unmultiplied(120, 28, 24, 235),
    );
    painter.rect_stroke(
        frame,
        6.0,
        egui::Stroke::new(1.5, RED),
        egui::StrokeKind::Inside,
    );
    painter.galley(
        frame.min + egui::vec2(12.0, 9.0),
        galley,
        egui::Color32::WHITE,
    );
}

/// The live patient model's state.
fn live_patient_ui(ui: &mut egui::Ui, l: &live::LiveInput) {
    let Some(s) = l.latest() else {
        ui.label(egui::RichText::new("Waiting for the cameras").weak());
        return;
    };
    if let Some(e) = &s.patient_error {
        ui.colored_label(egui::Color32::from_rgb(235, 90, 80), e);
        return;
    }
    let Some(p) = &s.patient else { return };
    let seen = p.joints.iter().filter(|j| j.is_some()).count();
    let tracked = format!("{seen} of 15 joints tracked");
    match p.noise_px {
        Some(n) => {
            ui.label(format!("{tracked} (±{n:.1} px)")).on_hover_text(
                "± the cameras' keypoint noise per axis, estimated from the joints three \
                 cameras see; the triangulation's outlier threshold follows it",
            );
        }
        None => {
            ui.label(tracked);
        }
    }
    match &p.body_error {
        Some(e) => {
            ui.colored_label(egui::Color32::from_rgb(240, 200, 80), e);
        }
        None => {
            ui.label(format!("body fitted, {} targets located", p.targets.len()));
        }
    }
}
