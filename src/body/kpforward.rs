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
    /// Per joint: a bit for itself and each joint below it.
    subtree: [u32; 24],
    /// Per point: a bit for each joint that carries it.
    touches: Vec<u32>,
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
        let active: Vec<Vec<usize>> = (0..n)
            .map(|k| {
                (0..24)
                    .filter(|&j| p0[k * 24 + j][3].abs() > 1e-12)
                    .collect()
            })
            .collect();
        let touches = active
            .iter()
            .map(|js: &Vec<usize>| js.iter().fold(0u32, |m, &j| m | (1 << j)))
            .collect();
        // The loader guarantees that parents come before their children.
        let mut subtree = [0u32; 24];
        for j in (0..24).rev() {
            subtree[j] |= 1 << j;
            if let Some(p) = model.parents[j] {
                subtree[p] |= subtree[j];
            }
        }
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
            subtree,
            touches,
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
        self.evaluate_with_joints(params, out);
    }

    /// [`PointForward::evaluate`], which also gives the 24 joints (room frame) it chained.
    pub fn evaluate_with_joints(&self, params: &BodyParams, out: &mut [DVec3]) -> [DVec3; 24] {
        let (_, world, skin) = self.skinning(params);
        for (k, slot) in out.iter_mut().enumerate().take(self.len()) {
            *slot = self.point(k, &skin, |j| self.local(k, j, &params.betas));
        }
        world.map(|w| w.translation)
    }

    /// One evaluation with what it was made of, for [`PointForward::with_joint_rotation`].
    /// Its points are those [`PointForward::evaluate`] gives, to the bit.
    pub fn linearize(&self, params: &BodyParams) -> Linearization {
        let (rest, world, skin) = self.skinning(params);
        let mut local = vec![DVec3::ZERO; self.len() * 24];
        for k in 0..self.len() {
            for &j in &self.active[k] {
                local[k * 24 + j] = self.local(k, j, &params.betas);
            }
        }
        let points = (0..self.len())
            .map(|k| self.point(k, &skin, |j| local[k * 24 + j]))
            .collect();
        Linearization {
            rest,
            room_from_body: DAffine3::from_translation(params.translation),
            rotations: params.pose.map(axis_angle_to_mat3),
            world,
            skin,
            local,
            points,
        }
    }

    /// The points of `base`'s parameters with joint `joint`'s rotation (axis-angle, relative to
    /// its parent) set to `axis_angle`: only the points that move, as (index, point), into
    /// `moved`. Only the joint's subtree is chained again and only the points it carries are
    /// summed again, in the same order as [`PointForward::evaluate`] does, so each point is the
    /// one a full evaluation gives, to the bit, and the others are unchanged. A numerical
    /// Jacobian's 72 pose columns then cost a fraction of as many full evaluations.
    pub fn with_joint_rotation(
        &self,
        base: &Linearization,
        joint: usize,
        axis_angle: DVec3,
        moved: &mut Vec<(usize, DVec3)>,
    ) {
        moved.clear();
        let Some(&subtree) = self.subtree.get(joint) else {
            return;
        };
        let (mut world, mut skin) = (base.world, base.skin);
        for j in joint..24 {
            if subtree & (1 << j) != 0 {
                let rot = if j == joint {
                    axis_angle_to_mat3(axis_angle)
                } else {
                    base.rotations[j]
                };
                self.chain(
                    j,
                    &base.rest,
                    rot,
                    base.room_from_body,
                    &mut world,
                    &mut skin,
                );
            }
        }
        for (k, &touched) in self.touches.iter().enumerate() {
            if touched & subtree != 0 {
                moved.push((k, self.point(k, &skin, |j| base.local[k * 24 + j])));
            }
        }
    }

    /// A point's local (rest-pose, shaped) coordinates for joint `j`, with its weight left out.
    fn local(&self, k: usize, j: usize, betas: &[f64; N_BETAS]) -> DVec3 {
        let e = self.p0[k * 24 + j];
        let d = &self.pb[k * 24 + j];
        let mut local = DVec3::new(e[0], e[1], e[2]);
        for c in 0..3 {
            local[c] += d[c].iter().zip(betas).map(|(a, b)| a * b).sum::<f64>();
        }
        local
    }

    /// Point `k` under the skinning transforms, its local coordinates from `local`.
    fn point(&self, k: usize, skin: &[DAffine3; 24], local: impl Fn(usize) -> DVec3) -> DVec3 {
        let mut p = DVec3::ZERO;
        for &j in &self.active[k] {
            let s = &skin[j];
            p += s.matrix3 * local(j) + s.translation * self.p0[k * 24 + j][3];
        }
        p
    }

    /// The rest joints, the world transforms and the skinning transforms (room from rest pose)
    /// of the 24 joints.
    fn skinning(&self, params: &BodyParams) -> ([DVec3; 24], [DAffine3; 24], [DAffine3; 24]) {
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
        let mut skin = [DAffine3::IDENTITY; 24];
        let room_from_body = DAffine3::from_translation(params.translation);
        for j in 0..24 {
            let rot = axis_angle_to_mat3(params.pose[j]);
            self.chain(j, &rest, rot, room_from_body, &mut world, &mut skin);
        }
        (rest, world, skin)
    }

    /// Joint `j`'s world and skinning transforms from its parent's (the parents come first).
    fn chain(
        &self,
        j: usize,
        rest: &[DVec3; 24],
        rot: DMat3,
        room_from_body: DAffine3,
        world: &mut [DAffine3; 24],
        skin: &mut [DAffine3; 24],
    ) {
        world[j] = match self.parents[j] {
            None => room_from_body * DAffine3::from_mat3_translation(rot, rest[j]),
            Some(p) => world[p] * DAffine3::from_mat3_translation(rot, rest[j] - rest[p]),
        };
        skin[j] = world[j] * DAffine3::from_translation(-rest[j]);
    }
}

