//! The camera tiles: the views side by side, in colour or colour-mapped depth, with overlays drawn
//! on top (2D detections and reprojected joints once the patient model runs). A click on a tile
//! shows that camera large in a window of its own, with the same overlays.

use super::camera_use::caption;
use crate::calib::watch::{CameraCheck, Verdict};
use crate::sensors::FrameSet;
use crate::sensors::colormap::depth_to_rgb;
use crate::track::CameraUse;

/// Colour or depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TileMode {
    /// The colour images.
    Color,
    /// Depth, colour-mapped (near warm, far cool).
    Depth,
}

/// Something drawn over a tile, in the camera image's pixels.
#[derive(Clone, Debug)]
pub enum Overlay {
    /// A dot.
    Dot {
        /// Pixel position in the camera image.
        uv: [f32; 2],
        /// Fill colour.
        color: egui::Color32,
        /// Radius in screen points.
        radius: f32,
        /// Drawn with a white ring (a joint the second stage refined).
        ring: bool,
    },
    /// A hollow circle (a detection that was not used: its joint was hidden from the view).
    Ring {
        /// Pixel position in the camera image.
        uv: [f32; 2],
        /// Line colour.
        color: egui::Color32,
        /// Radius in screen points.
        radius: f32,
    },
    /// A closed outline through four image points (a crop a network saw).
    Outline {
        /// The corners in order, image pixels.
        corners: [[f32; 2]; 4],
        /// Line colour.
        color: egui::Color32,
    },
}

/// What the tiles may offer a camera that moved: its recalibration.
#[derive(Clone, Copy, Debug, Default)]
pub struct RecalibrationOffer<'a> {
    /// The camera being recalibrated (no other may start meanwhile).
    pub running: Option<&'a str>,
    /// Why no recalibration may start now.
    pub held: Option<&'a str>,
}

/// The tiles' textures.
#[derive(Default)]
pub struct Tiles {
    textures: Vec<(String, egui::TextureHandle, [usize; 2])>,
    /// Colour or depth.
    pub mode: Option<TileMode>,
    shown_index: Option<(u64, TileMode)>,
    /// The camera shown large in a window of its own (an index into the views), after a click
    /// on its tile.
    pub enlarged: Option<usize>,
}

impl TileMode {
    /// The mode in words, for titles and labels.
    pub fn words(self) -> &'static str {
        match self {
            Self::Color => "colour",
            Self::Depth => "depth",
        }
    }
}

/// What the overlays mean, on a tile's hover and under the large view.
const LEGEND: &str = "Blue: the joints found in this view, brighter = more confident; ringed: \
     refined on a zoomed crop (amber box: depth, violet: colour, pale yellow: the depth crops of \
     each forearm and the head). Hollow grey: found, but hidden from this view (its depth shows \
     something in front of the joint), so not used. Green: the fitted body's joints seen from \
     this camera.";

/// Draws `overlays` over an image drawn in `rect` at `scale` screen points per image pixel.
fn paint_overlays(painter: &egui::Painter, rect: egui::Rect, scale: f32, overlays: &[Overlay]) {
    let at = |uv: [f32; 2]| {
        (uv[0].is_finite() && uv[1].is_finite())
            .then(|| rect.min + egui::vec2(uv[0] * scale, uv[1] * scale))
    };
    for o in overlays {
        match o {
            Overlay::Dot {
                uv,
                color,
                radius,
                ring,
            } => {
                let Some(p) = at(*uv) else { continue };
                painter.circle_filled(p, *radius, *color);
                if *ring {
                    let white = egui::Stroke::new(1.0, egui::Color32::WHITE);
                    painter.circle_stroke(p, radius + 1.5, white);
                }
            }
            Overlay::Ring { uv, color, radius } => {
                let Some(p) = at(*uv) else { continue };
                // A dark halo under the ring keeps it visible on a light gown or floor as on a
                // dark table.
                let halo = egui::Color32::from_black_alpha(200);
                painter.circle_stroke(p, *radius, egui::Stroke::new(3.0, halo));
                painter.circle_stroke(p, *radius, egui::Stroke::new(1.5, *color));
            }
            Overlay::Outline { corners, color } => {
                let pts: Option<Vec<egui::Pos2>> = corners.iter().map(|c| at(*c)).collect();
                if let Some(pts) = pts {
                    painter.add(egui::Shape::closed_line(
                        pts,
                        egui::Stroke::new(1.0, *color),
                    ));
                }
            }
        }
    }
}

