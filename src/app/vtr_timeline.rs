//! The test run's timeline: how near the C-arm comes to the room over the sweep, the stretches
//! in which it meets each collision region, and the time shown. A click or a drag on it moves
//! the sweep there.
//!
//! The slider says when; the timeline says where along the sweep it is tight. A radiologist
//! judging a warning sees whether the C passes an obstacle once, briefly, or grazes it for half
//! the spin, and a technologist finds the moment to look at without playing the whole sweep.
//! The curve is the run's coarse clearance (a grid of four voxels, capped at
//! [`CLEARANCE_CAP_M`]): it shows the shape of the sweep, while the red stretches, the regions,
//! are what the exact check found.

use egui::{Color32, Pos2, Rect, Sense, Stroke};

use crate::vtr::result::CLEARANCE_CAP_M;
use crate::vtr::{Region, VtrResult};

/// The timeline's height, points.
pub(super) const TIMELINE_H: f32 = 44.0;

/// The accessibility label of the timeline (what tests and screen readers find it by).
pub(super) const TIMELINE_LABEL: &str = "Sweep timeline";

/// Where time `t_s` of a sweep lasting `end_s` lies across `rect`.
fn x_at(rect: Rect, t_s: f64, end_s: f64) -> f32 {
    let f = (t_s / end_s.max(1e-6)).clamp(0.0, 1.0) as f32;
    rect.left() + f * rect.width()
}

/// The sweep time at `x` across `rect`.
fn t_at(rect: Rect, x: f32, end_s: f64) -> f64 {
    let f = ((x - rect.left()) / rect.width().max(1e-3)).clamp(0.0, 1.0);
    f64::from(f) * end_s
}

/// Where a clearance lies up `rect`: none at the bottom, [`CLEARANCE_CAP_M`] at the top, on a
/// square-root scale, so that the near range is drawn large (the 2 cm margin a quarter of the
/// way up, where a linear scale put it 3 points above the bottom).
fn y_at(rect: Rect, clearance_m: f32) -> f32 {
    let f = (clearance_m / CLEARANCE_CAP_M).clamp(0.0, 1.0).sqrt();
    rect.bottom() - f * rect.height()
}

/// The clearance curve across `rect`: one point per step of the run.
fn curve(result: &VtrResult, rect: Rect, end_s: f64) -> Vec<Pos2> {
    result
        .steps
        .iter()
        .map(|s| Pos2::new(x_at(rect, s.t_s, end_s), y_at(rect, s.clearance_m)))
        .collect()
}

/// The stretch of `rect` in which region `g` is met.
fn stretch(rect: Rect, g: &Region, end_s: f64) -> Rect {
    let (a, b) = (
        x_at(rect, g.time_range_s[0], end_s),
        x_at(rect, g.time_range_s[1], end_s),
    );
    // At least two points wide: a region met at one step is still seen.
    Rect::from_x_y_ranges(a.min(b - 2.0)..=b.max(a + 2.0), rect.y_range())
}

