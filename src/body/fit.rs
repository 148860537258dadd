//! Fitting the body model to triangulated keypoints: a Levenberg–Marquardt refinement of
//! (translation, θ, β) that starts from the regressor's prediction and stays near it, and the
//! fit's covariance for the uncertainty of the targets.
//!
//! Residuals: each observed keypoint's offset divided by its standard deviation (from the
//! triangulation's scores), under a Huber loss past 3 standard deviations so that one confidently
//! wrong keypoint (a staff member's hand taken for a wrist) pulls linearly rather than
//! quadratically, and a prior pulling θ and β toward the prediction (the regressor has seen the
//! lying poses; the keypoints alone cannot fix 85 parameters). Keypoints come from the
//! reduced forward pass ([`PointForward`]), so numerical Jacobians cost under a millisecond.

use glam::DVec3;
use nalgebra::{DMatrix, DVector};

use super::N_BETAS;
use super::kpforward::PointForward;
use super::model::BodyParams;

/// The number of fitted parameters: translation, θ, β.
pub const N_PARAMS: usize = 3 + 72 + N_BETAS;

/// An observed keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeypointObs {
    /// Where it was triangulated, room frame, metres.
    pub position: DVec3,
    /// Its standard deviation per axis, metres.
    pub sigma_m: f64,
}

impl KeypointObs {
    /// An observation from a triangulated point and its scores V = (ρ, v, 1/ℓ): the
    /// reprojection error ℓ turned into metres at the cameras' range (`range_m`, focal length
    /// `focal_px`), at least 5 mm, and widened when the detectors were unsure (low ρ · v).
    pub fn from_scores(position: DVec3, scores: [f64; 3], range_m: f64, focal_px: f64) -> Self {
        let [rho, v, inv_l] = scores;
        let l_px = 1.0 / inv_l.max(1e-6);
        let sigma = (l_px * range_m / focal_px).max(0.005) / (rho * v).clamp(0.2, 1.0);
        Self {
            position,
            sigma_m: sigma,
        }
    }
}

/// The refinement's settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOptions {
    /// Levenberg–Marquardt iterations (0 = the prediction as it is).
    pub iterations: usize,
    /// How far θ may move from the prediction: standard deviation, radians.
    pub theta_sigma_rad: f64,
    /// The same for the global orientation (joint 0).
    pub root_sigma_rad: f64,
    /// The same for β.
    pub beta_sigma: f64,
    /// A keypoint further than this many of its standard deviations from the model counts
    /// linearly, not quadratically (Huber), so one wrong keypoint cannot drag the body; `None`
    /// fits plain least squares.
    #[serde(default)]
    pub huber_sigmas: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            iterations: 8,
            theta_sigma_rad: 0.35,
            root_sigma_rad: 0.5,
            beta_sigma: 1.0,
            huber_sigmas: Some(3.0),
        }
    }
}

/// A fit's outcome.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The fitted parameters.
    pub params: BodyParams,
    /// The parameters' covariance (translation, θ, β), scaled by the residual.
    pub covariance: DMatrix<f64>,
    /// Per keypoint: its distance to the fitted model, metres (`None` when not observed).
    pub residuals_m: Vec<Option<f64>>,
    /// RMS of those distances, metres.
    pub keypoint_rms_m: f64,
    /// Reduced χ² of the keypoint residuals (1 when the errors are as the sigmas say).
    pub reduced_chi2: f64,
}

fn to_vec(p: &BodyParams) -> DVector<f64> {
    let mut x = DVector::zeros(N_PARAMS);
    x[0] = p.translation.x;
    x[1] = p.translation.y;
    x[2] = p.translation.z;
    for (i, v) in p.theta72().iter().enumerate() {
        x[3 + i] = *v;
    }
    for (i, b) in p.betas.iter().enumerate() {
        x[75 + i] = *b;
    }
    x
}

