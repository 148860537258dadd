//! Robots described in URDF: links with their meshes, joints with axes and limits.
//!
//! Any URDF with fixed, revolute, continuous and prismatic joints loads (parsed by `urdf-rs`).
//! Mesh paths are resolved relative to the URDF file (`package://` prefixes are stripped to the
//! same). A missing or unreadable mesh is an error that names the URDF, the link and the file.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::mesh::TriMesh;

/// What can go wrong loading a robot.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF could not be read or parsed.
    #[error("URDF {path}: {reason}")]
    Urdf {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A mesh the URDF names could not be loaded.
    #[error("URDF {urdf}: link '{link}': mesh {mesh}: {reason}")]
    Mesh {
        /// The URDF.
        urdf: String,
        /// The link.
        link: String,
        /// The mesh file as resolved.
        mesh: String,
        /// What went wrong.
        reason: String,
    },
}

/// The largest extent a link's mesh may have, metres. The longest part of the shipped models
/// is the ceiling C-arm's rail, 6.5 m; one over 50 m is in other units (most often
/// millimetres), which would have every test run and move check sample a C-arm a thousand
/// times its size.
pub const MAX_MESH_EXTENT_M: f32 = 50.0;

/// Checks that a mesh (after the URDF's scale) has finite vertices and is no larger than
/// [`MAX_MESH_EXTENT_M`]; the reason when not.
fn check_extent(m: &TriMesh) -> Result<(), String> {
    if m.positions.iter().any(|p| !p.is_finite()) {
        return Err("it has a vertex that is not a finite number".into());
    }
    let extent = m.bounds().map_or(0.0, |(lo, hi)| (hi - lo).max_element());
    if extent > MAX_MESH_EXTENT_M {
        return Err(format!(
            "it spans {extent:.0} m, more than the {MAX_MESH_EXTENT_M:.0} m any part of a suite \
             can: its coordinates look like millimetres (URDF meshes are in metres; give \
             the mesh scale=\"0.001 0.001 0.001\" in the URDF)"
        ));
    }
    Ok(())
}

/// A joint's kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid.
    Fixed,
    /// Rotates about its axis within limits (radians).
    Revolute,
    /// Rotates about its axis without limits.
    Continuous,
    /// Slides along its axis within limits (metres).
    Prismatic,
}

/// A joint.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Its name.
    pub name: String,
    /// Its kind.
    pub kind: JointKind,
    /// The parent link's index.
    pub parent: usize,
    /// The child link's index.
    pub child: usize,
    /// Child frame in the parent frame at zero joint value.
    pub parent_from_child: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Lower limit (rad or m).
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Velocity limit (rad/s or m/s).
    pub velocity: f64,
    /// Acceleration limit, if the URDF gives one.
    pub acceleration: Option<f64>,
}

impl Joint {
    /// True for joints that move.
    pub fn is_movable(&self) -> bool {
        self.kind != JointKind::Fixed
    }

    /// The joint's transform at a value.
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => Isometry3::identity(),
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(self.axis), q),
            ),
            JointKind::Prismatic => {
                Isometry3::translation(self.axis.x * q, self.axis.y * q, self.axis.z * q)
            }
        }
    }

    /// Clamps a value into the limits.
    pub fn clamp(&self, q: f64) -> f64 {
        match self.kind {
            JointKind::Continuous | JointKind::Fixed => q,
            _ => q.clamp(self.lower, self.upper),
        }
    }

    /// True for an angle joint.
    pub fn is_angular(&self) -> bool {
        matches!(self.kind, JointKind::Revolute | JointKind::Continuous)
    }
}

/// A visual of a link: a mesh with its pose and colour.
#[derive(Clone, Debug)]
pub struct Visual {
    /// The mesh, in the visual's frame.
    pub mesh: Arc<TriMesh>,
    /// The visual in the link frame.
    pub link_from_visual: Isometry3<f64>,
    /// sRGB colour with alpha, 0..1.
    pub color: [f32; 4],
    /// Where the mesh came from.
    pub source: PathBuf,
}

/// A link.
#[derive(Clone, Debug)]
pub struct Link {
    /// Its name.
    pub name: String,
    /// Its visuals.
    pub visuals: Vec<Visual>,
}

