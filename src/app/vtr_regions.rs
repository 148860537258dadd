//! How the test run's collision regions are shown: their cells as red boxes in the 3D view,
//! a numbered plate on each (the cells alone are a few pixels from across the room), a card
//! per region in the panel, and the box the view frames to show one.

use crate::render3d::view::Label3d;
use crate::render3d::{Geometry, Scene, primitives};
use crate::vtr::{Region, VtrResult};

use super::vtr_panel::COLLISION_LAYER;

/// The numbered plates of a run's confirmed regions, at the top of each region's middle: red,
/// the one `shown` (its id) amber. Numbered from 1, for the operator.
pub(super) fn plates(result: &VtrResult, shown: Option<usize>) -> Vec<Label3d> {
    result
        .regions
        .iter()
        .filter(|g| g.confirmed)
        .map(|g| {
            let [x, y, _] = g.centroid_m;
            let shown = shown == Some(g.id);
            Label3d {
                at_m: glam::Vec3::new(x, y, g.max_m[2]),
                text: format!("Region {}", g.id + 1),
                color: if shown {
                    egui::Color32::from_rgb(255, 200, 70)
                } else {
                    egui::Color32::from_rgb(255, 110, 100)
                },
                plate: Some(egui::Color32::from_rgba_unmultiplied(20, 10, 10, 220)),
            }
        })
        .collect()
}

/// How tall the list of collision regions grows before it scrolls, points (about two regions).
pub(super) const REGION_LIST_MAX_H: f32 = 150.0;

/// The box the 3D view frames to show a region: the region's own, grown to at least
/// [`SHOW_SIDE_M`] a side about its middle, so that the link that meets it is in view too.
pub(super) fn frame_box(g: &Region) -> (glam::Vec3, glam::Vec3) {
    let (min, max) = (glam::Vec3::from(g.min_m), glam::Vec3::from(g.max_m));
    let mid = 0.5 * (min + max);
    let half = (0.5 * (max - min)).max(glam::Vec3::splat(0.5 * SHOW_SIDE_M));
    (mid - half, mid + half)
}

/// The smallest side of the box framed to show a region, metres.
pub(super) const SHOW_SIDE_M: f32 = 1.2;

/// One collision region: where in the sweep, which link, and what to do; true when its
/// **Show region N** was clicked (`shown`: it is the one shown). Regions are numbered from 1
/// here, for the operator; the test run's JSON numbers them from 0.
pub(super) fn region_card(ui: &mut egui::Ui, g: &Region, shown: bool) -> bool {
    let mut clicked = false;
    ui.group(|ui| {
        let angles = g
            .angle_range_deg
            .map(|[a, b]| format!("{a:.0}° to {b:.0}°"))
            .unwrap_or_else(|| format!("{:.1}–{:.1} s", g.time_range_s[0], g.time_range_s[1]));
        ui.horizontal_wrapped(|ui| {
            clicked = ui
                .small_button(format!("Show region {}", g.id + 1))
                .on_hover_text(
                    "Stop the sweep where the C-arm first meets this region, and frame it in the 3D view",
                )
                .clicked();
            ui.colored_label(
                egui::Color32::from_rgb(235, 90, 80),
                format!(
                    "The {} {} it at {angles}",
                    crate::vtr::say_links(&g.links),
                    if g.links.len() > 1 { "hit" } else { "hits" }
                ),
            );
        });
        if shown {
            ui.label(
                egui::RichText::new(format!(
                    "Shown: the C-arm where it first meets it, {:.1} s into the sweep",
                    g.time_range_s[0]
                ))
                .small()
                .color(egui::Color32::from_rgb(255, 200, 70)),
            );
        }
        ui.label(egui::RichText::new(&g.suggestion).small());
    });
    clicked
}

/// The hit voxels as red boxes.
pub(super) fn draw_regions(scene: &mut Scene, r: &VtrResult) {
    // The hit voxels are those of the confirmed regions (each with the step it is first hit at).
    let centres: Vec<[f32; 3]> = r.hit_voxels.iter().map(|(c, _)| *c).collect();
    match red_cells(&centres, r.voxel_m) {
        Some(g) => scene.set(COLLISION_LAYER, g),
        None => scene.remove(COLLISION_LAYER),
    }
}

/// Cells met by the C-arm as red boxes (at most 40 000), or `None` when there are none.
pub(crate) fn red_cells(centres_m: &[[f32; 3]], cell_m: [f32; 3]) -> Option<Geometry> {
    if centres_m.is_empty() {
        return None;
    }
    let half = glam::Vec3::from(cell_m) * 0.5;
    let mut pos = Vec::new();
    let mut tris = Vec::new();
    for c in centres_m.iter().take(40_000) {
        let c = glam::Vec3::from(*c);
        let (p, t) = primitives::box_triangles(c - half, c + half);
        let base = pos.len() as u32;
        pos.extend(p);
        tris.extend(
            t.into_iter()
                .map(|[a, b, c]| [a + base, b + base, c + base]),
        );
    }
    let colors = vec![[235, 40, 40, 255]; pos.len()];
    Some(primitives::smooth_mesh(&pos, &tris, &colors))
}
