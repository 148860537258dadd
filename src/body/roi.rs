//! Anatomical targets (regions of interest) defined on the body mesh.
//!
//! Each target is a weighted set of mesh vertices and a depth into the body along the surface
//! normal there, so its location follows any pose and shape. The sets are found once per model
//! from its rest-pose geometry with rules that hold for any SMPL-format mesh (ours or an official
//! SMPL file):
//!
//! - head top: the crown; head centre: the centroid of the head;
//! - chest and abdomen: the middle of the body's cross-section, front and back surface points
//!   averaged, at the level of the spine3 and spine1 joints;
//! - radial artery: the palmar-radial surface of the forearm 2.5 cm proximal to the wrist joint,
//!   3 mm deep; the thumb side is the side facing the body's front in the rest pose (true for both
//!   the T-pose of SMPL and the A-pose of the default model);
//! - femoral artery: the front of the groin below the hip joint, a fifth of the way toward the
//!   midline, 25 mm deep;
//! - knee: the centroid of the leg's cross-section at the knee joint.

use glam::DVec3;

use super::joints::smpl_index;
use super::model::{BodyModel, PosedBody};

/// The named targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RoiId {
    /// The top of the head.
    HeadTop,
    /// The centre of the head (head CBCT).
    HeadCenter,
    /// The centre of the chest.
    Chest,
    /// The centre of the abdomen.
    Abdomen,
    /// Left radial artery.
    RadialArteryLeft,
    /// Right radial artery.
    RadialArteryRight,
    /// Left femoral artery.
    FemoralArteryLeft,
    /// Right femoral artery.
    FemoralArteryRight,
    /// Left knee.
    KneeLeft,
    /// Right knee.
    KneeRight,
}

impl RoiId {
    /// Every target, in menu order.
    pub const ALL: [RoiId; 10] = [
        RoiId::HeadTop,
        RoiId::HeadCenter,
        RoiId::Chest,
        RoiId::Abdomen,
        RoiId::RadialArteryRight,
        RoiId::RadialArteryLeft,
        RoiId::FemoralArteryRight,
        RoiId::FemoralArteryLeft,
        RoiId::KneeRight,
        RoiId::KneeLeft,
    ];

