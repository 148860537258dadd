//! The SMPL-format body model: loading, validation and the forward pass.
//!
//! A model file is an `.npz` with the keys of the official SMPL release: `v_template (V,3)`,
//! `shapedirs (V,3,B)`, `posedirs (V,3,207)`, `J_regressor (24,V)`, `weights (V,24)`,
//! `kintree_table (2,24)` and `f (F,3)`. Optional `kp15_regressor (15,V)` and
//! `coco17_regressor (17,V)` give keypoint regressors; without them they are built from the
//! joints and the mesh ([`super::keypoints`]).
//!
//! The forward pass follows SMPL: shape blend shapes, pose correctives (skipped when `posedirs`
//! are all zero), joint regression, and linear blend skinning. It writes into a reusable
//! [`PosedBody`] and allocates nothing per call.
//!
//! Body frame (SMPL's): +Y up (toward the head), +Z forward (the face), +X the body's left.

use std::path::Path;

use glam::{DAffine3, DMat3, DVec3};

use super::joints::SMPL24;
use super::npz::{Npz, NpzError};

/// The number of shape coefficients the program uses (the first ones of a model with more).
pub const N_BETAS: usize = 10;
/// The number of pose corrective features (23 joints × 9).
const N_POSE_FEATURES: usize = 207;

/// What can go wrong loading a body model.
#[derive(Debug, thiserror::Error)]
pub enum BodyModelError {
    /// The file could not be read as an npz.
    #[error(transparent)]
    Npz(#[from] NpzError),
    /// An array has the wrong shape.
    #[error("body model {path}: key '{key}' should have shape {expected}, found {found}")]
    Shape {
        /// The file.
        path: String,
        /// The key.
        key: String,
        /// What the loader expects.
        expected: String,
        /// What the file has.
        found: String,
    },
    /// The values are not usable.
    #[error("body model {path}: key '{key}': {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// The key.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// A sparse matrix stored by rows (regressors: few vertices per row).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SparseRows {
    offsets: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
}

impl SparseRows {
    /// From a dense row-major matrix, keeping entries with |value| > `eps`.
    pub fn from_dense(rows: usize, cols: usize, data: &[f64], eps: f64) -> Self {
        let mut s = Self {
            offsets: vec![0],
            ..Default::default()
        };
        for r in 0..rows {
            for c in 0..cols {
                let v = data[r * cols + c];
                if v.abs() > eps {
                    s.cols.push(c as u32);
                    s.vals.push(v);
                }
            }
            s.offsets.push(s.cols.len());
        }
        s
    }

    /// From explicit rows of (column, weight).
    pub fn from_rows(rows: &[Vec<(u32, f64)>]) -> Self {
        let mut s = Self {
            offsets: vec![0],
            ..Default::default()
        };
        for row in rows {
            for (c, v) in row {
                s.cols.push(*c);
                s.vals.push(*v);
            }
            s.offsets.push(s.cols.len());
        }
        s
    }

    /// The number of rows.
    pub fn rows(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// The entries of one row.
    pub fn row(&self, r: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (a, b) = (self.offsets[r], self.offsets[r + 1]);
        self.cols[a..b]
            .iter()
            .zip(&self.vals[a..b])
            .map(|(c, v)| (*c as usize, *v))
    }

    /// Row `r` times a list of points.
    pub fn apply_row(&self, r: usize, points: &[DVec3]) -> DVec3 {
        self.row(r).map(|(c, w)| points[c] * w).sum()
    }

    /// The largest column index used, plus one.
    pub fn max_col(&self) -> usize {
        self.cols.iter().map(|c| *c as usize + 1).max().unwrap_or(0)
    }
}

/// A loaded SMPL-format body model.
#[derive(Clone, Debug)]
pub struct BodyModel {
    /// Where it came from (file name or description).
    pub name: String,
    pub(crate) v_template: Vec<DVec3>,
    /// `[v][c][b]`, `n_betas_file` per (v, c), of which the first [`N_BETAS`] are used.
    pub(crate) shapedirs: Vec<f64>,
    pub(crate) n_betas_file: usize,
    posedirs: Option<Vec<f32>>,
    pub(crate) j_regressor: SparseRows,
    pub(crate) skin_offsets: Vec<u32>,
    pub(crate) skin_joint: Vec<u8>,
    pub(crate) skin_weight: Vec<f64>,
    pub(crate) parents: [Option<usize>; 24],
    faces: Vec<[u32; 3]>,
    /// Regressors from vertices to keypoints, when the file provides them.
    pub(crate) file_kp15: Option<SparseRows>,
    pub(crate) file_coco17: Option<SparseRows>,
    surface_vertices: usize,
}

struct Loader<'a> {
    npz: &'a mut Npz,
    path: String,
}

impl Loader<'_> {
    fn get(
        &mut self,
        key: &str,
        expected: &str,
        check: impl Fn(&[usize]) -> bool,
    ) -> Result<super::npz::NpyArray, BodyModelError> {
        let a = self.npz.array(key)?;
        if !check(&a.shape) {
            return Err(BodyModelError::Shape {
                path: self.path.clone(),
                key: key.to_owned(),
                expected: expected.to_owned(),
                found: format!("{:?}", a.shape).replace('[', "(").replace(']', ")"),
            });
        }
        if let Some(i) = a.data.iter().position(|v| !v.is_finite()) {
            return Err(BodyModelError::Invalid {
                path: self.path.clone(),
                key: key.to_owned(),
                reason: format!("value {i} is not finite"),
            });
        }
        Ok(a)
    }