impl Tiles {
    /// Updates the textures when a new frameset arrives or the mode changes.
    pub fn update(&mut self, ctx: &egui::Context, fs: &FrameSet) {
        let mode = self.mode.unwrap_or(TileMode::Color);
        if self.shown_index == Some((fs.index, mode)) && self.textures.len() == fs.views.len() {
            return;
        }
        self.shown_index = Some((fs.index, mode));
        for (i, v) in fs.views.iter().enumerate() {
            // Each image with its own size (the reader pairs only aligned ones, but a tile
            // never takes one image's pixels at another's size).
            let (size, pixels) = match mode {
                TileMode::Color => (
                    [v.rgb.width as usize, v.rgb.height as usize],
                    v.rgb.data.clone(),
                ),
                TileMode::Depth => (
                    [v.depth.width as usize, v.depth.height as usize],
                    depth_to_rgb(&v.depth, 500, 5000),
                ),
            };
            if pixels.len() != size[0] * size[1] * 3 {
                log::warn!("camera {}: its image does not match its size", v.camera);
                continue;
            }
            let image = egui::ColorImage::from_rgb(size, &pixels);
            match self.textures.get_mut(i) {
                Some((name, tex, s)) => {
                    tex.set(image, egui::TextureOptions::LINEAR);
                    *name = v.camera.clone();
                    *s = size;
                }
                None => {
                    let tex = ctx.load_texture(
                        format!("camera-tile-{i}"),
                        image,
                        egui::TextureOptions::LINEAR,
                    );
                    self.textures.push((v.camera.clone(), tex, size));
                }
            }
        }
        self.textures.truncate(fs.views.len());
    }