/// A loaded robot.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The robot's name.
    pub name: String,
    /// Links; index 0 is the root.
    pub links: Vec<Link>,
    /// Joints in an order where every parent link comes before its child.
    pub joints: Vec<Joint>,
    /// The movable joints' indices into `joints`, in the order of joint-value vectors.
    pub movable: Vec<usize>,
    /// Where it was loaded from.
    pub path: PathBuf,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

impl Robot {
    /// Loads a URDF and its meshes.
    pub fn load(path: &Path) -> Result<Self, RobotError> {
        let ps = path.display().to_string();
        let urdf_err = |reason: String| RobotError::Urdf {
            path: ps.clone(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| urdf_err(e.to_string()))?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| urdf_err(e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let index: HashMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        // The root is the link that is nobody's child.
        let children: std::collections::HashSet<&str> =
            robot.joints.iter().map(|j| j.child.link.as_str()).collect();
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !children.contains(n))
            .collect();
        if roots.len() != 1 {
            return Err(urdf_err(format!(
                "expected one root link, found {}: {roots:?}",
                roots.len()
            )));
        }
        // Meshes read once per file and scale (two visuals may scale one file differently).
        let mut mesh_cache: HashMap<(PathBuf, [u64; 3]), Arc<TriMesh>> = HashMap::new();
        let mut links = Vec::with_capacity(robot.links.len());
        for l in &robot.links {
            let mut visuals = Vec::new();
            for v in &l.visual {
                let urdf_rs::Geometry::Mesh { filename, scale } = &v.geometry else {
                    continue;
                };
                let rel = filename
                    .trim_start_matches("package://")
                    .trim_start_matches("file://");
                let file = dir.join(rel);
                let key = (
                    file.clone(),
                    scale
                        .as_ref()
                        .map_or([1f64.to_bits(); 3], |s| s.0.map(f64::to_bits)),
                );
                let mesh = match mesh_cache.get(&key) {
                    Some(m) => m.clone(),
                    None => {
                        let mut m = TriMesh::read_obj(&file).map_err(|e| RobotError::Mesh {
                            urdf: ps.clone(),
                            link: l.name.clone(),
                            mesh: file.display().to_string(),
                            reason: match e {
                                crate::geometry::mesh::MeshError::Read { reason, .. } => reason,
                            },
                        })?;
                        if let Some(s) = scale {
                            let s = glam::Vec3::new(s.0[0] as f32, s.0[1] as f32, s.0[2] as f32);
                            m.positions.iter_mut().for_each(|p| *p *= s);
                        }
                        check_extent(&m).map_err(|reason| RobotError::Mesh {
                            urdf: ps.clone(),
                            link: l.name.clone(),
                            mesh: file.display().to_string(),
                            reason,
                        })?;
                        let m = Arc::new(m);
                        mesh_cache.insert(key, m.clone());
                        m
                    }
                };
                let color = v
                    .material
                    .as_ref()
                    .and_then(|m| m.color.as_ref())
                    .map(|c| c.rgba.0.map(|x| x as f32))
                    .unwrap_or([0.7, 0.72, 0.75, 1.0]);
                visuals.push(Visual {
                    mesh,
                    link_from_visual: pose(&v.origin),
                    color,
                    source: file,
                });
            }
            links.push(Link {
                name: l.name.clone(),
                visuals,
            });
        }
        // Order joints from the root outward.
        let mut joints = Vec::new();
        let mut frontier = vec![index[roots[0]]];
        // A link reached twice is a loop (or two parents): a tree has one way to each link.
        let mut reached = vec![false; links.len()];
        reached[index[roots[0]]] = true;
        while let Some(link) = frontier.pop() {
            for j in robot
                .joints
                .iter()
                .filter(|j| index.get(j.parent.link.as_str()) == Some(&link))
            {
                let child = *index.get(j.child.link.as_str()).ok_or_else(|| {
                    urdf_err(format!(
                        "joint '{}' names a missing child link '{}'",
                        j.name, j.child.link
                    ))
                })?;
                let kind = match j.joint_type {
                    urdf_rs::JointType::Fixed => JointKind::Fixed,
                    urdf_rs::JointType::Revolute => JointKind::Revolute,
                    urdf_rs::JointType::Continuous => JointKind::Continuous,
                    urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                    ref other => {
                        return Err(urdf_err(format!(
                            "joint '{}' has unsupported type {other:?}",
                            j.name
                        )));
                    }
                };
                let axis = Vector3::from(j.axis.xyz.0);
                if kind != JointKind::Fixed && axis.norm() < 1e-9 {
                    return Err(urdf_err(format!("joint '{}' has a zero axis", j.name)));
                }
                if matches!(kind, JointKind::Revolute | JointKind::Prismatic)
                    && (j.limit.lower > j.limit.upper
                        || j.limit.lower.is_nan()
                        || j.limit.upper.is_nan())
                {
                    return Err(urdf_err(format!(
                        "joint '{}' has limits {} > {}",
                        j.name, j.limit.lower, j.limit.upper
                    )));
                }
                joints.push(Joint {
                    name: j.name.clone(),
                    kind,
                    parent: link,
                    child,
                    parent_from_child: pose(&j.origin),
                    axis: if axis.norm() > 0.0 {
                        axis.normalize()
                    } else {
                        Vector3::x()
                    },
                    lower: j.limit.lower,
                    upper: j.limit.upper,
                    velocity: if j.limit.velocity > 0.0 {
                        j.limit.velocity
                    } else {
                        0.2
                    },
                    acceleration: (j.limit.acceleration.is_finite() && j.limit.acceleration > 0.0)
                        .then_some(j.limit.acceleration),
                });
                if std::mem::replace(&mut reached[child], true) {
                    return Err(urdf_err(format!(
                        "joint '{}' leads back to link '{}', which is reached another way: the joints must form a tree",
                        j.name, j.child.link
                    )));
                }
                frontier.push(child);
            }
        }
        if joints.len() != robot.joints.len() {
            return Err(urdf_err("some joints are not connected to the root".into()));
        }
        // Put the root at index 0 by swapping, so link 0 is always the base.
        let root = index[roots[0]];
        if root != 0 {
            links.swap(0, root);
            for j in &mut joints {
                for l in [&mut j.parent, &mut j.child] {
                    if *l == 0 {
                        *l = root;
                    } else if *l == root {
                        *l = 0;
                    }
                }
            }
        }
        let movable = joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.is_movable())
            .map(|(i, _)| i)
            .collect();
        Ok(Self {
            name: robot.name,
            links,
            joints,
            movable,
            path: path.to_owned(),
        })
    }

