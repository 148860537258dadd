//! The body-map picker: a front view of a body with the targets as click regions. Hovering
//! highlights a region; a click picks it and offers its protocol.
//!
//! The view is anatomical: the patient faces the operator, so the patient's right is on the
//! operator's left (marked R and L). Each region is a real widget with an AccessKit label, so
//! screen readers and the scripted tests find it by name.

use crate::body::RoiId;

/// The protocol that goes with a target.
pub fn protocol_for(id: RoiId) -> &'static str {
    match id {
        RoiId::HeadTop | RoiId::HeadCenter => "head-cbct-200",
        RoiId::Chest => "chest-cbct",
        RoiId::Abdomen => "abdomen-cbct",
        RoiId::RadialArteryLeft | RoiId::RadialArteryRight => "wrist-dsa",
        RoiId::FemoralArteryLeft | RoiId::FemoralArteryRight => "femoral-dsa",
        RoiId::KneeLeft | RoiId::KneeRight => "knee-cbct",
    }
}

/// Where each region sits on the map: centre (fractions of the map's width and height) and
/// radius (fraction of the width). Patient's right = operator's left.
fn place(id: RoiId) -> (f32, f32, f32) {
    match id {
        RoiId::HeadTop => (0.5, 0.035, 0.07),
        RoiId::HeadCenter => (0.5, 0.085, 0.07),
        RoiId::Chest => (0.5, 0.27, 0.12),
        RoiId::Abdomen => (0.5, 0.4, 0.11),
        RoiId::RadialArteryRight => (0.14, 0.5, 0.07),
        RoiId::RadialArteryLeft => (0.86, 0.5, 0.07),
        RoiId::FemoralArteryRight => (0.4, 0.52, 0.065),
        RoiId::FemoralArteryLeft => (0.6, 0.52, 0.065),
        RoiId::KneeRight => (0.4, 0.73, 0.07),
        RoiId::KneeLeft => (0.6, 0.73, 0.07),
    }
}

/// The map's smallest width, points (its height is 1.9 times that).
const MAP_MIN_W: f32 = 110.0;

/// The picker's state.
#[derive(Clone, Debug, Default)]
pub struct BodyMap {
    /// The picked target.
    pub picked: Option<RoiId>,
}

impl BodyMap {
    /// Draws the map; returns the target clicked this frame. `available(id)` says whether the
    /// live patient model has that target located. `compact` draws it at its smallest, to leave
    /// the room below it to a test run's findings.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        available: &dyn Fn(RoiId) -> bool,
        compact: bool,
    ) -> Option<RoiId> {
        let w = if compact {
            MAP_MIN_W
        } else {
            ui.available_width().clamp(MAP_MIN_W, 170.0)
        };
        let h = w * 1.9;
        let (rect, _) = ui.allocate_exact_size(egui::vec2(w, h), egui::Sense::hover());
        let at = |x: f32, y: f32| rect.min + egui::vec2(x * w, y * h);
        let painter = ui.painter_at(rect);
        let skin = egui::Color32::from_gray(95);
        let stroke = egui::Stroke::new(1.0, egui::Color32::from_gray(140));
        // Silhouette: head, neck, torso, arms, legs.
        painter.circle(at(0.5, 0.065), 0.085 * w, skin, stroke);
        painter.rect(
            egui::Rect::from_min_max(at(0.3, 0.15), at(0.7, 0.47)),
            8.0,
            skin,
            stroke,
            egui::StrokeKind::Inside,
        );
        for (x0, x1) in [(0.16, 0.28), (0.72, 0.84)] {
            painter.rect(
                egui::Rect::from_min_max(at(x0, 0.16), at(x1, 0.5)),
                6.0,
                skin,
                stroke,
                egui::StrokeKind::Inside,
            );
        }
        for (x0, x1) in [(0.32, 0.48), (0.52, 0.68)] {
            painter.rect(
                egui::Rect::from_min_max(at(x0, 0.47), at(x1, 0.97)),
                6.0,
                skin,
                stroke,
                egui::StrokeKind::Inside,
            );
        }
        let font = egui::FontId::proportional(12.0);
        painter.text(
            at(0.05, 0.02),
            egui::Align2::LEFT_TOP,
            "R",
            font.clone(),
            egui::Color32::from_gray(200),
        );
        painter.text(
            at(0.95, 0.02),
            egui::Align2::RIGHT_TOP,
            "L",
            font,
            egui::Color32::from_gray(200),
        );
        let mut clicked = None;
        for id in RoiId::ALL {
            let (x, y, r) = place(id);
            let c = at(x, y);
            let radius = r * w;
            let hit = egui::Rect::from_center_size(c, egui::vec2(2.0 * radius, 2.0 * radius));
            let enabled = available(id);
            let resp = ui.interact(
                hit,
                ui.scope_id().with(("roi", id.key())),
                egui::Sense::click(),
            );
            resp.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Button, enabled, id.label()));
            let picked = self.picked == Some(id);
            let (fill, ring) = if picked {
                (egui::Color32::from_rgb(60, 200, 255), egui::Color32::WHITE)
            } else if resp.hovered() && enabled {
                (
                    egui::Color32::from_rgba_unmultiplied(60, 200, 255, 150),
                    egui::Color32::from_rgb(60, 200, 255),
                )
            } else if enabled {
                (
                    egui::Color32::from_rgba_unmultiplied(60, 200, 255, 60),
                    egui::Color32::from_rgb(60, 160, 220),
                )
            } else {
                (
                    egui::Color32::from_rgba_unmultiplied(120, 120, 120, 50),
                    egui::Color32::from_gray(110),
                )
            };
            painter.circle(c, radius * 0.6, fill, egui::Stroke::new(1.5, ring));
            let resp = resp.on_hover_text(if enabled {
                format!("{} — {}", id.label(), protocol_for(id))
            } else {
                format!("{}: not located on the patient yet", id.label())
            });
            if resp.clicked() && enabled {
                self.picked = Some(id);
                clicked = Some(id);
            }
        }
        match self.picked {
            Some(id) => {
                ui.label(egui::RichText::new(id.label()).strong());
                ui.label(
                    egui::RichText::new(format!("protocol {}", protocol_for(id)))
                        .small()
                        .weak(),
                );
            }
            None => {
                ui.label(egui::RichText::new("Click a region to pick the target").weak());
            }
        }
        clicked
    }
}