    /// The label the operator sees.
    pub fn label(self) -> &'static str {
        match self {
            Self::HeadTop => "Head top",
            Self::HeadCenter => "Head centre",
            Self::Chest => "Chest",
            Self::Abdomen => "Abdomen",
            Self::RadialArteryLeft => "Left radial artery",
            Self::RadialArteryRight => "Right radial artery",
            Self::FemoralArteryLeft => "Left femoral artery",
            Self::FemoralArteryRight => "Right femoral artery",
            Self::KneeLeft => "Left knee",
            Self::KneeRight => "Right knee",
        }
    }

    /// A stable identifier for files and the command line.
    pub fn key(self) -> &'static str {
        match self {
            Self::HeadTop => "head_top",
            Self::HeadCenter => "head_center",
            Self::Chest => "chest",
            Self::Abdomen => "abdomen",
            Self::RadialArteryLeft => "radial_artery_left",
            Self::RadialArteryRight => "radial_artery_right",
            Self::FemoralArteryLeft => "femoral_artery_left",
            Self::FemoralArteryRight => "femoral_artery_right",
            Self::KneeLeft => "knee_left",
            Self::KneeRight => "knee_right",
        }
    }

    /// The joints (of the paper's 15, [`super::joints::PAPER15`]) whose places chiefly place
    /// this target: where one of them is doubted, so is the target.
    pub fn anchor_joints(self) -> &'static [&'static str] {
        match self {
            Self::HeadTop | Self::HeadCenter => &["head_top", "nose", "neck"],
            Self::Chest => &["neck", "right_shoulder", "left_shoulder"],
            Self::Abdomen => &["right_hip", "left_hip"],
            Self::RadialArteryLeft => &["left_wrist", "left_elbow"],
            Self::RadialArteryRight => &["right_wrist", "right_elbow"],
            Self::FemoralArteryLeft => &["left_hip"],
            Self::FemoralArteryRight => &["right_hip"],
            Self::KneeLeft => &["left_knee"],
            Self::KneeRight => &["right_knee"],
        }
    }

    /// Parses [`RoiId::key`].
    pub fn from_key(key: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.key() == key)
    }

    /// What the target is, for tooltips.
    pub fn description(self) -> &'static str {
        match self {
            Self::HeadTop => "Vertex of the skull, on the surface",
            Self::HeadCenter => "Centre of the head, for head and neuro CBCT",
            Self::Chest => "Centre of the chest at the level of the heart",
            Self::Abdomen => "Centre of the abdomen at the level of the lower spine",
            Self::RadialArteryLeft | Self::RadialArteryRight => {
                "Palmar wrist on the thumb side, 2.5 cm proximal to the crease, 3 mm deep"
            }
            Self::FemoralArteryLeft | Self::FemoralArteryRight => {
                "Groin below the inguinal ligament, 25 mm deep"
            }
            Self::KneeLeft | Self::KneeRight => "Centre of the knee joint",
        }
    }

    /// The scan protocol this target goes with (a file in `assets/protocols/`).
    pub fn protocol(self) -> &'static str {
        match self {
            Self::HeadTop | Self::HeadCenter => "head-cbct-200",
            Self::Chest => "chest-cbct",
            Self::Abdomen => "abdomen-cbct",
            Self::RadialArteryLeft | Self::RadialArteryRight => "wrist-dsa",
            Self::FemoralArteryLeft | Self::FemoralArteryRight => "femoral-dsa",
            Self::KneeLeft | Self::KneeRight => "knee-cbct",
        }
    }
}

/// One target's definition on a model.
#[derive(Clone, Debug)]
pub struct RoiDef {
    /// Which target.
    pub id: RoiId,
    /// Weighted vertices (weights sum to 1).
    pub vertices: Vec<(u32, f64)>,
    /// How far below the surface, along the inward normal, metres.
    pub depth_m: f64,
    /// Faces around the vertices, for the normal.
    faces: Vec<[u32; 3]>,
}

/// A target located on a posed body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoiLocation {
    /// Which target.
    pub id: RoiId,
    /// Where, in the room frame.
    pub position: DVec3,
    /// The outward surface normal there (zero for interior targets).
    pub normal: DVec3,
}

/// The targets of one model.
#[derive(Clone, Debug)]
pub struct RoiSet {
    defs: Vec<RoiDef>,
}

impl RoiSet {
    /// Finds the targets on a model's rest-pose mesh.
    pub fn for_model(model: &BodyModel) -> Self {
        let geo = Geometry::new(model);
        let defs = RoiId::ALL
            .into_iter()
            .filter_map(|id| {
                let (vertices, depth_m) = geo.define(id)?;
                let faces = if depth_m > 0.0 {
                    geo.faces_around(&vertices)
                } else {
                    Vec::new()
                };
                Some(RoiDef {
                    id,
                    vertices,
                    depth_m,
                    faces,
                })
            })
            .collect();
        Self { defs }
    }

    /// The definitions.
    pub fn defs(&self) -> &[RoiDef] {
        &self.defs
    }

    /// Locates one target on a posed body.
    pub fn locate(&self, id: RoiId, posed: &PosedBody) -> Option<RoiLocation> {
        let def = self.defs.iter().find(|d| d.id == id)?;
        let mut surface = DVec3::ZERO;
        for (i, w) in &def.vertices {
            surface += *posed.vertices.get(*i as usize)? * *w;
        }
        self.locate_at(id, surface, |i| posed.vertices.get(i as usize).copied())
    }

