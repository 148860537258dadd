//! The simulated world at one instant: every surface the cameras can see, in the room frame,
//! with its material and what it is (for ground truth).

use std::sync::Arc;

use glam::{Affine3A, Quat, Vec3};

use crate::carm::system::{Suite, SuiteState};
use crate::geometry::mesh::TriMesh;

/// What a surface belongs to.
#[derive(Clone, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", content = "index", rename_all = "snake_case")]
pub enum ObjectKind {
    /// The floor and the walls.
    Room,
    /// The patient table (any link).
    Table,
    /// The C-arm (any link).
    CArm,
    /// The patient's skin and gown.
    Patient,
    /// The drape over the patient.
    Drape,
    /// An arm board.
    ArmBoard,
    /// A member of staff, by index.
    Staff(usize),
    /// A piece of equipment, by index.
    Equipment(usize),
    /// A calibration marker, by id.
    Marker(u32),
}

impl ObjectKind {
    /// True for what the C-arm may hit (everything but itself, the room and markers).
    pub fn is_obstacle(&self) -> bool {
        !matches!(self, Self::Room | Self::CArm | Self::Marker(_))
    }
}

/// How a surface looks to the sensors.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Linear albedo, one for the whole object.
    pub albedo: [f32; 3],
    /// Per-triangle albedo (overrides `albedo` where present).
    pub triangle_albedo: Option<Arc<Vec<[f32; 3]>>>,
    /// The depth sensor loses it often (dark or shiny).
    pub hard_for_depth: bool,
    /// A marker pattern: the code, drawn over the quad's (u, v) in [0, 1]².
    pub marker_code: Option<u16>,
}

impl Material {
    /// A plain material.
    pub fn plain(albedo: [f32; 3]) -> Self {
        Self {
            albedo,
            triangle_albedo: None,
            hard_for_depth: false,
            marker_code: None,
        }
    }
}

/// One surface.
#[derive(Clone, Debug)]
pub struct Object {
    /// What it is.
    pub kind: ObjectKind,
    /// A name for reports ("C-arm c_arc", "IV pole").
    pub name: String,
    /// The mesh in the room frame.
    pub mesh: Arc<TriMesh>,
    /// Its material.
    pub material: Material,
}

/// The world at one instant.
#[derive(Clone, Debug, Default)]
pub struct World {
    /// Every surface.
    pub objects: Vec<Object>,
}

impl World {
    /// Adds a surface.
    pub fn push(
        &mut self,
        kind: ObjectKind,
        name: impl Into<String>,
        mesh: TriMesh,
        material: Material,
    ) {
        self.objects.push(Object {
            kind,
            name: name.into(),
            mesh: Arc::new(mesh),
            material,
        });
    }

    /// Adds an already shared mesh.
    pub fn push_shared(
        &mut self,
        kind: ObjectKind,
        name: impl Into<String>,
        mesh: Arc<TriMesh>,
        material: Material,
    ) {
        self.objects.push(Object {
            kind,
            name: name.into(),
            mesh,
            material,
        });
    }

    /// The number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.objects.iter().map(|o| o.mesh.triangles.len()).sum()
    }
}

/// The room: a floor and four walls.
pub fn room_objects(world: &mut World) {
    let floor_z = -crate::carm::cadgen::ISO_HEIGHT_M;
    let mut floor = TriMesh::new();
    floor.add_box(
        Vec3::new(-3.5, -4.2, floor_z - 0.02),
        Vec3::new(3.5, 4.5, floor_z),
    );
    world.push(
        ObjectKind::Room,
        "floor",
        floor,
        Material::plain([0.42, 0.43, 0.42]),
    );
    let mut walls = TriMesh::new();
    let top = floor_z + 2.9;
    walls.add_box(Vec3::new(3.5, -4.2, floor_z), Vec3::new(3.6, 4.5, top));
    walls.add_box(Vec3::new(-3.6, -4.2, floor_z), Vec3::new(-3.5, 4.5, top));
    walls.add_box(Vec3::new(-3.6, -4.3, floor_z), Vec3::new(3.6, -4.2, top));
    walls.add_box(Vec3::new(-3.6, 4.5, floor_z), Vec3::new(3.6, 4.6, top));
    world.push(
        ObjectKind::Room,
        "walls",
        walls,
        Material::plain([0.7, 0.72, 0.7]),
    );
}

