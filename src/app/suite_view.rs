//! The C-arm and the table in the 3D view: one layer per link visual, whose transforms follow the
//! joint state every frame (nothing is re-uploaded when the C-arm moves).

use std::sync::Arc;

use crate::carm::robot::Robot;
use crate::carm::system::{Suite, SuiteState};
use crate::geometry::iso_to_mat4;
use crate::render3d::scene::MeshVertex;
use crate::render3d::{Geometry, Scene};

/// Layer name prefix of the C-arm's links.
pub const CARM_PREFIX: &str = "40-carm/";
/// Layer name prefix of the table's links.
pub const TABLE_PREFIX: &str = "41-table/";
/// Layer name prefix of the ghost: the C-arm and the table drawn translucent where they would be
/// at a refused move's first contact.
pub const GHOST_PREFIX: &str = "45-ghost/";

/// The ghost's tint: translucent amber (the cells met are solid red).
const GHOST_TINT: [f32; 4] = [1.0, 0.8, 0.35, 0.3];

fn robot_layers(
    scene: &mut Scene,
    robot: &Robot,
    prefix: &str,
) -> Vec<(String, usize, nalgebra::Isometry3<f64>)> {
    scene.remove_prefix(prefix);
    let mut out = Vec::new();
    for (li, link) in robot.links.iter().enumerate() {
        for (vi, vis) in link.visuals.iter().enumerate() {
            let c = vis.color.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
            let vertices = vis
                .mesh
                .positions
                .iter()
                .zip(&vis.mesh.normals)
                .map(|(p, n)| MeshVertex {
                    pos: (*p).into(),
                    normal: (*n).into(),
                    color: c,
                })
                .collect();
            let indices = vis.mesh.triangles.iter().flatten().copied().collect();
            let name = format!("{prefix}{}#{vi}", link.name);
            scene.set(
                &name,
                Geometry::Mesh {
                    vertices: Arc::new(vertices),
                    indices: Arc::new(indices),
                },
            );
            out.push((name, li, vis.link_from_visual));
        }
    }
    out
}

/// The suite's layers and how to place them.
#[derive(Clone, Debug, Default)]
pub struct SuiteView {
    carm: Vec<(String, usize, nalgebra::Isometry3<f64>)>,
    table: Vec<(String, usize, nalgebra::Isometry3<f64>)>,
}

impl SuiteView {
    /// Adds the suite's meshes to the scene (replacing any earlier suite).
    pub fn new(scene: &mut Scene, suite: &Suite) -> Self {
        // A ghost of the suite shown before (its links may have other names).
        scene.remove_prefix(GHOST_PREFIX);
        Self {
            carm: robot_layers(scene, &suite.carm.robot, CARM_PREFIX),
            table: robot_layers(scene, &suite.table.robot, TABLE_PREFIX),
        }
    }

    /// Moves the layers to a joint state.
    pub fn update(&self, scene: &mut Scene, suite: &Suite, state: &SuiteState) {
        let pose = suite.pose(state);
        for (name, link, vis) in &self.carm {
            scene.set_transform(name, iso_to_mat4(&(pose.carm[*link] * vis)));
        }
        for (name, link, vis) in &self.table {
            scene.set_transform(name, iso_to_mat4(&(pose.table[*link] * vis)));
        }
    }

    /// Draws the C-arm and the table a second time, translucent amber, at `state` (a refused
    /// move's first contact, or the test run's sweep as it plays), or removes that ghost
    /// (`None`). The ghost shares the links' geometry.
    pub fn show_ghost(&self, scene: &mut Scene, suite: &Suite, state: Option<&SuiteState>) {
        let Some(state) = state else {
            scene.remove_prefix(GHOST_PREFIX);
            return;
        };
        let pose = suite.pose(state);
        let links = self
            .carm
            .iter()
            .map(|l| (l, &pose.carm))
            .chain(self.table.iter().map(|l| (l, &pose.table)));
        for ((name, link, vis), poses) in links {
            let ghost = format!("{GHOST_PREFIX}{name}");
            if scene.get(&ghost).is_none() {
                let Some(geometry) = scene.get(name).map(|l| l.geometry.clone()) else {
                    continue;
                };
                scene.set(&ghost, geometry);
                scene.set_tint(&ghost, GHOST_TINT);
            }
            scene.set_transform(&ghost, iso_to_mat4(&(poses[*link] * vis)));
        }
    }
}
