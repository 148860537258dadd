//! The render self-test scene, shown when the console has nothing else to show: a shaded box and
//! sphere that cross each other (depth testing must hide the right parts) and a coloured point
//! cloud of 200,000 points on a ring around them (the point pipeline at load).

use std::sync::Arc;

use glam::Vec3;

use crate::render3d::primitives::{box_mesh, smooth_mesh, sphere_triangles};
use crate::render3d::{Geometry, PointVertex, Scene};

use super::layers::SELFTEST;

/// Adds the self-test layers to a scene.
pub fn add_to(scene: &mut Scene) {
    scene.set(
        &format!("{SELFTEST}-box"),
        box_mesh(
            Vec3::new(-0.3, -1.0, -0.15),
            Vec3::new(0.3, 1.0, 0.0),
            [170, 178, 190, 255],
        ),
    );
    let (p, t) = sphere_triangles(Vec3::new(0.0, 0.2, 0.0), 0.25, 24, 36);
    let colors = vec![[214, 160, 130, 255]; p.len()];
    scene.set(&format!("{SELFTEST}-sphere"), smooth_mesh(&p, &t, &colors));
    scene.set(&format!("{SELFTEST}-ring"), ring_cloud(200_000));
}

/// Points on a torus around the isocenter, coloured by angle; deterministic.
fn ring_cloud(n: usize) -> Geometry {
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32
    };
    let points = (0..n)
        .map(|_| {
            let u = rand() * std::f32::consts::TAU;
            let v = rand() * std::f32::consts::TAU;
            let (big, small) = (1.1, 0.12);
            let pos = Vec3::new(
                (big + small * v.cos()) * u.cos(),
                (big + small * v.cos()) * u.sin(),
                small * v.sin(),
            );
            let hue = u / std::f32::consts::TAU;
            let c = egui::ecolor::Hsva::new(hue, 0.75, 0.95, 1.0).to_srgba_unmultiplied();
            PointVertex {
                pos: pos.into(),
                color: c,
            }
        })
        .collect();
    Geometry::Points(Arc::new(points))
}
