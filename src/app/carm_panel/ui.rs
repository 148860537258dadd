//! The C-arm panel's drawing: the system and its link, the protocol, the target's reachability
//! and approach, "Move to target" with its progress, Stop, and the joints.

use super::{CArmPanel, MoveStatus, TARGET_RADIUS_HINT};
use crate::carm::driver::CArmDriver;
use crate::vtr::approach::Order;

impl CArmPanel {
    /// The panel.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let s = self.driver.state();
        ui.label(format!(
            "{} via {}",
            self.suite.carm.name,
            self.driver.describe()
        ));
        let (state_text, color) = match &s.fault {
            Some(f) if f.starts_with("link") => (f.clone(), egui::Color32::from_rgb(235, 90, 80)),
            _ if s.moving => ("Moving".to_owned(), egui::Color32::from_rgb(90, 170, 240)),
            // The driver reports every stop as the operator's.
            Some(_) if self.console_stop => (
                "Idle (stopped by the console)".to_owned(),
                egui::Color32::from_rgb(230, 180, 60),
            ),
            Some(f) => (format!("Idle ({f})"), egui::Color32::from_rgb(230, 180, 60)),
            None => ("Idle".to_owned(), ui.visuals().text_color()),
        };
        ui.colored_label(color, state_text);
        egui::ComboBox::from_label("Protocol")
            .selected_text(self.protocol.clone())
            .show_ui(ui, |ui| {
                let names: Vec<(String, String)> = self
                    .protocols
                    .iter()
                    .map(|p| (p.name.clone(), p.description.clone()))
                    .collect();
                for (n, d) in names {
                    if ui
                        .selectable_value(&mut self.protocol, n.clone(), &n)
                        .on_hover_text(d)
                        .changed()
                    {
                        self.replan();
                    }
                }
            });
        if let Some(t) = &self.target {
            ui.label(format!("Target: {}", t.label))
                .on_hover_text(TARGET_RADIUS_HINT);
        } else {
            ui.label(egui::RichText::new("No target: pick a region on the body map").weak());
        }
        if let Some((ok, text)) = self.reachability() {
            // Within the joints' reach, in green; dimmed while the move stands refused, so that
            // "Reachable" is not read as the answer to "Not sent: ...".
            let c = if ok && matches!(self.status, MoveStatus::Refused(_)) {
                ui.visuals().weak_text_color()
            } else if ok {
                egui::Color32::from_rgb(110, 200, 120)
            } else {
                egui::Color32::from_rgb(235, 90, 80)
            };
            ui.colored_label(c, text);
        }
        if let Some(note) = self.approach_note() {
            let c = if self.clear_plan().is_none_or(|a| a.clear_of_table) {
                ui.visuals().weak_text_color()
            } else {
                egui::Color32::from_rgb(230, 180, 60)
            };
            ui.colored_label(c, note);
        }
        ui.horizontal(|ui| {
            // Not while a move runs, nor while one sent is not yet reported by the controller.
            let can_move = matches!(self.plan, Some(Ok(_)))
                && !self.is_moving()
                && self.hold.is_none()
                && !self.is_checking();
            let disabled_why = match &self.hold {
                Some(why) => format!("Held: {why}"),
                None if self.is_checking() => "The route is being checked".to_owned(),
                None => "Pick a reachable target first".to_owned(),
            };
            if ui
                .add_enabled(can_move, egui::Button::new("Move to target"))
                .on_hover_text("Move the C-arm (and the table if needed) so the isocenter is on the target. No X-ray.")
                .on_disabled_hover_text(disabled_why)
                .clicked()
            {
                self.move_to_target();
            }
            let stop = egui::Button::new(egui::RichText::new("Stop").strong().color(egui::Color32::WHITE)).fill(egui::Color32::from_rgb(170, 40, 40));
            if ui.add(stop).on_hover_text("Stop all motion now (Esc)").clicked() {
                self.stop();
            }
        });
        match &self.status {
            MoveStatus::Moving {
                start_distance_m, ..
            } => {
                let d = self.distance_to_target().unwrap_or(0.0);
                let frac = if *start_distance_m > 1e-6 {
                    (1.0 - d / start_distance_m).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                ui.add(
                    egui::ProgressBar::new(frac as f32).text(format!("{:.0} mm to go", d * 1000.0)),
                );
                if let Some((order, _)) = self
                    .last_route
                    .as_ref()
                    .filter(|(o, _)| *o != Order::Together)
                {
                    ui.label(egui::RichText::new(format!("Moving {}", order.describe())).weak());
                }
                if let Some(planned) = self.went_another_way() {
                    ui.colored_label(
                        egui::Color32::from_rgb(230, 180, 60),
                        format!(
                            "Another way than planned: the planned one ({planned}) would meet the room as the cameras see it"
                        ),
                    );
                }
            }
            MoveStatus::Arrived => {
                let d = self.distance_to_target().unwrap_or(0.0);
                ui.colored_label(
                    egui::Color32::from_rgb(110, 200, 120),
                    format!("In position ({:.1} mm)", d * 1000.0),
                );
                // A fixed line, without figures or a hover text: what is on screen does not depend
                // on how many framesets the watch has seen, nor on where the pointer rests.
                if self.watching_patient && !s.moving {
                    ui.label(egui::RichText::new("Watching the patient for movement").weak());
                }
            }
            MoveStatus::Stopped(why) => {
                ui.colored_label(
                    egui::Color32::from_rgb(230, 180, 60),
                    format!("Stopped: {why}"),
                );
            }
            MoveStatus::Refused(why) => {
                ui.colored_label(egui::Color32::from_rgb(235, 90, 80), why);
            }
            MoveStatus::OffTarget(why) => {
                ui.colored_label(
                    egui::Color32::from_rgb(230, 180, 60),
                    format!("Off target: {why}"),
                );
            }
            MoveStatus::Checking => {
                // Wrapped: a line that does not wrap would widen the side panel for good.
                let text = match self.other_ways_checked() {
                    Some((k, n)) => format!(
                        "The planned way would meet the room: checking another way to the target ({k} of {n}); nothing moves yet"
                    ),
                    None => "Checking the route against the room; nothing moves yet".to_owned(),
                };
                ui.horizontal_wrapped(|ui| {
                    ui.spinner();
                    ui.label(text);
                });
            }
            MoveStatus::Idle => {}
        }
        if self.refused_at().is_some() {
            let nothing_moved = matches!(self.status, MoveStatus::Refused(_));
            ui.label(
                egui::RichText::new(format!(
                    "In the 3D view, red: what the route would meet first; translucent: the C-arm and the table where they would be then.{}",
                    if nothing_moved { " Nothing moved." } else { "" }
                ))
                .weak(),
            );
        }
        if let Some(why) = &self.hold {
            ui.colored_label(
                egui::Color32::from_rgb(230, 180, 60),
                format!("Move held: {why}"),
            );
        }
        // Where the hold is read; once ticked, the box moves under Controller link.
        if self.unconfirmed_room().is_some() {
            self.room_ui(ui);
        }
        egui::CollapsingHeader::new("Joints").show(ui, |ui| {
            egui::Grid::new("carm-joints").striped(true).show(ui, |ui| {
                for (l, v) in self.driver.joints().to_vec().iter().zip(&s.positions) {
                    ui.label(&l.name);
                    let angular = self.suite.joint(&l.name).is_some_and(|j| j.is_angular());
                    ui.label(if angular {
                        format!("{:7.1}°", v.to_degrees())
                    } else {
                        format!("{:7.1} cm", v * 100.0)
                    });
                    ui.end_row();
                }
            });
        });
        self.link_ui(ui);
    }
}
