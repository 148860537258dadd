//! The forward pass reduced to a few points: keypoints (or any fixed linear combination of
//! vertices, such as a target's surface point) straight from (θ, β, translation), without posing
//! the whole mesh.
//!
//! A keypoint is k = Σ_v r_kv Σ_j w_vj S_j [v_v(β); 1], and v_v(β) is linear in β, so the sums
//! over vertices are done once: k = Σ_j S_j [P0_kj + PB_kj β]. Each evaluation is then 15 × 24
//! small products (microseconds), which makes numerical Jacobians for fitting cheap. The pose
//! correctives are left out: they move vertices by millimetres, and the fit's residual absorbs it.

use glam::{DAffine3, DMat3, DVec3};

use super::model::{BodyModel, BodyParams, N_BETAS, SparseRows, axis_angle_to_mat3};

/// Precomputed sums for a set of points on one model.
#[derive(Clone, Debug)]
pub struct PointForward {
    /// Per point and joint: Σ r w v_template (xyz) and Σ r w (the weight).
    p0: Vec<[f64; 4]>,
    /// Per point and joint: Σ r w shapedirs, `[c][b]`.
    pb: Vec<[[f64; N_BETAS]; 3]>,
    /// Joints touched by each point (the others have zero weight).
    active: Vec<Vec<usize>>,
    /// Rest joints of the template and their shape directions.
    joint_template: [DVec3; 24],
    joint_dirs: [[[f64; N_BETAS]; 3]; 24],
    parents: [Option<usize>; 24],
}

impl PointForward {
    /// The sums for the rows of `rows` (each a weighted vertex set).
    pub fn new(model: &BodyModel, rows: &SparseRows) -> Self {
        let n = rows.rows();
        let mut p0 = vec![[0.0; 4]; n * 24];
        let mut pb = vec![[[0.0; N_BETAS]; 3]; n * 24];
        let nb = model.n_betas_file;
        for k in 0..n {
            for (v, r) in rows.row(k) {
                let (a, b) = (
                    model.skin_offsets[v] as usize,
                    model.skin_offsets[v + 1] as usize,
                );
                for s in a..b {
                    let j = model.skin_joint[s] as usize;
                    let rw = r * model.skin_weight[s];
                    let t = model.v_template[v];
                    let e = &mut p0[k * 24 + j];
                    e[0] += rw * t.x;
                    e[1] += rw * t.y;
                    e[2] += rw * t.z;
                    e[3] += rw;
                    for (c, row) in pb[k * 24 + j].iter_mut().enumerate() {
                        let dirs = &model.shapedirs[(v * 3 + c) * nb..(v * 3 + c) * nb + N_BETAS];
                        for (slot, d) in row.iter_mut().zip(dirs) {
                            *slot += rw * d;
                        }
                    }
                }
            }
        }
        let active = (0..n)
            .map(|k| {
                (0..24)
                    .filter(|&j| p0[k * 24 + j][3].abs() > 1e-12)
                    .collect()
            })
            .collect();
        let mut joint_template = [DVec3::ZERO; 24];
        let mut joint_dirs = [[[0.0; N_BETAS]; 3]; 24];
        for (j, (jt, jd)) in joint_template.iter_mut().zip(&mut joint_dirs).enumerate() {
            for (v, r) in model.j_regressor.row(j) {
                *jt += model.v_template[v] * r;
                for (c, row) in jd.iter_mut().enumerate() {
                    let dirs = &model.shapedirs[(v * 3 + c) * nb..(v * 3 + c) * nb + N_BETAS];
                    for (slot, d) in row.iter_mut().zip(dirs) {
                        *slot += r * d;
                    }
                }
            }
        }
        Self {
            p0,
            pb,
            active,
            joint_template,
            joint_dirs,
            parents: model.parents,
        }
    }

    /// How many points.
    pub fn len(&self) -> usize {
        self.active.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.active.is_empty()
    }

    /// The points for the parameters, room frame.
    pub fn evaluate(&self, params: &BodyParams, out: &mut [DVec3]) {
        let skinning = self.skinning(params);
        for (k, slot) in out.iter_mut().enumerate().take(self.len()) {
            let mut p = DVec3::ZERO;
            for &j in &self.active[k] {
                let e = self.p0[k * 24 + j];
                let d = &self.pb[k * 24 + j];
                let mut local = DVec3::new(e[0], e[1], e[2]);
                for c in 0..3 {
                    local[c] += d[c]
                        .iter()
                        .zip(&params.betas)
                        .map(|(a, b)| a * b)
                        .sum::<f64>();
                }
                let s = &skinning[j];
                p += s.matrix3 * local + s.translation * e[3];
            }
            *slot = p;
        }
    }

    /// The skinning transforms (room from rest pose) of the 24 joints.
    fn skinning(&self, params: &BodyParams) -> [DAffine3; 24] {
        let mut rest = [DVec3::ZERO; 24];
        for (j, r) in rest.iter_mut().enumerate() {
            let mut p = self.joint_template[j];
            for c in 0..3 {
                p[c] += self.joint_dirs[j][c]
                    .iter()
                    .zip(&params.betas)
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
            }
            *r = p;
        }
        let mut world = [DAffine3::IDENTITY; 24];
        let mut out = [DAffine3::IDENTITY; 24];
        let room_from_body = DAffine3::from_translation(params.translation);
        for j in 0..24 {
            let rot: DMat3 = axis_angle_to_mat3(params.pose[j]);
            world[j] = match self.parents[j] {
                None => room_from_body * DAffine3::from_mat3_translation(rot, rest[j]),
                Some(p) => world[p] * DAffine3::from_mat3_translation(rot, rest[j] - rest[p]),
            };
            out[j] = world[j] * DAffine3::from_translation(-rest[j]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::joints::KeypointSet;
    use crate::body::prior::LyingPrior;
    use crate::body::{Body, PosedBody};
    use crate::util::rng::Rng;

    #[test]
    fn the_reduced_forward_matches_the_full_one() {
        let body = Body::load_default().unwrap();
        let fwd = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let mut rng = Rng::new(3);
        let mut posed = PosedBody::for_model(&body.model);
        let mut worst: f64 = 0.0;
        for _ in 0..20 {
            let mut params = LyingPrior::default().sample(&body.model, &mut rng).params;
            params.translation = DVec3::new(0.1, -0.2, 0.05);
            body.model.forward(&params, &mut posed);
            let full = body.keypoints.keypoints(KeypointSet::Paper15, &posed);
            let mut fast = vec![DVec3::ZERO; 15];
            fwd.evaluate(&params, &mut fast);
            for (a, b) in full.iter().zip(&fast) {
                worst = worst.max((*a - *b).length());
            }
        }
        // Only the pose correctives differ.
        assert!(worst < 0.01, "worst difference {:.2} mm", worst * 1e3);
    }
}