fn from_vec(x: &DVector<f64>) -> BodyParams {
    let mut p = BodyParams {
        translation: DVec3::new(x[0], x[1], x[2]),
        ..BodyParams::default()
    };
    let theta: Vec<f64> = (0..72).map(|i| x[3 + i]).collect();
    p.set_theta72(&theta);
    for (i, b) in p.betas.iter_mut().enumerate() {
        *b = x[75 + i];
    }
    p
}

/// The translation that puts the model's mid-hip point (at zero translation) on the observed one.
pub fn place(
    fwd: &PointForward,
    params: &mut BodyParams,
    observed_mid_hip: DVec3,
    hips: (usize, usize),
) {
    params.translation = DVec3::ZERO;
    let mut kp = vec![DVec3::ZERO; fwd.len()];
    fwd.evaluate(params, &mut kp);
    params.translation = observed_mid_hip - 0.5 * (kp[hips.0] + kp[hips.1]);
}

struct Problem<'a> {
    fwd: &'a PointForward,
    obs: &'a [Option<KeypointObs>],
    prior: DVector<f64>,
    prior_sigma: DVector<f64>,
    n_kp: usize,
    huber_sigmas: Option<f64>,
}

/// The factor that turns a residual of length `d` (in standard deviations) into one whose
/// square is twice the Huber loss with threshold `k`: 1 within `k`, √(2k/d − k²/d²) beyond.
fn huber_scale(d: f64, k: Option<f64>) -> f64 {
    match k {
        Some(k) if d > k => (2.0 * k / d - (k * k) / (d * d)).sqrt(),
        _ => 1.0,
    }
}

impl Problem<'_> {
    fn residuals(&self, x: &DVector<f64>, kp: &mut [DVec3]) -> DVector<f64> {
        self.fwd.evaluate(&from_vec(x), kp);
        let mut r = DVector::zeros(self.n_kp * 3 + N_PARAMS - 3);
        let mut row = 0;
        for (k, o) in self.obs.iter().enumerate() {
            if let Some(o) = o {
                let d = (kp[k] - o.position) / o.sigma_m;
                let d = d * huber_scale(d.length(), self.huber_sigmas);
                r[row] = d.x;
                r[row + 1] = d.y;
                r[row + 2] = d.z;
                row += 3;
            }
        }
        for i in 3..N_PARAMS {
            r[row] = (x[i] - self.prior[i]) / self.prior_sigma[i];
            row += 1;
        }
        r
    }
}