    fn invalid(&self, key: &str, reason: String) -> BodyModelError {
        BodyModelError::Invalid {
            path: self.path.clone(),
            key: key.to_owned(),
            reason,
        }
    }
}

impl BodyModel {
    /// Loads and validates a model file.
    pub fn load(path: &Path) -> Result<Self, BodyModelError> {
        let mut npz = Npz::open(path)?;
        let mut l = Loader {
            npz: &mut npz,
            path: path.display().to_string(),
        };
        let vt = l.get("v_template", "(V, 3)", |s| {
            s.len() == 2 && s[1] == 3 && s[0] > 0
        })?;
        let v = vt.shape[0];
        let shapedirs = l.get(
            "shapedirs",
            &format!("(V, 3, B) with V = {v} and B >= {N_BETAS}"),
            |s| s.len() == 3 && s[0] == v && s[1] == 3 && s[2] >= N_BETAS,
        )?;
        let n_betas_file = shapedirs.shape[2];
        let posedirs = l.get("posedirs", &format!("(V, 3, 207) with V = {v}"), |s| {
            s == [v, 3, N_POSE_FEATURES]
        })?;
        let jreg = l.get("J_regressor", &format!("(24, V) with V = {v}"), |s| {
            s == [24, v]
        })?;
        let weights = l.get("weights", &format!("(V, 24) with V = {v}"), |s| {
            s == [v, 24]
        })?;
        let kintree = l.get("kintree_table", "(2, 24)", |s| s == [2, 24])?;
        let f = l.get("f", "(F, 3)", |s| s.len() == 2 && s[1] == 3 && s[0] > 0)?;

        let mut parents = [None; 24];
        for (j, slot) in parents.iter_mut().enumerate() {
            let p = kintree.data[j];
            if !(0.0..24.0).contains(&p) {
                if j != 0 {
                    return Err(l.invalid(
                        "kintree_table",
                        format!("joint {j} ({}) has no valid parent ({p})", SMPL24[j]),
                    ));
                }
            } else if p as usize >= j {
                return Err(l.invalid(
                    "kintree_table",
                    format!("joint {j} has parent {p}, which does not come before it"),
                ));
            } else {
                *slot = Some(p as usize);
            }
        }
        let mut faces = Vec::with_capacity(f.shape[0]);
        let mut used = vec![false; v];
        for t in f.data.chunks_exact(3) {
            let tri = [t[0], t[1], t[2]];
            if tri.iter().any(|i| *i < 0.0 || *i as usize >= v) {
                return Err(l.invalid("f", format!("a face refers to vertex {tri:?} of {v}")));
            }
            let tri = tri.map(|i| i as u32);
            for i in tri {
                used[i as usize] = true;
            }
            faces.push(tri);
        }
        let surface_vertices = used.iter().rposition(|u| *u).map_or(0, |i| i + 1);

        let mut skin_offsets = vec![0u32];
        let mut skin_joint = Vec::new();
        let mut skin_weight = Vec::new();
        for (vi, row) in weights.data.chunks_exact(24).enumerate() {
            let sum: f64 = row.iter().sum();
            if (sum - 1.0).abs() > 1e-3 {
                return Err(l.invalid("weights", format!("row {vi} sums to {sum:.4}, not 1")));
            }
            for (j, w) in row.iter().enumerate() {
                if w.abs() > 1e-7 {
                    skin_joint.push(j as u8);
                    skin_weight.push(*w / sum);
                }
            }
            skin_offsets.push(skin_joint.len() as u32);
        }
        let posedirs = posedirs
            .data
            .iter()
            .any(|x| *x != 0.0)
            .then(|| posedirs.data.iter().map(|x| *x as f32).collect());

        let optional = |l: &mut Loader<'_>,
                        key: &str,
                        rows: usize|
         -> Result<Option<SparseRows>, BodyModelError> {
            if !l.npz.has(key) {
                return Ok(None);
            }
            let a = l.get(key, &format!("({rows}, V) with V = {v}"), |s| {
                s == [rows, v]
            })?;
            Ok(Some(SparseRows::from_dense(rows, v, &a.data, 1e-9)))
        };
        let file_kp15 = optional(&mut l, "kp15_regressor", 15)?;
        let file_coco17 = optional(&mut l, "coco17_regressor", 17)?;

        Ok(Self {
            name: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            v_template: vt
                .data
                .chunks_exact(3)
                .map(|c| DVec3::new(c[0], c[1], c[2]))
                .collect(),
            shapedirs: shapedirs.data,
            n_betas_file,
            posedirs,
            j_regressor: SparseRows::from_dense(24, v, &jreg.data, 1e-9),
            skin_offsets,
            skin_joint,
            skin_weight,
            parents,
            faces,
            file_kp15,
            file_coco17,
            surface_vertices,
        })
    }

