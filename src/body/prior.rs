//! A prior over lying patients, for the simulator and for training data.
//!
//! Supine on the table, head first or feet first; arms at the sides, on arm boards or over the
//! head; the head turned up to ±45°; knees slightly bent; small asymmetries everywhere. Limb
//! directions are set as targets in the body frame and turned into joint rotations from the
//! model's own rest pose, so the same prior works for the A-pose of the default model and the
//! T-pose of SMPL. Shapes β ~ N(0, I). Everything is drawn from a seeded [`Rng`].

use glam::{DMat3, DQuat, DVec3};

use super::joints::smpl_index;
use super::model::{BodyModel, BodyParams, N_BETAS};
use crate::util::rng::Rng;

/// Where the arms lie.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmPlacement {
    /// Along the body, on the table.
    AtSides,
    /// Abducted on arm boards, palms up (radial access).
    OnArmBoards,
    /// Raised over the head.
    OverHead,
}

/// The knobs of the prior.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LyingPrior {
    /// Probability of lying head first (head toward the C-arm stand, +Y).
    pub head_first_probability: f64,
    /// Relative weights of [`ArmPlacement::AtSides`], [`ArmPlacement::OnArmBoards`],
    /// [`ArmPlacement::OverHead`].
    pub arm_weights: [f64; 3],
    /// The largest head turn, degrees.
    pub head_turn_max_deg: f64,
    /// The largest knee flexion, degrees.
    pub knee_bend_max_deg: f64,
    /// The standard deviation of per-joint jitter, degrees.
    pub jitter_deg: f64,
    /// The standard deviation of the shape coefficients.
    pub beta_sigma: f64,
}

impl Default for LyingPrior {
    fn default() -> Self {
        Self {
            head_first_probability: 0.8,
            arm_weights: [0.45, 0.35, 0.2],
            head_turn_max_deg: 45.0,
            knee_bend_max_deg: 15.0,
            jitter_deg: 3.0,
            beta_sigma: 1.0,
        }
    }
}

/// One sampled patient.
#[derive(Clone, Debug, PartialEq)]
pub struct LyingSample {
    /// The body parameters (translation zero; the simulator places the body on the table).
    pub params: BodyParams,
    /// Head first (toward +Y) or feet first.
    pub head_first: bool,
    /// The arms' placement.
    pub arms: ArmPlacement,
    /// The head turn, radians (positive turns the face toward the body's left).
    pub head_turn_rad: f64,
}

/// The explicit choices of a pose, for scenarios that fix them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseChoice {
    /// Head first or feet first.
    pub head_first: bool,
    /// The arms.
    pub arms: ArmPlacement,
    /// The head turn, radians.
    pub head_turn_rad: f64,
    /// Knee flexion, radians.
    pub knee_bend_rad: f64,
}

impl LyingPrior {
    /// Draws a patient: shape, pose choices and jitter.
    pub fn sample(&self, model: &BodyModel, rng: &mut Rng) -> LyingSample {
        let mut betas = [0.0; N_BETAS];
        for b in &mut betas {
            *b = rng.normal() * self.beta_sigma;
        }
        let total: f64 = self.arm_weights.iter().sum::<f64>().max(1e-9);
        let u = rng.uniform() * total;
        let arms = if u < self.arm_weights[0] {
            ArmPlacement::AtSides
        } else if u < self.arm_weights[0] + self.arm_weights[1] {
            ArmPlacement::OnArmBoards
        } else {
            ArmPlacement::OverHead
        };
        let choice = PoseChoice {
            head_first: rng.chance(self.head_first_probability),
            arms,
            head_turn_rad: rng.range(-1.0, 1.0) * self.head_turn_max_deg.to_radians(),
            knee_bend_rad: rng.uniform() * self.knee_bend_max_deg.to_radians(),
        };
        self.pose(model, betas, choice, rng)
    }

