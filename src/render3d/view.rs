//! The 3D view as an egui widget: input handling for the orbit camera, the paint callback, and
//! labels drawn on top (axis names, markers' captions).

use std::sync::Arc;

use eframe::egui_wgpu;
use glam::{Vec2, Vec3};

use super::camera::{OrbitCamera, ViewPreset};
use super::gpu::{CameraUniform, FrameData, ViewCallback};
use super::scene::Scene;

/// A text label anchored at a room-frame point.
#[derive(Clone, Debug)]
pub struct Label3d {
    /// Where, in the room frame.
    pub at_m: Vec3,
    /// What it says.
    pub text: String,
    /// Its colour.
    pub color: egui::Color32,
    /// A plate drawn behind the text (for a label that must read over the cloud), or none.
    pub plate: Option<egui::Color32>,
}

impl Label3d {
    /// A plain label: coloured text, no plate.
    pub fn plain(at_m: Vec3, text: impl Into<String>, color: egui::Color32) -> Self {
        Self {
            at_m,
            text: text.into(),
            color,
            plate: None,
        }
    }
}

/// One 3D viewport: its camera and identity.
#[derive(Clone, Debug)]
pub struct Viewport3d {
    /// The camera.
    pub camera: OrbitCamera,
    id: u64,
}

impl Default for Viewport3d {
    fn default() -> Self {
        Self::new(0)
    }
}

impl Viewport3d {
    /// A viewport with a default camera; `id` tells several views apart on the GPU.
    pub fn new(id: u64) -> Self {
        Self {
            camera: OrbitCamera::default(),
            id,
        }
    }

    /// Moves the camera to a preset.
    pub fn apply_preset(&mut self, preset: ViewPreset) {
        self.camera.apply_preset(preset);
    }

    /// Draws the scene into the available space. `gpu` is false when no wgpu renderer exists; the
    /// view then says so instead of drawing.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        scene: &Scene,
        labels: &[Label3d],
        gpu: bool,
    ) -> egui::Response {
        let size = ui.available_size().max(egui::vec2(64.0, 64.0));
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        // At the pointer: a tooltip anchored to a widget this large stands at its bottom edge,
        // over the camera tiles' names or the status bar's newest message.
        let response = response.on_hover_text_at_pointer(
            "Drag to orbit, right-drag or Shift-drag to pan, scroll to zoom, double-click to reset",
        );
        self.handle_input(ui, &response, rect);

        let painter = ui.painter_at(rect);
        if !gpu {
            painter.rect_filled(rect, 0.0, egui::Color32::from_gray(24));
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "3D view unavailable: no GPU adapter (wgpu found none)",
                egui::FontId::proportional(14.0),
                egui::Color32::LIGHT_RED,
            );
            return response;
        }
        let ppp = ui.ctx().pixels_per_point();
        let size_px = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        let aspect = rect.width() / rect.height().max(1.0);
        let eye = self.camera.eye();
        let key = Vec3::new(0.4, -0.6, 1.0).normalize();
        let frame = FrameData {
            layers: scene
                .layers()
                .filter(|(_, l)| l.visible)
                .map(|(n, l)| (n.to_owned(), l.clone()))
                .collect(),
            camera: CameraUniform {
                view_proj: self.camera.view_proj(aspect).to_cols_array_2d(),
                eye: eye.extend(1.0).into(),
                key_light: key.extend(0.0).into(),
            },
            clear: [0.075, 0.082, 0.098, 1.0],
        };
        painter.add(egui_wgpu::Callback::new_paint_callback(
            rect,
            ViewCallback {
                view_id: self.id,
                size_px,
                frame: Arc::new(frame),
            },
        ));
        let view_size = Vec2::new(rect.width(), rect.height());
        let mut plates = Vec::new();
        for label in labels {
            if let Some(p) = self.camera.project(label.at_m, view_size) {
                let pos = rect.min + egui::vec2(p.x, p.y);
                if rect.contains(pos) {
                    paint_label(&painter, pos, label, &mut plates);
                }
            }
        }
        response
    }

    fn handle_input(&mut self, ui: &egui::Ui, response: &egui::Response, rect: egui::Rect) {
        let shift = ui.input(|i| i.modifiers.shift);
        if response.dragged_by(egui::PointerButton::Primary) && !shift {
            let d = response.drag_delta();
            self.camera.orbit(Vec2::new(d.x, d.y));
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (response.dragged_by(egui::PointerButton::Primary) && shift)
        {
            let d = response.drag_delta();
            self.camera.pan(Vec2::new(d.x, d.y), rect.height());
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.zoom(scroll / 50.0);
            }
        }
        if response.double_clicked() {
            self.camera.apply_preset(ViewPreset::Default);
        }
    }
}

