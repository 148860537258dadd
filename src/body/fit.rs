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

/// The forward-difference step of the Jacobians.
const H: f64 = 1e-6;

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
    /// The iterations stop once an accepted step lowers the cost by less than this share of
    /// it: the fit has converged, and the iterations left would each try and reject up to six
    /// steps.
    #[serde(default = "default_converged_share")]
    pub converged_share: f64,
}

fn default_converged_share() -> f64 {
    1e-4
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            iterations: 8,
            theta_sigma_rad: 0.35,
            root_sigma_rad: 0.5,
            beta_sigma: 1.0,
            huber_sigmas: Some(3.0),
            converged_share: default_converged_share(),
        }
    }
}

/// A fit's outcome.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The fitted parameters.
    pub params: BodyParams,
    /// The parameters' covariance (translation, θ, β), scaled by the residual, kept as the
    /// Cholesky factor of the information matrix JᵀJ it inverts (`None` when JᵀJ is singular:
    /// the covariance is then the identity): see [`Fit::propagate`].
    pub information: Option<nalgebra::Cholesky<f64, nalgebra::Dyn>>,
    /// The residual's scale on the covariance: the reduced χ², at least 1.
    pub covariance_scale: f64,
    /// Per keypoint: its distance to the fitted model, metres (`None` when not observed).
    pub residuals_m: Vec<Option<f64>>,
    /// RMS of those distances, metres.
    pub keypoint_rms_m: f64,
    /// Reduced χ² of the keypoint residuals (1 when the errors are as the sigmas say).
    pub reduced_chi2: f64,
    /// The Levenberg–Marquardt steps taken (accepted ones).
    pub steps: usize,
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
                let d = self.keypoint_residual(kp[k], o);
                r[row] = d.x;
                r[row + 1] = d.y;
                r[row + 2] = d.z;
                row += 3;
            }
        }
        for i in 3..N_PARAMS {
            r[row] = self.prior_residual(i, x[i]);
            row += 1;
        }
        r
    }

    /// A keypoint's offset from its observation in standard deviations, Huber-scaled.
    fn keypoint_residual(&self, point: DVec3, o: &KeypointObs) -> DVec3 {
        let d = (point - o.position) / o.sigma_m;
        d * huber_scale(d.length(), self.huber_sigmas)
    }

    /// Parameter `i`'s (at least 3) pull toward the prediction at the value `value`.
    fn prior_residual(&self, i: usize, value: f64) -> f64 {
        (value - self.prior[i]) / self.prior_sigma[i]
    }

    /// The first residual row of each observed keypoint.
    fn keypoint_rows(&self) -> Vec<Option<usize>> {
        let mut row = 0;
        self.obs
            .iter()
            .map(|o| {
                o.map(|_| {
                    row += 3;
                    row - 3
                })
            })
            .collect()
    }
}