    /// The number of vertices (including any the faces do not use).
    pub fn vertex_count(&self) -> usize {
        self.v_template.len()
    }

    /// The vertices the mesh's faces use are `0..surface_vertex_count()`.
    pub fn surface_vertex_count(&self) -> usize {
        self.surface_vertices
    }

    /// The triangles.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The template (zero shape, rest pose) vertices.
    pub fn v_template(&self) -> &[DVec3] {
        &self.v_template
    }

    /// The joint regressor.
    pub fn j_regressor(&self) -> &SparseRows {
        &self.j_regressor
    }

    /// The parent of each joint.
    pub fn parents(&self) -> &[Option<usize>; 24] {
        &self.parents
    }

    /// True when the file has non-zero pose correctives.
    pub fn has_pose_correctives(&self) -> bool {
        self.posedirs.is_some()
    }

    /// The skinning weights of one vertex as (joint, weight).
    pub fn skin_weights(&self, vertex: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (a, b) = (
            self.skin_offsets[vertex] as usize,
            self.skin_offsets[vertex + 1] as usize,
        );
        self.skin_joint[a..b]
            .iter()
            .zip(&self.skin_weight[a..b])
            .map(|(j, w)| (*j as usize, *w))
    }

    /// The dominant joint of a vertex (its largest skin weight).
    pub fn dominant_joint(&self, vertex: usize) -> usize {
        self.skin_weights(vertex)
            .fold(
                (0, f64::MIN),
                |best, (j, w)| if w > best.1 { (j, w) } else { best },
            )
            .0
    }

