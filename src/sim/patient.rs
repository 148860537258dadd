//! The patient on the table: the posed body placed on the mattress, its skin and gown colours,
//! arm boards, and the drape, a cloth surface that follows the body's contour (so depth still
//! shows the limbs while colour sees only the drape).

use std::sync::Arc;

use glam::{DVec3, Vec3};
use nalgebra::Isometry3;

use crate::body::prior::{LyingPrior, LyingSample, PoseChoice};
use crate::body::{Body, N_BETAS, PosedBody};
use crate::geometry::mesh::TriMesh;
use crate::util::rng::Rng;

use super::scenario::{DrapeSpec, PatientSpec};
use super::world::{Material, ObjectKind, World};

/// Skin tones, linear albedo, light to dark.
pub const SKIN_TONES: [[f32; 3]; 5] = [
    [0.72, 0.5, 0.4],
    [0.62, 0.42, 0.32],
    [0.5, 0.33, 0.23],
    [0.34, 0.21, 0.14],
    [0.2, 0.12, 0.08],
];
/// The gown's albedo.
pub const GOWN: [f32; 3] = [0.45, 0.58, 0.66];
/// The drape's albedo (surgical blue).
pub const DRAPE: [f32; 3] = [0.06, 0.16, 0.42];

/// The patient as placed.
#[derive(Clone, Debug)]
pub struct PlacedPatient {
    /// The sampled shape and pose, translation set.
    pub sample: LyingSample,
    /// The posed body in the room frame.
    pub posed: PosedBody,
    /// Skin tone index.
    pub skin_tone: usize,
    /// The patient-surface frame this placement is relative to (moves with the table).
    pub surface_from_body_translation: DVec3,
}

/// Draws and places the patient on a surface (`room_from_surface`, z up, the mattress at z = 0;
/// the head end toward +Y at y = `head_end_y`).
pub fn place(
    body: &Body,
    spec: &PatientSpec,
    rng: &mut Rng,
    room_from_surface: &Isometry3<f64>,
    head_end_y: f64,
    foot_end_y: f64,
) -> PlacedPatient {
    let mut betas = [0.0; N_BETAS];
    match &spec.beta {
        Some(b) => b
            .iter()
            .take(N_BETAS)
            .enumerate()
            .for_each(|(i, v)| betas[i] = *v),
        None => betas
            .iter_mut()
            .for_each(|b| *b = rng.normal() * spec.beta_sigma),
    }
    let choice = PoseChoice {
        head_first: spec.head_first,
        arms: spec.arms.draw(rng),
        head_turn_rad: spec.head_turn_deg.draw(rng).to_radians(),
        knee_bend_rad: spec.knee_bend_deg.draw(rng).to_radians(),
    };
    let mut sample = LyingPrior::default().pose(&body.model, betas, choice, rng);
    let skin_tone = spec
        .skin_tone
        .unwrap_or_else(|| rng.below(SKIN_TONES.len()))
        .min(SKIN_TONES.len() - 1);
    let mut posed = PosedBody::for_model(&body.model);
    body.model.forward(&sample.params, &mut posed);
    // Where the body is now (body placed at the surface frame's origin, axes aligned with it).
    let n = body.model.surface_vertex_count();
    let v = &posed.vertices[..n];
    let min_z = v.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    let (min_x, max_x) = v
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.x), b.max(p.x)));
    let head = posed.joints[15];
    let top = body
        .rois
        .locate(crate::body::RoiId::HeadTop, &posed)
        .map_or(head, |r| r.position);
    let gap = spec.head_gap_m.draw(rng);
    let dy = if sample.head_first {
        head_end_y - gap - top.y
    } else {
        foot_end_y + gap - top.y
    };
    let dx = spec.lateral_m.draw(rng) - 0.5 * (min_x + max_x);
    let local = DVec3::new(dx, dy, -min_z);
    // The surface frame is axis-aligned with the room (the table only translates).
    let t = room_from_surface.translation.vector;
    sample.params.translation = local + DVec3::new(t.x, t.y, t.z);
    body.model.forward(&sample.params, &mut posed);
    PlacedPatient {
        sample,
        posed,
        skin_tone,
        surface_from_body_translation: local,
    }
}

/// The patient's surface: skin, with a gown over the trunk and thighs.
pub fn patient_object(world: &mut World, body: &Body, p: &PlacedPatient) {
    let n = body.model.surface_vertex_count();
    let mut mesh = TriMesh::new();
    mesh.positions = p.posed.vertices[..n].iter().map(|v| v.as_vec3()).collect();
    mesh.triangles = body.model.faces().to_vec();
    mesh.recompute_normals();
    let gowned = [
        "pelvis",
        "left_hip",
        "right_hip",
        "spine1",
        "spine2",
        "spine3",
        "left_collar",
        "right_collar",
        "left_shoulder",
        "right_shoulder",
    ]
    .map(|j| crate::body::joints::smpl_index(j).unwrap_or(0));
    let skin = SKIN_TONES[p.skin_tone];
    let albedo: Vec<[f32; 3]> = body
        .model
        .faces()
        .iter()
        .map(|f| {
            let gown = f
                .iter()
                .filter(|i| gowned.contains(&body.model.dominant_joint(**i as usize)))
                .count()
                >= 2;
            if gown { GOWN } else { skin }
        })
        .collect();
    let mut mat = Material::plain(skin);
    mat.triangle_albedo = Some(Arc::new(albedo));
    world.push(ObjectKind::Patient, "patient", mesh, mat);
}