    /// Draws the tiles in a row; `overlays[i]` are drawn on tile `i`, and each tile says what the
    /// last calibration check found for its camera (a camera that moved is framed in red) and,
    /// from `usage`, how often the triangulation left its detections out lately (amber past
    /// [`super::camera_use::WARN_LEFT_OUT`]).
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        overlays: &[Vec<Overlay>],
        checks: &[CameraCheck],
        usage: &[(String, CameraUse)],
        offer: RecalibrationOffer<'_>,
    ) -> Option<String> {
        let mut recalibrate = None;
        ui.horizontal(|ui| {
            ui.label(egui::RichText::new("Cameras").strong());
            let mut mode = self.mode.unwrap_or(TileMode::Color);
            ui.selectable_value(&mut mode, TileMode::Color, "Colour")
                .on_hover_text("Show the colour images");
            ui.selectable_value(&mut mode, TileMode::Depth, "Depth")
                .on_hover_text("Show depth, near = warm, far = cool, black = no return");
            self.mode = Some(mode);
        });
        if self.textures.is_empty() {
            ui.label(egui::RichText::new("No camera images").weak());
            return None;
        }
        let words = self.mode.unwrap_or(TileMode::Color).words();
        let mut enlarge = None;
        let n = self.textures.len() as f32;
        let avail = ui.available_width();
        let tile_w = ((avail - 8.0 * (n - 1.0)) / n).clamp(80.0, 260.0);
        ui.horizontal(|ui| {
            for (i, (name, tex, size)) in self.textures.iter().enumerate() {
                let aspect = size[1] as f32 / size[0].max(1) as f32;
                let tile = egui::vec2(tile_w, tile_w * aspect);
                ui.vertical(|ui| {
                    let r = ui
                        .add(
                            egui::Image::new((tex.id(), tile))
                                .sense(egui::Sense::click())
                                .alt_text(format!("{name} {words} image")),
                        )
                        .on_hover_text(format!("{LEGEND}\n\nClick to see {name} large."));
                    if r.clicked() {
                        enlarge = Some(i);
                    }
                    let scale = tile.x / size[0].max(1) as f32;
                    let painter = ui.painter_at(r.rect);
                    paint_overlays(
                        &painter,
                        r.rect,
                        scale,
                        overlays.get(i).map_or(&[][..], Vec::as_slice),
                    );
                    let check = checks.iter().find(|c| &c.camera == name);
                    match check.map(|c| c.verdict) {
                        Some(Verdict::Moved) => {
                            let red = egui::Color32::from_rgb(235, 70, 60);
                            painter.rect_stroke(
                                r.rect,
                                0.0,
                                egui::Stroke::new(3.0, red),
                                egui::StrokeKind::Inside,
                            );
                            ui.colored_label(red, format!("{name}: MOVED, left out"))
                        }
                        Some(Verdict::Holds) => ui.label(
                            egui::RichText::new(format!("{name}: calibration holds")).small(),
                        ),
                        _ => ui.label(egui::RichText::new(name).small()),
                    }
                    .on_hover_text(check.map_or_else(
                        || format!("{name}: calibration not checked yet"),
                        CameraCheck::message,
                    ));
                    // A camera the watch left out has no part in the triangulation to report.
                    let moved = check.is_some_and(|c| c.verdict == Verdict::Moved);
                    if moved && recalibration_button(ui, name, offer) {
                        recalibrate = Some(name.clone());
                    }
                    let used = usage.iter().find(|(n, _)| n == name && !moved);
                    if let Some((text, warn)) = used.and_then(|(_, u)| caption(u)) {
                        let text = egui::RichText::new(text).small();
                        let amber = egui::Color32::from_rgb(240, 170, 40);
                        ui.label(if warn { text.color(amber) } else { text })
                            .on_hover_text(
                                "Over the last 150 framesets (10 s at 15 framesets/s): the share \
                                 of this camera's joint detections that the triangulation left \
                                 out because they disagreed with the other views. Often high: \
                                 the camera may have moved, be dirty, or see the patient badly. \
                                 Joints hidden from its view (its depth shows something in front \
                                 of them: the C-arm, a person, the patient's own near side) are \
                                 left out too but counted apart: that is seldom the camera's \
                                 fault. A high share that nothing in the room explains can also \
                                 mean the camera has moved: its depth no longer matches where \
                                 the joints are.",
                            );
                    }
                });
            }
        });
        if enlarge.is_some() {
            self.enlarged = enlarge;
        }
        self.enlarged_window(ui.ctx(), overlays);
        recalibrate
    }

    /// The enlarged camera's window: its image as large as the window allows (up to twice the
    /// camera's resolution), with the same overlays and their legend. Closing it, or the camera
    /// leaving the frameset, ends it.
    fn enlarged_window(&mut self, ctx: &egui::Context, overlays: &[Vec<Overlay>]) {
        let Some(i) = self.enlarged else { return };
        let Some((name, tex, size)) = self.textures.get(i) else {
            self.enlarged = None;
            return;
        };
        let words = self.mode.unwrap_or(TileMode::Color).words();
        let mut open = true;
        egui::Window::new(format!("{name} · {words}"))
            .id(egui::Id::unique("enlarged-camera"))
            .open(&mut open)
            .collapsible(false)
            .default_width((size[0] as f32).min(720.0))
            .show(ctx, |ui| {
                let aspect = size[1] as f32 / size[0].max(1) as f32;
                let w = ui.available_width().clamp(160.0, 2.0 * size[0] as f32);
                let image = egui::vec2(w, w * aspect);
                let r = ui.add(
                    egui::Image::new((tex.id(), image)).alt_text(format!("{name} {words}, large")),
                );
                paint_overlays(
                    &ui.painter_at(r.rect),
                    r.rect,
                    w / size[0].max(1) as f32,
                    overlays.get(i).map_or(&[][..], Vec::as_slice),
                );
                ui.label(egui::RichText::new(LEGEND).small().weak());
            });
        if !open {
            self.enlarged = None;
        }
    }
}

/// The recalibrate button under a moved camera's tile (a spinner while it runs); true when
/// pressed.
fn recalibration_button(ui: &mut egui::Ui, name: &str, offer: RecalibrationOffer<'_>) -> bool {
    if offer.running == Some(name) {
        ui.horizontal(|ui| {
            ui.spinner();
            ui.label(egui::RichText::new(format!("Recalibrating {name} on its markers")).small());
        });
        return false;
    }
    let enabled = offer.running.is_none() && offer.held.is_none();
    let r = ui
        .add_enabled(
            enabled,
            egui::Button::new(egui::RichText::new(format!("Recalibrate {name}")).small()),
        )
        .on_hover_text(
            "Fits this camera's pose again to the calibration markers it sees now (as `autocbct \
             calibrate` does on a recording), and uses it again once the markers pin it down",
        );
    let r = match (offer.running, offer.held) {
        (Some(other), _) => r.on_disabled_hover_text(format!("{other} is being recalibrated")),
        (None, Some(why)) => r.on_disabled_hover_text(why),
        (None, None) => r,
    };
    r.clicked()
}