impl Fit {
    /// The covariance J C Jᵀ of quantities whose Jacobian in the parameters is `jac` (one row
    /// each): with JᵀJ = LLᵀ and Y = L⁻¹Jᵀ, it is s YᵀY. No inverse is formed: a few
    /// triangular solves cost a fraction of inverting the 85 × 85 matrix.
    pub fn propagate(&self, jac: &DMatrix<f64>) -> DMatrix<f64> {
        let y = self
            .information
            .as_ref()
            .and_then(|c| c.l_dirty().solve_lower_triangular(&jac.transpose()));
        match y {
            Some(y) => y.tr_mul(&y) * self.covariance_scale,
            None => jac * jac.transpose() * self.covariance_scale,
        }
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
    let mut steps = 0;
    for _ in 0..opts.iterations {
        let (jtj, jtr) = normal_equations(&jac, &r, n_kp * 3);
        let (mut improved, mut converged) = (false, false);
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
                converged = cost - c_new < opts.converged_share * cost;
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
        steps += 1;
        jac = jacobian(&problem, &x, &r, &mut kp);
        if converged {
            break;
        }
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
    let (jtj, _) = normal_equations(&jac, &r, n_kp * 3);
    let information = jtj.cholesky();
    Fit {
        params,
        information,
        covariance_scale: reduced_chi2.max(1.0),
        residuals_m,
        keypoint_rms_m: (sum_sq / n_kp.max(1) as f64).sqrt(),
        reduced_chi2,
        steps,
    }
}

/// JᵀJ and Jᵀr. The first `keypoint_rows` rows are multiplied out; each prior row below them
/// has a single entry, on its parameter's column, so it only adds to the diagonal and to Jᵀr
/// (multiplying out its zeros would triple the work).
fn normal_equations(
    jac: &DMatrix<f64>,
    r: &DVector<f64>,
    keypoint_rows: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    let jk = jac.rows(0, keypoint_rows);
    let jkt = jk.transpose();
    let mut jtj = &jkt * jk;
    let mut jtr = &jkt * r.rows(0, keypoint_rows);
    for i in 3..N_PARAMS {
        let row = keypoint_rows + i - 3;
        let d = jac[(row, i)];
        jtj[(i, i)] += d * d;
        jtr[i] += d * r[row];
    }
    (jtj, jtr)
}

/// The residuals' Jacobian by forward differences. Translation and β move every keypoint, so
/// their columns take a full evaluation each; a joint's rotation moves only the keypoints below
/// it, so the 72 pose columns re-sum only those ([`PointForward::with_joint_rotation`]). Every
/// entry is the one a full evaluation per column gives, to the bit: the rows a column leaves
/// unchanged difference to exactly zero either way.
fn jacobian(
    problem: &Problem<'_>,
    x: &DVector<f64>,
    r: &DVector<f64>,
    kp: &mut [DVec3],
) -> DMatrix<f64> {
    let mut jac = DMatrix::zeros(r.len(), N_PARAMS);
    let mut xp = x.clone();
    for i in (0..3).chain(75..N_PARAMS) {
        xp[i] += H;
        let rp = problem.residuals(&xp, kp);
        jac.set_column(i, &((rp - r) / H));
        xp[i] = x[i];
    }
    let params = from_vec(x);
    let base = problem.fwd.linearize(&params);
    let rows = problem.keypoint_rows();
    let mut moved = Vec::new();
    for i in 3..75 {
        let (joint, axis) = ((i - 3) / 3, (i - 3) % 3);
        let value = x[i] + H;
        let mut axis_angle = params.pose[joint];
        axis_angle[axis] = value;
        problem
            .fwd
            .with_joint_rotation(&base, joint, axis_angle, &mut moved);
        for &(k, point) in &moved {
            if let (Some(Some(row)), Some(Some(o))) = (rows.get(k), problem.obs.get(k)) {
                let d = problem.keypoint_residual(point, o);
                for (a, da) in d.to_array().into_iter().enumerate() {
                    jac[(*row + a, i)] = (da - r[*row + a]) / H;
                }
            }
        }
        let row = problem.n_kp * 3 + i - 3;
        jac[(row, i)] = (problem.prior_residual(i, value) - r[row]) / H;
    }
    jac
}

/// The 95 % radius of a set of points' positions under the fit's covariance: for each point,
/// √(χ²₃(0.95) · λ_max) of its 3 × 3 covariance, which bounds the 95 % ellipsoid whatever its shape.
pub fn radius95(fwd: &PointForward, fit: &Fit) -> Vec<f64> {
    let x = to_vec(&fit.params);
    let n = fwd.len();
    let base = fwd.linearize(&fit.params);
    let mut jac = vec![DMatrix::<f64>::zeros(3, N_PARAMS); n];
    let mut column = |i: usize, k: usize, point: DVec3| {
        let d = (point - base.points[k]) / H;
        jac[k][(0, i)] = d.x;
        jac[k][(1, i)] = d.y;
        jac[k][(2, i)] = d.z;
    };
    // Translation and β move every point; a joint's rotation only those below it (the others'
    // columns stay zero, as their differences would be).
    let mut out = vec![DVec3::ZERO; n];
    let mut xp = x.clone();
    for i in (0..3).chain(75..N_PARAMS) {
        xp[i] += H;
        fwd.evaluate(&from_vec(&xp), &mut out);
        for (k, p) in out.iter().enumerate() {
            column(i, k, *p);
        }
        xp[i] = x[i];
    }
    let mut moved = Vec::new();
    for i in 3..75 {
        let (joint, axis) = ((i - 3) / 3, (i - 3) % 3);
        let mut axis_angle = fit.params.pose[joint];
        axis_angle[axis] = x[i] + H;
        fwd.with_joint_rotation(&base, joint, axis_angle, &mut moved);
        for &(k, p) in &moved {
            column(i, k, p);
        }
    }
    jac.iter()
        .map(|j| {
            let c = fit.propagate(j);
            // A covariance that is not finite makes the radius NaN (f64::max would drop a
            // NaN eigenvalue), which the console refuses as a target it cannot vouch for.
            if !c.iter().all(|v| v.is_finite()) {
                return f64::NAN;
            }
            let eigenvalues = nalgebra::SymmetricEigen::new(c).eigenvalues;
            if !eigenvalues.iter().all(|v| v.is_finite()) {
                return f64::NAN;
            }
            let lmax = eigenvalues.iter().copied().fold(0.0f64, f64::max);
            (7.815 * lmax).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::Body;
    use crate::body::joints::KeypointSet;
    use crate::body::prior::LyingPrior;
    use crate::util::rng::Rng;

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

    #[test]
    fn a_converged_fit_stops_early_where_the_full_iterations_land() {
        let body = Body::load_default().unwrap();
        let fwd = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let mut rng = Rng::new(21);
        let mut kp = vec![DVec3::ZERO; fwd.len()];
        let (mut saved, mut worst_mm): (usize, f64) = (0, 0.0);
        for _ in 0..6 {
            let truth = LyingPrior::default().sample(&body.model, &mut rng).params;
            fwd.evaluate(&truth, &mut kp);
            let obs: Vec<Option<KeypointObs>> = kp
                .iter()
                .map(|p| {
                    let noise = DVec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.008;
                    Some(KeypointObs {
                        position: *p + noise,
                        sigma_m: 0.008,
                    })
                })
                .collect();
            let init = BodyParams {
                translation: truth.translation + DVec3::new(0.03, -0.02, 0.01),
                ..BodyParams::default()
            };
            let all = FitOptions {
                iterations: 30,
                converged_share: 0.0,
                ..FitOptions::default()
            };
            let converged = FitOptions {
                iterations: 30,
                ..FitOptions::default()
            };
            let (a, b) = (
                fit(&fwd, &obs, &init, &all),
                fit(&fwd, &obs, &init, &converged),
            );
            assert!(b.steps <= a.steps);
            saved += a.steps - b.steps;
            let (mut pa, mut pb) = (vec![DVec3::ZERO; 15], vec![DVec3::ZERO; 15]);
            fwd.evaluate(&a.params, &mut pa);
            fwd.evaluate(&b.params, &mut pb);
            for (x, y) in pa.iter().zip(&pb) {
                worst_mm = worst_mm.max((*x - *y).length() * 1e3);
            }
            assert!(b.keypoint_rms_m <= a.keypoint_rms_m * 1.001 + 1e-6);
        }
        println!(
            "the early stop saved {saved} steps over 6 fits; keypoints moved {worst_mm:.4} mm at most"
        );
        assert!(saved > 0, "the convergence test saved no step");
        assert!(
            worst_mm < 0.5,
            "the early stop moved a keypoint {worst_mm:.3} mm"
        );
    }

    /// The Jacobian with a full evaluation per column, as it was computed before
    /// [`PointForward::with_joint_rotation`].
    fn brute_force_jacobian(
        problem: &Problem<'_>,
        x: &DVector<f64>,
        r: &DVector<f64>,
    ) -> DMatrix<f64> {
        let mut kp = vec![DVec3::ZERO; problem.fwd.len()];
        let mut jac = DMatrix::zeros(r.len(), N_PARAMS);
        let mut xp = x.clone();
        for i in 0..N_PARAMS {
            xp[i] += H;
            let rp = problem.residuals(&xp, &mut kp);
            jac.set_column(i, &((rp - r) / H));
            xp[i] = x[i];
        }
        jac
    }

    #[test]
    fn the_jacobian_is_the_one_a_full_evaluation_per_column_gives_to_the_bit() {
        let body = Body::load_default().unwrap();
        let fwd = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let mut rng = Rng::new(21);
        for round in 0..3 {
            let truth = LyingPrior::default().sample(&body.model, &mut rng).params;
            let mut kp = vec![DVec3::ZERO; fwd.len()];
            fwd.evaluate(&truth, &mut kp);
            // Noisy observations, one of them far off (beyond the Huber threshold), and one
            // keypoint missing, so that every kind of row is there.
            let obs: Vec<Option<KeypointObs>> = kp
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    (k != 4 + round).then(|| KeypointObs {
                        position: *p
                            + DVec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.01
                            + if k == 7 { DVec3::X * 0.2 } else { DVec3::ZERO },
                        sigma_m: 0.01,
                    })
                })
                .collect();
            let mut start = truth.clone();
            for r in &mut start.pose {
                *r += DVec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.05;
            }
            let x = to_vec(&start);
            let mut prior = x.clone();
            prior[10] += 0.1;
            let problem = Problem {
                fwd: &fwd,
                obs: &obs,
                prior,
                prior_sigma: DVector::from_element(N_PARAMS, 0.35),
                n_kp: obs.iter().flatten().count(),
                huber_sigmas: Some(3.0),
            };
            let r = problem.residuals(&x, &mut kp);
            let fast = jacobian(&problem, &x, &r, &mut kp);
            let slow = brute_force_jacobian(&problem, &x, &r);
            assert_eq!(fast, slow, "round {round}");
            assert!(fast.iter().filter(|v| **v != 0.0).count() > 1000);
        }
    }

    #[test]
    fn the_targets_radii_are_those_of_the_full_covariance_and_a_full_evaluation_per_parameter() {
        let body = Body::load_default().unwrap();
        let fwd = PointForward::new(&body.model, body.keypoints.of(KeypointSet::Paper15));
        let mut rng = Rng::new(4);
        let params = LyingPrior::default().sample(&body.model, &mut rng).params;
        let mut covariance = DMatrix::<f64>::identity(N_PARAMS, N_PARAMS) * 1e-4;
        covariance[(3, 4)] = 2e-5;
        covariance[(4, 3)] = 2e-5;
        covariance[(80, 80)] = 3e-3;
        let information = covariance.clone().try_inverse().unwrap().cholesky();
        assert!(information.is_some());
        let fit = Fit {
            params: params.clone(),
            information,
            covariance_scale: 1.5,
            residuals_m: Vec::new(),
            keypoint_rms_m: 0.0,
            reduced_chi2: 1.0,
            steps: 0,
        };
        // Each point's Jacobian with a full evaluation per parameter.
        let x = to_vec(&params);
        let mut base = vec![DVec3::ZERO; fwd.len()];
        fwd.evaluate(&params, &mut base);
        let mut out = base.clone();
        let mut xp = x.clone();
        let mut slow = vec![DMatrix::<f64>::zeros(3, N_PARAMS); fwd.len()];
        for i in 0..N_PARAMS {
            xp[i] += H;
            fwd.evaluate(&from_vec(&xp), &mut out);
            for (k, j) in slow.iter_mut().enumerate() {
                let d = (out[k] - base[k]) / H;
                j[(0, i)] = d.x;
                j[(1, i)] = d.y;
                j[(2, i)] = d.z;
            }
            xp[i] = x[i];
        }
        let expected: Vec<f64> = slow
            .iter()
            .map(|j| {
                let c = j * &covariance * j.transpose() * 1.5;
                let lmax = nalgebra::SymmetricEigen::new(c)
                    .eigenvalues
                    .iter()
                    .fold(0.0f64, |a, b| a.max(*b));
                (7.815 * lmax).sqrt()
            })
            .collect();
        let radii = radius95(&fwd, &fit);
        for (r, e) in radii.iter().zip(&expected) {
            assert!((r - e).abs() < 1e-9 * e, "{r} against {e}");
        }
        assert!(radii.iter().all(|r| *r > 0.0));
    }

    #[test]
    fn the_normal_equations_are_those_of_the_whole_jacobian() {
        let mut rng = Rng::new(2);
        let n_kp3 = 12 * 3;
        let rows = n_kp3 + N_PARAMS - 3;
        let mut jac = DMatrix::<f64>::zeros(rows, N_PARAMS);
        for k in 0..n_kp3 {
            for i in 0..N_PARAMS {
                jac[(k, i)] = rng.normal();
            }
        }
        for i in 3..N_PARAMS {
            jac[(n_kp3 + i - 3, i)] = 1.0 / 0.35 + rng.normal() * 1e-3;
        }
        let r = DVector::from_fn(rows, |_, _| rng.normal());
        let (jtj, jtr) = normal_equations(&jac, &r, n_kp3);
        let (dense_jtj, dense_jtr) = (jac.transpose() * &jac, jac.transpose() * &r);
        assert!((&jtj - &dense_jtj).amax() < 1e-12 * dense_jtj.amax());
        assert!((&jtr - &dense_jtr).amax() < 1e-12 * dense_jtr.amax());
    }
}