/// Arm boards at the shoulders on both sides (surface frame: the mattress is 0.49 m wide).
pub fn arm_boards(
    world: &mut World,
    p: &PlacedPatient,
    room_from_surface: &Isometry3<f64>,
) -> Vec<TriMesh> {
    let to_surface = room_from_surface.inverse();
    let shoulder = |j: usize| {
        let v = p.posed.joints[j];
        to_surface * nalgebra::Point3::new(v.x, v.y, v.z)
    };
    let y = 0.5 * (shoulder(16).y + shoulder(17).y) - 0.08;
    let m = crate::geometry::iso_to_mat4(room_from_surface);
    let m = glam::Affine3A::from_mat4(m);
    let mut out = Vec::new();
    for side in [1.0f32, -1.0] {
        let mut b = TriMesh::new();
        let (x0, x1) = if side > 0.0 {
            (0.24, 0.9)
        } else {
            (-0.9, -0.24)
        };
        b.add_box(
            Vec3::new(x0, y as f32 - 0.1, -0.03),
            Vec3::new(x1, y as f32 + 0.1, 0.0),
        );
        let b = b.transformed(&m);
        world.push(
            ObjectKind::ArmBoard,
            "arm board",
            b.clone(),
            Material::plain([0.2, 0.22, 0.25]),
        );
        out.push(b);
    }
    out
}

/// The drape: a height field over the table that rests on the body's highest points and falls
/// with a cloth-like slope toward the table and over its sides.
pub fn drape(
    world: &mut World,
    p: &PlacedPatient,
    spec: &DrapeSpec,
    room_from_surface: &Isometry3<f64>,
    head_top_y: f64,
    head_first: bool,
) {
    if !spec.enabled {
        return;
    }
    let to_surface = room_from_surface.inverse();
    let step = 0.02;
    let half_w = 0.245 + spec.overhang_m;
    let (y0, y1) = if head_first {
        (head_top_y - spec.to_head_m, head_top_y - spec.from_head_m)
    } else {
        (head_top_y + spec.from_head_m, head_top_y + spec.to_head_m)
    };
    let (nx, ny) = (
        ((2.0 * half_w) / step).ceil() as usize + 1,
        ((y1 - y0) / step).ceil() as usize + 1,
    );
    let mut h = vec![f64::MIN; nx * ny];
    let idx = |i: usize, j: usize| j * nx + i;
    // The body's height map from above (max z per cell), splatting vertices.
    for v in &p.posed.vertices {
        let s = to_surface * nalgebra::Point3::new(v.x, v.y, v.z);
        let (fi, fj) = ((s.x + half_w) / step, (s.y - y0) / step);
        if fi < 0.0 || fj < 0.0 {
            continue;
        }
        let (i, j) = (fi.round() as usize, fj.round() as usize);
        if i < nx && j < ny {
            let c = &mut h[idx(i, j)];
            *c = c.max(s.z + 0.012);
        }
    }
    // The table supports the cloth at z = 0 within its width; outside, nothing does.
    for j in 0..ny {
        for i in 0..nx {
            let x = -half_w + i as f64 * step;
            if x.abs() <= 0.245 {
                let c = &mut h[idx(i, j)];
                *c = c.max(0.004);
            }
        }
    }
    // Cloth falls from the supports with a slope of about 1 (over the body and table) and 3 beyond
    // the table's edge: repeated relaxation of z >= neighbour - slope * step.
    for _ in 0..60 {
        for j in 0..ny {
            for i in 0..nx {
                let x = -half_w + i as f64 * step;
                let slope = if x.abs() > 0.245 { 3.0 } else { 0.9 };
                let mut best = h[idx(i, j)];
                for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    if a >= 0 && b >= 0 && (a as usize) < nx && (b as usize) < ny {
                        best = best.max(h[idx(a as usize, b as usize)] - slope * step);
                    }
                }
                h[idx(i, j)] = best;
            }
        }
    }
    let floor_local = -0.9;
    let mut mesh = TriMesh::new();
    for j in 0..ny {
        for i in 0..nx {
            let x = -half_w + i as f64 * step;
            let y = y0 + j as f64 * step;
            let z = h[idx(i, j)].max(floor_local);
            let pr = room_from_surface * nalgebra::Point3::new(x, y, z);
            mesh.positions
                .push(Vec3::new(pr.x as f32, pr.y as f32, pr.z as f32));
        }
    }
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = idx(i, j) as u32;
            let b = a + 1;
            let c = a + nx as u32;
            let d = c + 1;
            mesh.triangles.push([a, b, d]);
            mesh.triangles.push([a, d, c]);
        }
    }
    mesh.recompute_normals();
    world.push(ObjectKind::Drape, "drape", mesh, Material::plain(DRAPE));
}