    /// The vertices of the faces the targets' normals are taken from.
    pub fn face_vertices(&self) -> Vec<u32> {
        let mut out: Vec<u32> = self
            .defs
            .iter()
            .flat_map(|d| d.faces.iter().flatten().copied())
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Locates one target from its posed surface point (its weighted vertices, posed) and the
    /// posed positions of [`RoiSet::face_vertices`] that `vertex` gives, without the rest of
    /// the mesh. `None` when the model has no such target or a vertex it reads is missing.
    pub fn locate_at(
        &self,
        id: RoiId,
        surface: DVec3,
        vertex: impl Fn(u32) -> Option<DVec3>,
    ) -> Option<RoiLocation> {
        let def = self.defs.iter().find(|d| d.id == id)?;
        let mut normal = DVec3::ZERO;
        for [a, b, c] in &def.faces {
            let (pa, pb, pc) = (vertex(*a)?, vertex(*b)?, vertex(*c)?);
            normal += (pb - pa).cross(pc - pa);
        }
        let normal = normal.normalize_or_zero();
        Some(RoiLocation {
            id,
            position: surface - normal * def.depth_m,
            normal,
        })
    }

    /// Locates every target.
    pub fn locate_all(&self, posed: &PosedBody) -> Vec<RoiLocation> {
        self.defs
            .iter()
            .filter_map(|d| self.locate(d.id, posed))
            .collect()
    }
}

struct Geometry<'a> {
    model: &'a BodyModel,
    v: &'a [DVec3],
    joints: [DVec3; 24],
    dominant: Vec<usize>,
}

impl<'a> Geometry<'a> {
    fn new(model: &'a BodyModel) -> Self {
        let v = model.v_template();
        let mut joints = [DVec3::ZERO; 24];
        for (j, slot) in joints.iter_mut().enumerate() {
            *slot = model.j_regressor().apply_row(j, v);
        }
        let dominant = (0..model.surface_vertex_count())
            .map(|i| model.dominant_joint(i))
            .collect();
        Self {
            model,
            v,
            joints,
            dominant,
        }
    }

    fn joint(&self, name: &str) -> DVec3 {
        smpl_index(name).map_or(DVec3::ZERO, |j| self.joints[j])
    }

    fn verts_of(&self, parts: &[&str]) -> Vec<usize> {
        let ids: Vec<usize> = parts.iter().filter_map(|p| smpl_index(p)).collect();
        (0..self.dominant.len())
            .filter(|i| ids.contains(&self.dominant[*i]))
            .collect()
    }

    fn patch(&self, candidates: &[usize], centre: usize, k: usize) -> Vec<(u32, f64)> {
        let c = self.v[centre];
        let mut near: Vec<usize> = candidates.to_vec();
        near.sort_by(|a, b| {
            (self.v[*a] - c)
                .length_squared()
                .total_cmp(&(self.v[*b] - c).length_squared())
        });
        near.truncate(k.max(1));
        let w = 1.0 / near.len() as f64;
        near.into_iter().map(|i| (i as u32, w)).collect()
    }

    fn argmax(&self, candidates: &[usize], score: impl Fn(DVec3) -> f64) -> Option<usize> {
        candidates
            .iter()
            .copied()
            .max_by(|a, b| score(self.v[*a]).total_cmp(&score(self.v[*b])))
    }

    fn centroid(ids: &[usize]) -> Option<Vec<(u32, f64)>> {
        (!ids.is_empty()).then(|| {
            ids.iter()
                .map(|i| (*i as u32, 1.0 / ids.len() as f64))
                .collect()
        })
    }

    /// The middle of the cross-section at height `y` (front and back patches averaged).
    fn cross_section_centre(&self, parts: &[&str], y: f64, x: f64) -> Option<Vec<(u32, f64)>> {
        let band: Vec<usize> = self
            .verts_of(parts)
            .into_iter()
            .filter(|i| (self.v[*i].y - y).abs() < 0.02 && (self.v[*i].x - x).abs() < 0.04)
            .collect();
        let front = self.argmax(&band, |p| p.z)?;
        let back = self.argmax(&band, |p| -p.z)?;
        let mut out = self.patch(&band, front, 4);
        out.extend(self.patch(&band, back, 4));
        Some(out.into_iter().map(|(i, w)| (i, w * 0.5)).collect())
    }

