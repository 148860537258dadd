//! Part of the mesh posed, for those who need a few points of it, not all of it: the targets
//! (their surface points and the faces their normals come from) and the forearms the tracker
//! looks for in depth.
//!
//! Posing all 13,742 vertices was a sixth of the time of a frameset's 3D path
//! (`autocbct bench patient-3d`). A [`PointForward`] poses just the points asked for, through
//! the same linear blend skinning. It leaves out the pose correctives; on a model that has them
//! (a user's SMPL file), the points come from the full forward pass instead, so they are always
//! the mesh's.

use glam::DVec3;

use super::PosedBody;
use super::kpforward::PointForward;
use super::model::{BodyModel, BodyParams, SparseRows};

/// Fixed linear combinations of mesh vertices (each a weighted vertex set), ready to be posed.
#[derive(Clone, Debug)]
pub struct MeshPoints {
    rows: SparseRows,
    fwd: PointForward,
    /// The whole mesh, when the model's pose correctives make the reduced pass inexact.
    full: Option<Box<PosedBody>>,
    posed: PosedPoints,
}

/// The points and the 24 joints under one set of parameters, room frame.
#[derive(Clone, Debug)]
pub struct PosedPoints {
    /// One per row, in the rows' order.
    pub points: Vec<DVec3>,
    /// The joints (SMPL order).
    pub joints: [DVec3; 24],
}

impl MeshPoints {
    /// The points of `model` the rows define (entries with an index past the mesh are left
    /// out).
    pub fn new(model: &BodyModel, rows: &[Vec<(u32, f64)>]) -> Self {
        let n = model.vertex_count();
        let rows: Vec<Vec<(u32, f64)>> = rows
            .iter()
            .map(|r| {
                r.iter()
                    .copied()
                    .filter(|(v, _)| (*v as usize) < n)
                    .collect()
            })
            .collect();
        let rows = SparseRows::from_rows(&rows);
        let fwd = PointForward::new(model, &rows);
        let full = model
            .has_pose_correctives()
            .then(|| Box::new(PosedBody::for_model(model)));
        let posed = PosedPoints {
            points: vec![DVec3::ZERO; rows.rows()],
            joints: [DVec3::ZERO; 24],
        };
        Self {
            rows,
            fwd,
            full,
            posed,
        }
    }

    /// The reduced forward pass of these points (for Jacobians and covariances).
    pub fn forward(&self) -> &PointForward {
        &self.fwd
    }

    /// Poses the points for `params` (of `model`, the one they were made for).
    pub fn pose(&mut self, model: &BodyModel, params: &BodyParams) -> &PosedPoints {
        let out = &mut self.posed;
        if let Some(full) = self.full.as_deref_mut() {
            model.forward(params, full);
            for (k, slot) in out.points.iter_mut().enumerate() {
                *slot = self.rows.apply_row(k, &full.vertices);
            }
            out.joints = full.joints;
        } else {
            out.joints = self.fwd.evaluate_with_joints(params, &mut out.points);
        }
        &self.posed
    }
}

/// A set of single mesh vertices, looked up by index once posed.
#[derive(Clone, Debug)]
pub struct VertexSubset {
    /// The vertex indices, sorted, each once.
    vertices: Vec<u32>,
    points: MeshPoints,
}

/// A [`VertexSubset`] posed.
#[derive(Clone, Copy, Debug)]
pub struct PosedSubset<'a> {
    vertices: &'a [u32],
    posed: &'a PosedPoints,
}

impl VertexSubset {
    /// The subset of `model` made of `vertices` (repeats and order do not matter; indices past
    /// the mesh are dropped).
    pub fn new(model: &BodyModel, vertices: impl IntoIterator<Item = u32>) -> Self {
        let n = model.vertex_count();
        let mut vertices: Vec<u32> = vertices.into_iter().filter(|&v| (v as usize) < n).collect();
        vertices.sort_unstable();
        vertices.dedup();
        let rows: Vec<Vec<(u32, f64)>> = vertices.iter().map(|&v| vec![(v, 1.0)]).collect();
        Self {
            points: MeshPoints::new(model, &rows),
            vertices,
        }
    }

    /// How many vertices.
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Poses the subset for `params` (of `model`, the one it was made for).
    pub fn pose(&mut self, model: &BodyModel, params: &BodyParams) -> PosedSubset<'_> {
        PosedSubset {
            posed: self.points.pose(model, params),
            vertices: &self.vertices,
        }
    }
}

impl PosedSubset<'_> {
    /// Vertex `v`'s position, room frame; `None` when it is not in the subset.
    pub fn vertex(&self, v: u32) -> Option<DVec3> {
        let k = self.vertices.binary_search(&v).ok()?;
        self.posed.points.get(k).copied()
    }

    /// Joint `j`'s position (SMPL order), room frame.
    pub fn joint(&self, j: usize) -> Option<DVec3> {
        self.posed.joints.get(j).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Body;
    use crate::body::prior::LyingPrior;
    use crate::util::rng::Rng;

    #[test]
    fn posed_points_are_the_mesh_s() {
        let body = Body::load_default().unwrap();
        let model = &body.model;
        let picked = [5u32, 4000, 17, 4000, 9000, 13_000, u32::MAX];
        let mut subset = VertexSubset::new(model, picked);
        assert_eq!(
            subset.len(),
            5,
            "repeats and indices past the mesh are dropped"
        );
        let rows = vec![
            vec![(3u32, 0.25), (4000, 0.75)],
            vec![(12u32, 1.0), (u32::MAX, 1.0)],
        ];
        let mut points = MeshPoints::new(model, &rows);
        let mut posed = PosedBody::for_model(model);
        let mut rng = Rng::new(11);
        let close = |a: DVec3, b: DVec3| (a - b).length() < 1e-12;
        for _ in 0..10 {
            let mut params = LyingPrior::default().sample(model, &mut rng).params;
            params.translation = DVec3::new(0.3, -0.1, 0.9);
            model.forward(&params, &mut posed);
            let got = subset.pose(model, &params);
            for v in [5u32, 17, 4000, 9000, 13_000] {
                let (a, b) = (got.vertex(v).unwrap(), posed.vertices[v as usize]);
                assert!(close(a, b), "vertex {v}: {a} against {b}");
            }
            for j in 0..24 {
                assert!(close(got.joint(j).unwrap(), posed.joints[j]), "joint {j}");
            }
            assert_eq!(got.vertex(6), None);
            assert_eq!(got.joint(24), None);
            let p = points.pose(model, &params);
            let want = posed.vertices[3] * 0.25 + posed.vertices[4000] * 0.75;
            assert!(close(p.points[0], want), "{} against {want}", p.points[0]);
            assert!(close(p.points[1], posed.vertices[12]));
        }
    }
}
