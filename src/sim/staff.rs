//! Staff who walk between the cameras and the table on scripted paths, so they occlude the patient
//! for a while: standing bodies with a little arm swing, in scrubs.

use std::sync::Arc;

use glam::{DMat3, DVec3};

use crate::body::prior::{align, to_axis_angle};
use crate::body::{Body, BodyParams, N_BETAS, PosedBody};
use crate::geometry::mesh::TriMesh;

use super::scenario::StaffSpec;
use super::world::{Material, ObjectKind, World};

/// Where a member of staff is at time `t`: floor position and heading, or `None` when gone.
pub fn position_at(spec: &StaffSpec, t: f64) -> Option<([f64; 2], f64, f64)> {
    let path = &spec.path_m;
    let first = *path.first()?;
    let walked = ((t - spec.start_s) * spec.speed_m_s).max(0.0);
    let mut left = walked;
    let mut heading = if path.len() > 1 {
        (path[1][1] - first[1]).atan2(path[1][0] - first[0])
    } else {
        0.0
    };
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        heading = (b[1] - a[1]).atan2(b[0] - a[0]);
        if left <= len {
            let f = if len > 0.0 { left / len } else { 0.0 };
            return Some((
                [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f],
                heading,
                walked,
            ));
        }
        left -= len;
    }
    if spec.leave_at_end && walked > 0.0 {
        return None;
    }
    Some((*path.last()?, heading, walked))
}

fn scrubs(name: &str) -> [f32; 3] {
    match name {
        "blue" => [0.1, 0.2, 0.45],
        "teal" => [0.08, 0.35, 0.35],
        "wine" => [0.35, 0.06, 0.1],
        _ => [0.12, 0.36, 0.22],
    }
}

/// The standing pose, facing `heading` (radians from +X), with arm swing from the walked distance.
pub fn standing_params(
    body: &Body,
    betas: [f64; N_BETAS],
    heading: f64,
    walked_m: f64,
) -> BodyParams {
    let m = &body.model;
    let rest: Vec<DVec3> = (0..24)
        .map(|j| m.j_regressor().apply_row(j, m.v_template()))
        .collect();
    let mut p = BodyParams {
        betas,
        ..Default::default()
    };
    let root = DMat3::from_rotation_z(heading + std::f64::consts::FRAC_PI_2)
        * DMat3::from_rotation_x(std::f64::consts::FRAC_PI_2);
    p.pose[0] = to_axis_angle(root);
    let swing = (walked_m * std::f64::consts::PI / 0.75).sin() * 0.25;
    for (sh, el, sign) in [(16usize, 18usize, 1.0f64), (17, 19, -1.0)] {
        let upper = (rest[el] - rest[sh]).normalize();
        let target = DVec3::new(sign * 0.12, -1.0, swing * sign).normalize();
        p.pose[sh] = to_axis_angle(align(upper, target));
    }
    for (hip, sign) in [(1usize, 1.0f64), (2, -1.0)] {
        p.pose[hip] = DVec3::X * (-swing * sign * 0.8);
    }
    p
}

/// Adds the staff present at time `t`.
pub fn staff_objects(
    world: &mut World,
    body: &Body,
    specs: &[StaffSpec],
    betas: &[[f64; N_BETAS]],
    t: f64,
    posed: &mut PosedBody,
) {
    let floor = -f64::from(crate::carm::cadgen::ISO_HEIGHT_M);
    for (i, spec) in specs.iter().enumerate() {
        let Some((xy, heading, walked)) = position_at(spec, t) else {
            continue;
        };
        let mut params = standing_params(
            body,
            betas.get(i).copied().unwrap_or([0.0; N_BETAS]),
            heading,
            walked,
        );
        body.model.forward(&params, posed);
        let n = body.model.surface_vertex_count();
        let min_z = posed.vertices[..n]
            .iter()
            .map(|v| v.z)
            .fold(f64::MAX, f64::min);
        let pelvis = posed.joints[0];
        params.translation = DVec3::new(xy[0] - pelvis.x, xy[1] - pelvis.y, floor - min_z);
        body.model.forward(&params, posed);
        let mut mesh = TriMesh::new();
        mesh.positions = posed.vertices[..n].iter().map(|v| v.as_vec3()).collect();
        mesh.triangles = body.model.faces().to_vec();
        mesh.recompute_normals();
        let skin = super::patient::SKIN_TONES[i % super::patient::SKIN_TONES.len()];
        let cloth = scrubs(&spec.scrubs);
        let bare = [15usize, 20, 21, 22, 23, 12];
        let albedo: Vec<[f32; 3]> = body
            .model
            .faces()
            .iter()
            .map(|f| {
                if bare.contains(&body.model.dominant_joint(f[0] as usize)) {
                    skin
                } else {
                    cloth
                }
            })
            .collect();
        let mut mat = Material::plain(cloth);
        mat.triangle_albedo = Some(Arc::new(albedo));
        world.push(ObjectKind::Staff(i), format!("staff {i}"), mesh, mat);
    }
}