    /// Builds the pose for given choices, with this prior's jitter.
    pub fn pose(
        &self,
        model: &BodyModel,
        betas: [f64; N_BETAS],
        choice: PoseChoice,
        rng: &mut Rng,
    ) -> LyingSample {
        let rest: Vec<DVec3> = (0..24)
            .map(|j| model.j_regressor().apply_row(j, model.v_template()))
            .collect();
        let mut rot = [DMat3::IDENTITY; 24];
        let jitter = self.jitter_deg.to_radians();
        for r in rot.iter_mut().skip(1) {
            let v = DVec3::new(rng.normal(), rng.normal(), rng.normal()) * jitter;
            *r = super::model::axis_angle_to_mat3(v);
        }
        // Root: lying supine with the body frame on the room frame (head +Y, face up +Z, left +X);
        // feet first turns the body 180° about the vertical, which is the body's +Z here.
        let yaw = if choice.head_first {
            0.0
        } else {
            std::f64::consts::PI
        } + rng.normal() * 0.02;
        let roll = rng.normal() * 0.02;
        rot[0] = DMat3::from_rotation_z(yaw) * DMat3::from_rotation_y(roll);

        let idx = |n: &str| smpl_index(n).unwrap_or(0);
        for (side, sign) in [("left", 1.0), ("right", -1.0)] {
            let (sh, el, wr) = (
                idx(&format!("{side}_shoulder")),
                idx(&format!("{side}_elbow")),
                idx(&format!("{side}_wrist")),
            );
            let upper_rest = (rest[el] - rest[sh]).normalize_or_zero();
            let fore_rest = (rest[wr] - rest[el]).normalize_or_zero();
            let spread = rng.normal() * 0.05;
            // (upper-arm direction, elbow bend, direction the forearm bends toward, palm up)
            let (upper, bend, toward, palm_up) = match choice.arms {
                ArmPlacement::AtSides => (
                    DVec3::new(sign * (0.16 + spread), -1.0, -0.06),
                    0.15 + rng.uniform() * 0.15,
                    DVec3::Z,
                    false,
                ),
                ArmPlacement::OnArmBoards => (
                    DVec3::new(sign * 1.0, -0.18 + spread, -0.05),
                    0.05 + rng.uniform() * 0.1,
                    DVec3::Z,
                    true,
                ),
                ArmPlacement::OverHead => (
                    DVec3::new(sign * (0.45 + spread), 1.0, -0.05),
                    0.6 + rng.uniform() * 0.4,
                    DVec3::X * -sign,
                    false,
                ),
            };
            let upper = upper.normalize();
            let r_sh = align(upper_rest, upper);
            rot[sh] = r_sh * rot[sh];
            // The forearm bends toward the body's front (+Z), with a twist that turns the palm up
            // on arm boards and toward the body at the sides.
            let fore_now = r_sh * fore_rest;
            let front = (toward - upper * upper.dot(toward)).normalize_or_zero();
            let fore_target = (upper * bend.cos() + front * bend.sin()).normalize();
            let r_el_world = align(fore_now, fore_target);
            let twist = if palm_up { sign * -0.9 } else { sign * 0.3 };
            let r_el_world = DMat3::from_axis_angle(fore_target, twist) * r_el_world;
            rot[el] = r_sh.transpose() * r_el_world * r_sh * rot[el];
        }
        // Head turn, split between neck and head, about the body's long axis.
        let half = 0.5 * choice.head_turn_rad;
        for j in [idx("neck"), idx("head")] {
            rot[j] = DMat3::from_rotation_y(half) * rot[j];
        }
        // Knees bend (shin backward), hips flex half as much (thigh forward).
        for side in ["left", "right"] {
            let b = choice.knee_bend_rad * (1.0 + 0.15 * rng.normal());
            rot[idx(&format!("{side}_knee"))] =
                DMat3::from_rotation_x(b) * rot[idx(&format!("{side}_knee"))];
            rot[idx(&format!("{side}_hip"))] =
                DMat3::from_rotation_x(-0.5 * b) * rot[idx(&format!("{side}_hip"))];
        }
        let mut params = BodyParams {
            betas,
            ..Default::default()
        };
        for (j, r) in rot.iter().enumerate() {
            params.pose[j] = to_axis_angle(*r);
        }
        LyingSample {
            params,
            head_first: choice.head_first,
            arms: choice.arms,
            head_turn_rad: choice.head_turn_rad,
        }
    }
}

/// The rotation that turns unit vector `from` onto `to`.
pub fn align(from: DVec3, to: DVec3) -> DMat3 {
    DMat3::from_quat(DQuat::from_rotation_arc(
        from.normalize_or_zero(),
        to.normalize_or_zero(),
    ))
}

/// A rotation matrix as an axis-angle vector.
pub fn to_axis_angle(m: DMat3) -> DVec3 {
    let (axis, angle) = DQuat::from_mat3(&m).normalize().to_axis_angle();
    if angle.abs() < 1e-12 {
        DVec3::ZERO
    } else {
        axis * angle
    }
}