    /// Runs the forward pass into `out` (sized on first use, reused after).
    pub fn forward(&self, params: &BodyParams, out: &mut PosedBody) {
        let n = self.v_template.len();
        out.ensure_len(n);
        // Shape blend shapes.
        let nb = self.n_betas_file;
        for (v, dst) in out.v_shaped.iter_mut().enumerate() {
            let mut p = self.v_template[v];
            let base = v * 3 * nb;
            for (c, comp) in [&mut p.x, &mut p.y, &mut p.z].into_iter().enumerate() {
                let dirs = &self.shapedirs[base + c * nb..base + c * nb + N_BETAS];
                *comp += dirs
                    .iter()
                    .zip(&params.betas)
                    .map(|(d, b)| d * b)
                    .sum::<f64>();
            }
            *dst = p;
        }
        // Joints in the rest pose.
        for j in 0..24 {
            out.rest_joints[j] = self.j_regressor.apply_row(j, &out.v_shaped);
        }
        // Rotations.
        let mut rot = [DMat3::IDENTITY; 24];
        for (j, r) in rot.iter_mut().enumerate() {
            *r = axis_angle_to_mat3(params.pose[j]);
        }
        // Pose correctives.
        if let Some(posedirs) = &self.posedirs {
            let mut feat = [0.0f64; N_POSE_FEATURES];
            for j in 1..24 {
                let m = rot[j] - DMat3::IDENTITY;
                // Row-major flattening, as SMPL does.
                let rows = m.transpose().to_cols_array();
                feat[(j - 1) * 9..j * 9].copy_from_slice(&rows);
            }
            for (v, p) in out.v_shaped.iter_mut().enumerate() {
                for c in 0..3 {
                    let d =
                        &posedirs[(v * 3 + c) * N_POSE_FEATURES..(v * 3 + c + 1) * N_POSE_FEATURES];
                    let delta: f64 = d.iter().zip(&feat).map(|(a, b)| f64::from(*a) * b).sum();
                    p[c] += delta;
                }
            }
        }
        // Kinematic chain.
        let room_from_body = DAffine3::from_translation(params.translation);
        #[allow(clippy::needless_range_loop)] // j indexes five arrays in step
        for j in 0..24 {
            let local = match self.parents[j] {
                None => DAffine3::from_mat3_translation(rot[j], out.rest_joints[j]),
                Some(p) => {
                    DAffine3::from_mat3_translation(rot[j], out.rest_joints[j] - out.rest_joints[p])
                }
            };
            out.world_from_joint[j] = match self.parents[j] {
                None => room_from_body * local,
                Some(p) => out.world_from_joint[p] * local,
            };
            out.joints[j] = out.world_from_joint[j].translation;
            out.skinning[j] =
                out.world_from_joint[j] * DAffine3::from_translation(-out.rest_joints[j]);
        }
        // Linear blend skinning.
        for v in 0..n {
            let (a, b) = (
                self.skin_offsets[v] as usize,
                self.skin_offsets[v + 1] as usize,
            );
            let mut m = DMat3::ZERO;
            let mut t = DVec3::ZERO;
            for k in a..b {
                let s = &out.skinning[self.skin_joint[k] as usize];
                let w = self.skin_weight[k];
                m += s.matrix3 * w;
                t += s.translation * w;
            }
            out.vertices[v] = m * out.v_shaped[v] + t;
        }
    }
}

/// Rodrigues' formula: an axis-angle vector (radians) to a rotation matrix.
pub fn axis_angle_to_mat3(r: DVec3) -> DMat3 {
    let angle = r.length();
    if angle < 1e-12 {
        return DMat3::IDENTITY;
    }
    DMat3::from_axis_angle(r / angle, angle)
}

/// The inputs of the forward pass.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyParams {
    /// Shape coefficients β.
    pub betas: [f64; N_BETAS],
    /// Pose θ: one axis-angle rotation per joint, relative to its parent; joint 0 is the global
    /// orientation of the body in the room.
    pub pose: [DVec3; 24],
    /// Where the body frame's origin goes in the room, metres.
    pub translation: DVec3,
}

impl Default for BodyParams {
    fn default() -> Self {
        Self {
            betas: [0.0; N_BETAS],
            pose: [DVec3::ZERO; 24],
            translation: DVec3::ZERO,
        }
    }
}

impl BodyParams {
    /// θ as the 72 values of SMPL's pose vector.
    pub fn theta72(&self) -> [f64; 72] {
        let mut t = [0.0; 72];
        for (j, r) in self.pose.iter().enumerate() {
            t[j * 3..j * 3 + 3].copy_from_slice(&r.to_array());
        }
        t
    }

    /// From SMPL's 72-value pose vector.
    pub fn set_theta72(&mut self, theta: &[f64]) {
        for (j, r) in self.pose.iter_mut().enumerate() {
            if let Some(c) = theta.get(j * 3..j * 3 + 3) {
                *r = DVec3::new(c[0], c[1], c[2]);
            }
        }
    }
}

/// The outputs of the forward pass, with its scratch buffers.
#[derive(Clone, Debug, Default)]
pub struct PosedBody {
    /// Posed vertices in the room frame.
    pub vertices: Vec<DVec3>,
    /// Posed joints in the room frame.
    pub joints: [DVec3; 24],
    /// Each joint's frame in the room.
    pub world_from_joint: [DAffine3; 24],
    /// Joints of the shaped body in its rest pose, body frame.
    pub rest_joints: [DVec3; 24],
    /// The shaped (and pose-corrected) vertices before skinning, body frame.
    pub v_shaped: Vec<DVec3>,
    skinning: [DAffine3; 24],
}

impl PosedBody {
    /// Buffers for a model.
    pub fn for_model(model: &BodyModel) -> Self {
        let mut p = Self::default();
        p.ensure_len(model.vertex_count());
        p
    }

    fn ensure_len(&mut self, n: usize) {
        if self.vertices.len() != n {
            self.vertices = vec![DVec3::ZERO; n];
            self.v_shaped = vec![DVec3::ZERO; n];
        }
    }
}