/// The timeline of `result` over a sweep lasting `end_s`, with the time shown (`t_s`), the
/// region shown (`shown`) and the safety margin (`margin_m`) drawn. The time asked for when
/// the operator clicks or drags on it.
pub(super) fn timeline(
    ui: &mut egui::Ui,
    result: &VtrResult,
    end_s: f64,
    t_s: f64,
    shown: Option<usize>,
    margin_m: f32,
) -> Option<f64> {
    // What it shows, above it: text drawn on the strip would hide the curve.
    ui.label(
        egui::RichText::new(format!(
            "Nearest obstacle over the sweep, 0–{:.0} cm (coarse); line: {:.0} cm margin; red: the regions",
            CLEARANCE_CAP_M * 100.0,
            margin_m * 100.0
        ))
        .small()
        .weak(),
    );
    let width = ui.available_width().max(60.0);
    let (rect, response) =
        ui.allocate_exact_size(egui::vec2(width, TIMELINE_H), Sense::click_and_drag());
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Slider, true, TIMELINE_LABEL));
    let painter = ui.painter_at(rect);
    let visuals = ui.visuals();
    painter.rect_filled(rect, 2.0, visuals.extreme_bg_color);
    for g in result.regions.iter().filter(|g| g.confirmed) {
        let color = if shown == Some(g.id) {
            Color32::from_rgba_unmultiplied(255, 200, 70, 110)
        } else {
            Color32::from_rgba_unmultiplied(235, 90, 80, 90)
        };
        painter.rect_filled(stretch(rect, g, end_s), 0.0, color);
    }
    // The margin, and the coarse clearance over the sweep.
    let y_margin = y_at(rect, margin_m);
    painter.hline(
        rect.x_range(),
        y_margin,
        Stroke::new(1.0, Color32::from_rgb(235, 90, 80)),
    );
    painter.add(egui::Shape::line(
        curve(result, rect, end_s),
        Stroke::new(1.5, visuals.text_color()),
    ));
    let x = x_at(rect, t_s, end_s);
    painter.vline(
        x,
        rect.y_range(),
        Stroke::new(2.0, Color32::from_rgb(255, 200, 70)),
    );
    let response = response.on_hover_ui_at_pointer(|ui| {
        let at = ui
            .ctx()
            .pointer_hover_pos()
            .map(|p| t_at(rect, p.x, end_s))
            .unwrap_or(t_s);
        let near = result
            .steps
            .iter()
            .min_by(|a, b| (a.t_s - at).abs().total_cmp(&(b.t_s - at).abs()));
        if let Some(s) = near {
            ui.label(format!(
                "{:.1} s: nearest obstacle about {:.0} cm (coarse, to {:.0} cm); click to show the C-arm there",
                s.t_s,
                s.clearance_m * 100.0,
                result.voxel_m[0] * 400.0
            ));
        }
    });
    (response.clicked() || response.dragged())
        .then(|| response.interact_pointer_pos())
        .flatten()
        .map(|p| t_at(rect, p.x, end_s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vtr::result::Step;

    fn step(t_s: f64, clearance_m: f32) -> Step {
        Step {
            t_s,
            propeller_deg: None,
            clearance_m,
            joints: Vec::new(),
            new_hits: 0,
        }
    }

    #[test]
    fn time_and_clearance_map_onto_the_strip_and_back() {
        let rect = Rect::from_min_size(Pos2::new(10.0, 20.0), egui::vec2(200.0, 40.0));
        assert_eq!(x_at(rect, 0.0, 8.0), 10.0);
        assert_eq!(x_at(rect, 8.0, 8.0), 210.0);
        assert_eq!(x_at(rect, 12.0, 8.0), 210.0, "past the end: at the end");
        assert!((t_at(rect, 110.0, 8.0) - 4.0).abs() < 1e-6);
        assert_eq!(t_at(rect, -50.0, 8.0), 0.0);
        assert_eq!(y_at(rect, 0.0), 60.0);
        assert_eq!(y_at(rect, CLEARANCE_CAP_M), 20.0);
        assert_eq!(y_at(rect, 1.0), 20.0, "capped");
        // A quarter of the way up at 2 cm (square-root scale), half-way at a quarter of the cap.
        assert!(
            (y_at(rect, 0.02) - (60.0 - 40.0 * (0.02f32 / CLEARANCE_CAP_M).sqrt())).abs() < 1e-4
        );
        assert!((y_at(rect, 0.25 * CLEARANCE_CAP_M) - 40.0).abs() < 1e-4);
    }

    #[test]
    fn the_curve_dips_where_the_sweep_comes_near_and_regions_span_their_times() {
        let rect = Rect::from_min_size(Pos2::ZERO, egui::vec2(100.0, 40.0));
        let result = VtrResult {
            verdict: crate::vtr::Verdict::Collision,
            regions: Vec::new(),
            steps: vec![
                step(0.0, 0.3),
                step(1.0, 0.12),
                step(2.0, 0.0),
                step(4.0, 0.2),
            ],
            first_collision: Some((2.0, None)),
            hit_voxels: Vec::new(),
            obstacle_voxels: 0,
            carm_points_removed: 0,
            warnings: Vec::new(),
            voxel_m: [0.01; 3],
            timings: Default::default(),
        };
        let c = curve(&result, rect, 4.0);
        assert_eq!(c.len(), 4);
        // Lowest on the strip (largest y) where the clearance is least, at 2 s, halfway.
        let lowest = c.iter().max_by(|a, b| a.y.total_cmp(&b.y)).unwrap();
        assert_eq!(*lowest, Pos2::new(50.0, 40.0));
        assert!(
            c.windows(2).all(|w| w[0].x < w[1].x),
            "left to right in time"
        );
        let g = Region {
            id: 0,
            centroid_m: [0.0; 3],
            min_m: [0.0; 3],
            max_m: [0.0; 3],
            voxels: 1,
            time_range_s: [1.0, 3.0],
            angle_range_deg: None,
            links: Vec::new(),
            confirmed: true,
            exact_distance_m: 0.0,
            suggestion: String::new(),
            what: Default::default(),
            piece_boxes_m: Vec::new(),
        };
        let r = stretch(rect, &g, 4.0);
        assert_eq!((r.left(), r.right()), (25.0, 75.0));
        // A region met at one step only is still two points wide.
        let mut once = g.clone();
        once.time_range_s = [2.0, 2.0];
        assert_eq!(stretch(rect, &once, 4.0).width(), 4.0);
    }
}