/// One evaluation of a [`PointForward`] with its intermediate results, from which a change of
/// one joint's rotation follows cheaply ([`PointForward::with_joint_rotation`]).
#[derive(Clone, Debug)]
pub struct Linearization {
    rest: [DVec3; 24],
    room_from_body: DAffine3,
    rotations: [DMat3; 24],
    world: [DAffine3; 24],
    skin: [DAffine3; 24],
    /// Per point and joint: the local coordinates (zero where the joint does not carry it).
    local: Vec<DVec3>,
    /// The points, room frame.
    pub points: Vec<DVec3>,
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

    #[test]
    fn changing_one_joint_gives_what_a_full_evaluation_gives_to_the_bit() {
        let body = Body::load_default().unwrap();
        let fwd = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let mut rng = Rng::new(8);
        let mut full = vec![DVec3::ZERO; fwd.len()];
        let mut moved = Vec::new();
        let mut moved_somewhere = 0;
        for _ in 0..5 {
            let mut params = LyingPrior::default().sample(&body.model, &mut rng).params;
            params.translation = DVec3::new(0.3, -0.1, 0.9);
            let base = fwd.linearize(&params);
            fwd.evaluate(&params, &mut full);
            assert_eq!(
                base.points, full,
                "the linearization's points are the evaluation's"
            );
            for joint in 0..24 {
                let axis_angle = params.pose[joint] + DVec3::new(1e-3, -2e-3, 0.5);
                fwd.with_joint_rotation(&base, joint, axis_angle, &mut moved);
                let mut changed = params.clone();
                changed.pose[joint] = axis_angle;
                fwd.evaluate(&changed, &mut full);
                for (k, p) in full.iter().enumerate() {
                    match moved.iter().find(|(m, _)| *m == k) {
                        Some((_, q)) => assert_eq!(q, p, "joint {joint}, point {k}"),
                        None => assert_eq!(&base.points[k], p, "joint {joint} moved point {k}"),
                    }
                }
                moved_somewhere += usize::from(!moved.is_empty());
            }
            // The root carries every point.
            fwd.with_joint_rotation(&base, 0, DVec3::new(0.1, 0.2, 0.3), &mut moved);
            assert_eq!(moved.len(), fwd.len());
        }
        assert!(moved_somewhere >= 5 * 15, "most joints carry a keypoint");
    }
}