    /// The index of a link by name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The position of a movable joint in joint-value vectors.
    pub fn joint_slot(&self, name: &str) -> Option<usize> {
        self.movable
            .iter()
            .position(|&j| self.joints[j].name == name)
    }

    /// The movable joint at a slot.
    pub fn movable_joint(&self, slot: usize) -> &Joint {
        &self.joints[self.movable[slot]]
    }

    /// The names of the movable joints, in slot order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.movable
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// Each link's pose in the robot's root frame for the given joint values (slot order).
    pub fn forward(&self, q: &[f64], out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        out.resize(self.links.len(), Isometry3::identity());
        let mut slot = 0;
        for j in &self.joints {
            let value = if j.is_movable() {
                let v = q.get(slot).copied().unwrap_or(0.0);
                slot += 1;
                v
            } else {
                0.0
            };
            out[j.child] = out[j.parent] * j.parent_from_child * j.motion(value);
        }
    }

    /// The first out-of-limit joint in `q`, with how far past the limit it is.
    pub fn limit_violation(&self, q: &[f64]) -> Option<(String, f64)> {
        for (slot, &ji) in self.movable.iter().enumerate() {
            let j = &self.joints[ji];
            let v = q.get(slot).copied().unwrap_or(0.0);
            if !v.is_finite() {
                // Not a position at all: past any limit.
                return Some((j.name.clone(), v));
            }
            if matches!(j.kind, JointKind::Revolute | JointKind::Prismatic) {
                if v < j.lower - 1e-9 {
                    return Some((j.name.clone(), v - j.lower));
                }
                if v > j.upper + 1e-9 {
                    return Some((j.name.clone(), v - j.upper));
                }
            }
        }
        None
    }
}
