//! Meshes of the equipment that stands around an angio table: an IV pole, an anaesthesia cart, a
//! ceiling monitor boom, an instrument tray and a contrast injector. Each is built in its own frame
//! (origin on the floor, +Z up, facing +Y) from simple solids, with its colour.

use glam::Vec3;

use super::scenario::EquipmentKind;
use crate::geometry::mesh::TriMesh;

/// One coloured part of a piece of equipment.
pub struct Part {
    /// The mesh (equipment frame).
    pub mesh: TriMesh,
    /// Linear albedo.
    pub albedo: [f32; 3],
    /// Dark or shiny: the depth sensor drops out on it.
    pub hard_for_depth: bool,
}

fn part(mesh: TriMesh, albedo: [f32; 3], hard_for_depth: bool) -> Part {
    Part {
        mesh,
        albedo,
        hard_for_depth,
    }
}

const STEEL: [f32; 3] = [0.55, 0.57, 0.6];
const CHROME: [f32; 3] = [0.75, 0.76, 0.78];
const WHITE: [f32; 3] = [0.82, 0.82, 0.8];
const BLACK: [f32; 3] = [0.04, 0.04, 0.05];

/// The parts of a piece of equipment. `height_m` is the height of the screen (boom) or the tray
/// above the floor, when the scenario sets it.
pub fn parts(kind: EquipmentKind, height_m: Option<f64>) -> Vec<Part> {
    match kind {
        EquipmentKind::IvPole => {
            let mut pole = TriMesh::new();
            pole.add_cylinder(
                Vec3::new(0.0, 0.0, 0.08),
                Vec3::new(0.0, 0.0, 1.95),
                0.012,
                12,
            );
            // Hooks.
            for a in 0..4 {
                let d = Vec3::new(
                    (a as f32 * std::f32::consts::FRAC_PI_2).cos(),
                    (a as f32 * std::f32::consts::FRAC_PI_2).sin(),
                    0.0,
                );
                pole.add_cylinder(
                    Vec3::new(0.0, 0.0, 1.92),
                    Vec3::new(0.0, 0.0, 1.92) + d * 0.14,
                    0.006,
                    8,
                );
            }
            let mut base = TriMesh::new();
            for a in 0..5 {
                let d = Vec3::new((a as f32 * 1.2566).cos(), (a as f32 * 1.2566).sin(), 0.0);
                base.add_cylinder(
                    Vec3::new(0.0, 0.0, 0.07),
                    d * 0.3 + Vec3::Z * 0.05,
                    0.015,
                    8,
                );
                base.add_sphere(d * 0.3 + Vec3::Z * 0.03, 0.03, 6, 8);
            }
            let mut bag = TriMesh::new();
            bag.add_box(Vec3::new(0.1, -0.05, 1.55), Vec3::new(0.14, 0.05, 1.85));
            vec![
                part(pole, CHROME, true),
                part(base, BLACK, true),
                part(bag, [0.85, 0.9, 0.92], false),
            ]
        }
        EquipmentKind::AnaesthesiaCart => {
            let mut body = TriMesh::new();
            body.add_box(Vec3::new(-0.35, -0.28, 0.12), Vec3::new(0.35, 0.28, 1.05));
            let mut top = TriMesh::new();
            top.add_box(Vec3::new(-0.38, -0.32, 1.05), Vec3::new(0.38, 0.32, 1.09));
            top.add_box(Vec3::new(-0.25, -0.05, 1.09), Vec3::new(0.25, 0.2, 1.45));
            let mut drawers = TriMesh::new();
            for k in 0..4 {
                let z = 0.22 + k as f32 * 0.2;
                drawers.add_box(Vec3::new(-0.3, -0.3, z), Vec3::new(0.3, -0.28, z + 0.16));
            }
            let mut wheels = TriMesh::new();
            for (x, y) in [(-0.3, -0.22), (0.3, -0.22), (-0.3, 0.22), (0.3, 0.22)] {
                wheels.add_cylinder(
                    Vec3::new(x - 0.02, y, 0.05),
                    Vec3::new(x + 0.02, y, 0.05),
                    0.05,
                    12,
                );
            }
            vec![
                part(body, [0.72, 0.74, 0.7], false),
                part(top, [0.3, 0.32, 0.36], false),
                part(drawers, [0.2, 0.45, 0.6], false),
                part(wheels, BLACK, true),
            ]
        }
        EquipmentKind::MonitorBoom => {
            let screen_z = height_m.unwrap_or(0.55) as f32 + crate::carm::cadgen::ISO_HEIGHT_M;
            let ceiling = 2.9;
            let mut arm = TriMesh::new();
            arm.add_cylinder(
                Vec3::new(0.0, 0.0, ceiling),
                Vec3::new(0.0, 0.0, ceiling - 0.5),
                0.08,
                16,
            );
            arm.add_box(
                Vec3::new(-0.06, -0.06, ceiling - 0.56),
                Vec3::new(0.06, 0.9, ceiling - 0.44),
            );
            arm.add_cylinder(
                Vec3::new(0.0, 0.9, ceiling - 0.5),
                Vec3::new(0.0, 0.9, screen_z + 0.35),
                0.05,
                12,
            );
            let mut screen = TriMesh::new();
            screen.add_box(
                Vec3::new(-0.45, 0.86, screen_z - 0.3),
                Vec3::new(0.45, 0.94, screen_z + 0.3),
            );
            vec![part(arm, WHITE, false), part(screen, BLACK, true)]
        }
        EquipmentKind::InstrumentTray => {
            let tray_z = height_m.unwrap_or(1.0) as f32;
            let mut stand = TriMesh::new();
            stand.add_cylinder(
                Vec3::new(0.0, -0.25, 0.05),
                Vec3::new(0.0, -0.25, tray_z - 0.02),
                0.02,
                12,
            );
            stand.add_box(Vec3::new(-0.25, -0.4, 0.0), Vec3::new(0.25, -0.1, 0.05));
            let mut tray = TriMesh::new();
            tray.add_box(
                Vec3::new(-0.24, -0.3, tray_z - 0.02),
                Vec3::new(0.24, 0.3, tray_z + 0.02),
            );
            vec![part(stand, STEEL, true), part(tray, CHROME, true)]
        }
        EquipmentKind::ContrastInjector => {
            let mut column = TriMesh::new();
            column.add_cylinder(
                Vec3::new(0.0, 0.0, 0.06),
                Vec3::new(0.0, 0.0, 1.15),
                0.05,
                16,
            );
            column.add_box(Vec3::new(-0.25, -0.25, 0.0), Vec3::new(0.25, 0.25, 0.08));
            let mut head = TriMesh::new();
            head.add_box(Vec3::new(-0.12, -0.1, 1.15), Vec3::new(0.12, 0.25, 1.35));
            head.add_cylinder(
                Vec3::new(0.0, 0.25, 1.25),
                Vec3::new(0.0, 0.45, 1.15),
                0.04,
                12,
            );
            vec![
                part(column, STEEL, false),
                part(head, [0.85, 0.85, 0.82], false),
            ]
        }
    }
}

/// A short label for the kind.
pub fn label(kind: EquipmentKind) -> &'static str {
    match kind {
        EquipmentKind::IvPole => "IV pole",
        EquipmentKind::AnaesthesiaCart => "anaesthesia cart",
        EquipmentKind::MonitorBoom => "monitor boom",
        EquipmentKind::InstrumentTray => "instrument tray",
        EquipmentKind::ContrastInjector => "contrast injector",
    }
}