/// One label beside its anchor `pos` (screen points): the text, on its plate when it has one,
/// with a dot on the anchor then, so that the plate's point is where the label means. A plate
/// that would cover one drawn before (`plates`, which it joins) is lifted above it, joined to
/// its dot by a line: regions close together keep each its legible number.
fn paint_label(
    painter: &egui::Painter,
    pos: egui::Pos2,
    label: &Label3d,
    plates: &mut Vec<egui::Rect>,
) {
    let font = egui::FontId::proportional(if label.plate.is_some() { 13.0 } else { 12.0 });
    let at = pos + egui::vec2(4.0, -4.0);
    let Some(plate) = label.plate else {
        painter.text(
            at,
            egui::Align2::LEFT_BOTTOM,
            &label.text,
            font,
            label.color,
        );
        return;
    };
    let galley = painter.layout_no_wrap(label.text.clone(), font, label.color);
    let pad = egui::vec2(4.0, 2.0);
    let text_rect = lifted_clear(
        egui::Align2::LEFT_BOTTOM.anchor_size(at, galley.size()),
        pad,
        plates,
    );
    let plate_rect = text_rect.expand2(pad);
    if plate_rect.bottom() < at.y - 1.0 {
        painter.line_segment(
            [pos, egui::pos2(plate_rect.left(), plate_rect.bottom())],
            egui::Stroke::new(1.0, label.color),
        );
    }
    painter.rect_filled(plate_rect, 3.0, plate);
    painter.circle_filled(pos, 3.0, label.color);
    painter.galley(text_rect.min, galley, label.color);
    plates.push(plate_rect);
}

/// `text_rect` lifted (screen y up) past each of `plates` its plate (`pad` around it) would
/// cover, at most [`MAX_LIFTS`] times.
fn lifted_clear(mut text_rect: egui::Rect, pad: egui::Vec2, plates: &[egui::Rect]) -> egui::Rect {
    for _ in 0..MAX_LIFTS {
        let Some(hit) = plates.iter().find(|r| r.intersects(text_rect.expand2(pad))) else {
            break;
        };
        let lift = text_rect.bottom() + pad.y - hit.top() + 1.0;
        text_rect = text_rect.translate(egui::vec2(0.0, -lift));
    }
    text_rect
}

/// How many times a plate is lifted past the ones it would cover before it is drawn where it is.
const MAX_LIFTS: usize = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plate_that_would_cover_another_is_lifted_above_it() {
        let pad = egui::vec2(4.0, 2.0);
        let text =
            |x: f32, y: f32| egui::Rect::from_min_size(egui::pos2(x, y), egui::vec2(60.0, 14.0));
        // Nothing drawn yet, or drawn elsewhere: it stays.
        assert_eq!(lifted_clear(text(10.0, 100.0), pad, &[]), text(10.0, 100.0));
        let far = [text(300.0, 100.0).expand2(pad)];
        assert_eq!(
            lifted_clear(text(10.0, 100.0), pad, &far),
            text(10.0, 100.0)
        );
        // Three regions at nearly one place: each plate above the one before, none covering.
        let mut plates = Vec::new();
        for y in [100.0, 104.0, 98.0] {
            let r = lifted_clear(text(10.0, y), pad, &plates);
            let plate = r.expand2(pad);
            assert!(
                plates.iter().all(|p: &egui::Rect| !p.intersects(plate)),
                "{plate:?} covers one of {plates:?}"
            );
            assert!(r.bottom() <= y + 14.0, "it only moves up");
            plates.push(plate);
        }
    }
}
