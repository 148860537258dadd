//! The patient-model panel: which body model is loaded, and a preview of it in the 3D view in its
//! rest pose or in poses drawn from the lying prior, in chosen shapes.

use std::sync::Arc;

use glam::{DVec3, Vec3};

use crate::body::prior::{ArmPlacement, LyingPrior, PoseChoice};
use crate::body::{Body, BodyParams, N_BETAS, PosedBody, RoiId};
use crate::render3d::{Scene, primitives};
use crate::util::rng::Rng;

/// The layer the preview draws into.
pub const LAYER: &str = "30-patient";
/// The layer of the preview's target markers.
pub const ROI_LAYER: &str = "31-patient-targets";

/// How the preview body is posed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PosePreset {
    /// The model's rest pose, standing on the floor.
    Rest,
    /// Lying supine with the arms placed so.
    Lying(ArmPlacement),
}

impl PosePreset {
    /// The label in the pose menu.
    pub fn label(self) -> &'static str {
        match self {
            Self::Rest => "Rest pose",
            Self::Lying(ArmPlacement::AtSides) => "Lying, arms at sides",
            Self::Lying(ArmPlacement::OnArmBoards) => "Lying, arms on boards",
            Self::Lying(ArmPlacement::OverHead) => "Lying, arms over head",
        }
    }

    /// All presets.
    pub const ALL: [PosePreset; 4] = [
        PosePreset::Rest,
        PosePreset::Lying(ArmPlacement::AtSides),
        PosePreset::Lying(ArmPlacement::OnArmBoards),
        PosePreset::Lying(ArmPlacement::OverHead),
    ];
}

/// The preview's state.
pub struct BodyPreview {
    body: Arc<Body>,
    /// The pose shown.
    pub pose: PosePreset,
    /// The seed of the lying prior's draw.
    pub seed: u64,
    /// The first shape coefficients (the rest are zero).
    pub betas: [f64; 2],
    /// Whether the preview is in the scene.
    pub shown: bool,
    posed: PosedBody,
    dirty: bool,
}

impl BodyPreview {
    /// A preview of a loaded body.
    pub fn new(body: Arc<Body>) -> Self {
        let posed = PosedBody::for_model(&body.model);
        Self {
            body,
            pose: PosePreset::Lying(ArmPlacement::AtSides),
            seed: 1,
            betas: [0.0; 2],
            shown: false,
            posed,
            dirty: true,
        }
    }

    /// The body model.
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// Sets the pose, shape and seed, and shows the preview.
    pub fn set(&mut self, pose: PosePreset, betas: [f64; 2], seed: u64) {
        self.pose = pose;
        self.betas = betas;
        self.seed = seed;
        self.shown = true;
        self.dirty = true;
    }

    fn params(&self) -> BodyParams {
        let mut betas = [0.0; N_BETAS];
        betas[..2].copy_from_slice(&self.betas);
        match self.pose {
            PosePreset::Rest => {
                let mut p = BodyParams {
                    betas,
                    ..Default::default()
                };
                // Stand the body up in the room: body +Y (head) to room +Z, face toward -Y.
                p.pose[0] = DVec3::X * std::f64::consts::FRAC_PI_2;
                p
            }
            PosePreset::Lying(arms) => {
                let mut rng = Rng::new(self.seed);
                let choice = PoseChoice {
                    head_first: true,
                    arms,
                    head_turn_rad: rng.range(-0.6, 0.6),
                    knee_bend_rad: rng.range(0.0, 0.25),
                };
                let mut s = LyingPrior::default().pose(&self.body.model, betas, choice, &mut rng);
                s.params.betas = betas;
                s.params
            }
        }
    }

    /// Rebuilds the preview's layers when something changed.
    pub fn update_scene(&mut self, scene: &mut Scene) {
        if !self.dirty {
            return;
        }
        self.dirty = false;
        if !self.shown {
            scene.remove(LAYER);
            scene.remove(ROI_LAYER);
            return;
        }
        let mut params = self.params();
        let model = &self.body.model;
        model.forward(&params, &mut self.posed);
        // Place it: standing on the floor, or lying on a table top at z = -0.15 m.
        let (min_z, centre) = extent(&self.posed.vertices[..model.surface_vertex_count()]);
        params.translation = match self.pose {
            PosePreset::Rest => DVec3::new(-centre.x, -centre.y + 1.2, -1.05 - min_z),
            PosePreset::Lying(_) => DVec3::new(-centre.x, -centre.y - 0.2, -0.15 - min_z),
        };
        model.forward(&params, &mut self.posed);
        scene.set(
            LAYER,
            body_geometry(&self.body, &self.posed, [222, 178, 150, 255]),
        );
        let mut markers = Vec::new();
        let mut tris = Vec::new();
        for id in [
            RoiId::HeadTop,
            RoiId::RadialArteryRight,
            RoiId::RadialArteryLeft,
            RoiId::FemoralArteryRight,
            RoiId::Chest,
        ] {
            if let Some(loc) = self.body.rois.locate(id, &self.posed) {
                let (p, t) = primitives::sphere_triangles(loc.position.as_vec3(), 0.018, 6, 10);
                let base = markers.len() as u32;
                markers.extend(p);
                tris.extend(
                    t.into_iter()
                        .map(|[a, b, c]| [a + base, b + base, c + base]),
                );
            }
        }
        let colors = vec![[60, 200, 255, 255]; markers.len()];
        scene.set(ROI_LAYER, primitives::smooth_mesh(&markers, &tris, &colors));
    }

    /// The panel.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let m = &self.body.model;
        ui.label(format!(
            "{}: {} vertices, {} faces",
            m.name,
            m.surface_vertex_count(),
            m.faces().len()
        ));
        let mut changed = ui.checkbox(&mut self.shown, "Show body preview").changed();
        egui::ComboBox::from_label("Pose")
            .selected_text(self.pose.label())
            .show_ui(ui, |ui| {
                for p in PosePreset::ALL {
                    changed |= ui.selectable_value(&mut self.pose, p, p.label()).changed();
                }
            });
        ui.horizontal(|ui| {
            ui.label("Draw");
            changed |= ui
                .add(egui::DragValue::new(&mut self.seed).range(0..=9999))
                .on_hover_text("Seed of the lying-pose draw")
                .changed();
        });
        for (i, b) in self.betas.iter_mut().enumerate() {
            changed |= ui
                .add(egui::Slider::new(b, -3.0..=3.0).text(format!("Shape β{}", i + 1)))
                .on_hover_text("Shape coefficient, in standard deviations of the adult population")
                .changed();
        }
        if changed {
            self.shown = true;
            self.dirty = true;
        }
    }
}

fn extent(v: &[DVec3]) -> (f64, DVec3) {
    let mut min = DVec3::splat(f64::MAX);
    let mut max = DVec3::splat(f64::MIN);
    for p in v {
        min = min.min(*p);
        max = max.max(*p);
    }
    (min.z, 0.5 * (min + max))
}

/// A posed body as a smooth-shaded mesh layer.
pub fn body_geometry(body: &Body, posed: &PosedBody, color: [u8; 4]) -> crate::render3d::Geometry {
    let n = body.model.surface_vertex_count();
    let positions: Vec<Vec3> = posed.vertices[..n].iter().map(|v| v.as_vec3()).collect();
    primitives::smooth_mesh(&positions, body.model.faces(), &[color])
}