/// Places a robot's link meshes in the room.
pub fn robot_objects(world: &mut World, suite: &Suite, state: &SuiteState) {
    let pose = suite.pose(state);
    for (robot, poses, kind) in [
        (&suite.carm.robot, &pose.carm, ObjectKind::CArm),
        (&suite.table.robot, &pose.table, ObjectKind::Table),
    ] {
        for (li, link) in robot.links.iter().enumerate() {
            for vis in &link.visuals {
                let m = crate::geometry::iso_to_mat4(&(poses[li] * vis.link_from_visual));
                let mesh = vis.mesh.transformed(&Affine3A::from_mat4(m));
                let c = vis.color;
                // URDF colours are sRGB; the renderer works in linear light.
                let albedo = [
                    srgb_to_linear(c[0]),
                    srgb_to_linear(c[1]),
                    srgb_to_linear(c[2]),
                ];
                let prefix = if kind == ObjectKind::CArm {
                    "C-arm"
                } else {
                    "table"
                };
                let mut mat = Material::plain(albedo);
                mat.hard_for_depth = albedo.iter().sum::<f32>() < 0.12;
                world.push(kind.clone(), format!("{prefix} {}", link.name), mesh, mat);
            }
        }
    }
}

/// sRGB (0..1) to linear.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear (0..1) to sRGB.
pub fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A piece of equipment at a floor position and heading.
pub fn equipment_objects(
    world: &mut World,
    index: usize,
    kind: super::scenario::EquipmentKind,
    position: [f64; 2],
    yaw_rad: f64,
    height_m: Option<f64>,
) {
    let floor_z = -crate::carm::cadgen::ISO_HEIGHT_M;
    let m = Affine3A::from_rotation_translation(
        Quat::from_rotation_z(yaw_rad as f32),
        Vec3::new(position[0] as f32, position[1] as f32, floor_z),
    );
    for part in super::equipment::parts(kind, height_m) {
        let mut mat = Material::plain(part.albedo);
        mat.hard_for_depth = part.hard_for_depth;
        world.push(
            ObjectKind::Equipment(index),
            super::equipment::label(kind),
            part.mesh.transformed(&m),
            mat,
        );
    }
}

/// Markers: the white plate and the patterned square (a quad whose vertices carry u, v in order
/// top-left, top-right, bottom-right, bottom-left).
pub fn marker_objects(
    world: &mut World,
    markers: &[super::markers::Marker],
    room_from_table_top: &nalgebra::Isometry3<f64>,
) {
    let dict = super::markers::dictionary();
    let table = Affine3A::from_mat4(crate::geometry::iso_to_mat4(room_from_table_top));
    for m in markers {
        let to_room = |p: Vec3| match m.mount {
            super::markers::MarkerMount::Room => p,
            super::markers::MarkerMount::TableTop => table.transform_point3(p),
        };
        let n_local =
            Vec3::new(m.normal[0] as f32, m.normal[1] as f32, m.normal[2] as f32).normalize();
        let corners = m.corners().map(|c| to_room(c + n_local * 0.0003));
        let normal = match m.mount {
            super::markers::MarkerMount::Room => n_local,
            super::markers::MarkerMount::TableTop => table.transform_vector3(n_local),
        };
        // White plate, 1.5 × the marker.
        let centre = (corners[0] + corners[2]) * 0.5;
        let plate: Vec<Vec3> = corners
            .iter()
            .map(|c| centre + (*c - centre) * 1.5 - normal * 0.0002)
            .collect();
        let quad = |pts: [Vec3; 4]| {
            let mut t = TriMesh::new();
            t.positions.extend_from_slice(&pts);
            t.normals.extend_from_slice(&[normal; 4]);
            t.triangles.push([0, 2, 1]);
            t.triangles.push([0, 3, 2]);
            let [a, b, c] = t.triangles[0].map(|i| t.positions[i as usize]);
            if (b - a).cross(c - a).dot(normal) < 0.0 {
                t.triangles = vec![[0, 1, 2], [0, 2, 3]];
            }
            t
        };
        world.push(
            ObjectKind::Marker(m.id),
            format!("marker {} plate", m.id),
            quad([plate[0], plate[1], plate[2], plate[3]]),
            Material::plain([0.85, 0.85, 0.85]),
        );
        let code = dict.get(m.id as usize).copied().unwrap_or(0);
        let mut mat = Material::plain([0.85, 0.85, 0.85]);
        mat.marker_code = Some(code);
        world.push(
            ObjectKind::Marker(m.id),
            format!("marker {}", m.id),
            quad(corners),
            mat,
        );
    }
}