/// Refines `init` against the observed keypoints (in the order of `fwd`'s points).
pub fn fit(
    fwd: &PointForward,
    obs: &[Option<KeypointObs>],
    init: &BodyParams,
    opts: &FitOptions,
) -> Fit {
    let n_kp = obs.iter().filter(|o| o.is_some()).count();
    let x0 = to_vec(init);
    let mut prior_sigma = DVector::from_element(N_PARAMS, opts.theta_sigma_rad);
    for i in 0..3 {
        prior_sigma[i] = f64::INFINITY;
        prior_sigma[3 + i] = opts.root_sigma_rad;
    }
    for i in 75..N_PARAMS {
        prior_sigma[i] = opts.beta_sigma;
    }
    let problem = Problem {
        fwd,
        obs,
        prior: x0.clone(),
        prior_sigma,
        n_kp,
        huber_sigmas: opts.huber_sigmas,
    };
    let mut kp = vec![DVec3::ZERO; fwd.len()];
    let mut x = x0;
    let mut r = problem.residuals(&x, &mut kp);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut jac = jacobian(&problem, &x, &r, &mut kp);
    for _ in 0..opts.iterations {
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &r;
        let mut improved = false;
        for _ in 0..6 {
            let mut a = jtj.clone();
            for i in 0..N_PARAMS {
                a[(i, i)] += lambda * (jtj[(i, i)] + 1e-9);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = chol.solve(&(-&jtr));
            let x_new = &x + &step;
            let r_new = problem.residuals(&x_new, &mut kp);
            let c_new = r_new.norm_squared();
            if c_new < cost {
                x = x_new;
                r = r_new;
                cost = c_new;
                lambda = (lambda * 0.3).max(1e-7);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
        jac = jacobian(&problem, &x, &r, &mut kp);
    }
    // Keypoint residuals at the solution.
    let params = from_vec(&x);
    fwd.evaluate(&params, &mut kp);
    let mut residuals_m = Vec::with_capacity(obs.len());
    let (mut sum_sq, mut chi2) = (0.0, 0.0);
    for (k, o) in obs.iter().enumerate() {
        residuals_m.push(o.map(|o| {
            let d = (kp[k] - o.position).length();
            sum_sq += d * d;
            chi2 += (d / o.sigma_m).powi(2);
            d
        }));
    }
    let dof = (n_kp * 3).saturating_sub(6).max(1) as f64;
    let reduced_chi2 = chi2 / dof;
    let jtj = jac.transpose() * &jac;
    let covariance = jtj
        .clone()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::from_diagonal_element(N_PARAMS, N_PARAMS, 1.0))
        * reduced_chi2.max(1.0);
    Fit {
        params,
        covariance,
        residuals_m,
        keypoint_rms_m: (sum_sq / n_kp.max(1) as f64).sqrt(),
        reduced_chi2,
    }
}

fn jacobian(
    problem: &Problem<'_>,
    x: &DVector<f64>,
    r: &DVector<f64>,
    kp: &mut [DVec3],
) -> DMatrix<f64> {
    let mut jac = DMatrix::zeros(r.len(), N_PARAMS);
    let h = 1e-6;
    let mut xp = x.clone();
    for i in 0..N_PARAMS {
        xp[i] += h;
        let rp = problem.residuals(&xp, kp);
        jac.set_column(i, &((rp - r) / h));
        xp[i] = x[i];
    }
    jac
}

/// The 95 % radius of a set of points' positions under the fit's covariance: for each point,
/// √(χ²₃(0.95) · λ_max) of its 3 × 3 covariance, which bounds the 95 % ellipsoid whatever its shape.
pub fn radius95(fwd: &PointForward, fit: &Fit) -> Vec<f64> {
    let x = to_vec(&fit.params);
    let n = fwd.len();
    let mut base = vec![DVec3::ZERO; n];
    fwd.evaluate(&fit.params, &mut base);
    let mut jac = vec![DMatrix::<f64>::zeros(3, N_PARAMS); n];
    let mut out = vec![DVec3::ZERO; n];
    let h = 1e-6;
    let mut xp = x.clone();
    for i in 0..N_PARAMS {
        xp[i] += h;
        fwd.evaluate(&from_vec(&xp), &mut out);
        for k in 0..n {
            let d = (out[k] - base[k]) / h;
            jac[k][(0, i)] = d.x;
            jac[k][(1, i)] = d.y;
            jac[k][(2, i)] = d.z;
        }
        xp[i] = x[i];
    }
    jac.iter()
        .map(|j| {
            let c = j * &fit.covariance * j.transpose();
            let lmax = nalgebra::SymmetricEigen::new(c)
                .eigenvalues
                .iter()
                .fold(0.0f64, |a, b| a.max(*b));
            (7.815 * lmax).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::huber_scale;

    #[test]
    fn a_scaled_residual_squares_to_twice_the_huber_loss() {
        let k = 3.0;
        for d in [0.0, 0.5, 2.9, 3.0, 3.1, 5.0, 40.0] {
            let huber = if d <= k {
                0.5 * d * d
            } else {
                k * (d - 0.5 * k)
            };
            let r = d * huber_scale(d, Some(k));
            assert!((r * r - 2.0 * huber).abs() < 1e-9, "d {d}: {r}");
            assert_eq!(huber_scale(d, None), 1.0);
        }
    }
}