    fn define(&self, id: RoiId) -> Option<(Vec<(u32, f64)>, f64)> {
        Some(match id {
            RoiId::HeadTop => {
                let head = self.verts_of(&["head"]);
                let top = self.argmax(&head, |p| p.y)?;
                (self.patch(&head, top, 6), 0.0)
            }
            RoiId::HeadCenter => (Self::centroid(&self.verts_of(&["head"]))?, 0.0),
            RoiId::Chest => (
                self.cross_section_centre(&["spine2", "spine3"], self.joint("spine3").y, 0.0)?,
                0.0,
            ),
            RoiId::Abdomen => (
                self.cross_section_centre(&["spine1", "pelvis"], self.joint("spine1").y, 0.0)?,
                0.0,
            ),
            RoiId::RadialArteryLeft | RoiId::RadialArteryRight => {
                let left = id == RoiId::RadialArteryLeft;
                let (elbow, wrist) = if left {
                    ("left_elbow", "left_wrist")
                } else {
                    ("right_elbow", "right_wrist")
                };
                let (e, w) = (self.joint(elbow), self.joint(wrist));
                let axis = (w - e).normalize_or_zero();
                let radial = (DVec3::Z - axis * axis.z).normalize_or_zero();
                let side = if left { 1.0 } else { -1.0 };
                let palmar = axis.cross(radial) * side;
                let dir = (palmar * 0.8 + radial * 0.6).normalize_or_zero();
                let site = w - axis * 0.025;
                let band: Vec<usize> = self
                    .verts_of(&[elbow, wrist])
                    .into_iter()
                    .filter(|i| (self.v[*i] - site).dot(axis).abs() < 0.012)
                    .collect();
                let best = self.argmax(&band, |p| (p - site).dot(dir))?;
                (self.patch(&band, best, 4), 0.003)
            }
            RoiId::FemoralArteryLeft | RoiId::FemoralArteryRight => {
                let hip = self.joint(if id == RoiId::FemoralArteryLeft {
                    "left_hip"
                } else {
                    "right_hip"
                });
                let (side_part, x) = (
                    if id == RoiId::FemoralArteryLeft {
                        "left_hip"
                    } else {
                        "right_hip"
                    },
                    hip.x * 0.8,
                );
                let y = hip.y - 0.03;
                let band: Vec<usize> = self
                    .verts_of(&["pelvis", side_part])
                    .into_iter()
                    .filter(|i| (self.v[*i].y - y).abs() < 0.02 && (self.v[*i].x - x).abs() < 0.02)
                    .collect();
                let front = self.argmax(&band, |p| p.z)?;
                (self.patch(&band, front, 4), 0.025)
            }
            RoiId::KneeLeft | RoiId::KneeRight => {
                let (knee, parts) = if id == RoiId::KneeLeft {
                    ("left_knee", ["left_hip", "left_knee"])
                } else {
                    ("right_knee", ["right_hip", "right_knee"])
                };
                let k = self.joint(knee);
                let ring: Vec<usize> = self
                    .verts_of(&parts)
                    .into_iter()
                    .filter(|i| (self.v[*i].y - k.y).abs() < 0.015)
                    .collect();
                (Self::centroid(&ring)?, 0.0)
            }
        })
    }

    fn faces_around(&self, vertices: &[(u32, f64)]) -> Vec<[u32; 3]> {
        self.model
            .faces()
            .iter()
            .filter(|f| f.iter().any(|i| vertices.iter().any(|(v, _)| v == i)))
            .copied()
            .collect()
    }
}
