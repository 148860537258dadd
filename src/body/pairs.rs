//! Synthetic training pairs for the body regressor: shapes and lying poses drawn from the prior,
//! posed with the body model, and their keypoints — the network learns (keypoints → θ, β).
//!
//! Keypoints are expressed relative to the mid-hip point; the global translation is not learnt
//! (it is the mid-hip offset, which the fit restores).

use glam::DVec3;

use super::joints::{KeypointSet, PAPER15};
use super::prior::LyingPrior;
use super::{Body, PosedBody};
use crate::util::rng::Rng;

/// The index of the left and right hip in [`PAPER15`].
fn hips() -> (usize, usize) {
    let i = |n: &str| PAPER15.iter().position(|p| *p == n).unwrap_or(0);
    (i("left_hip"), i("right_hip"))
}

/// Keypoints relative to their mid-hip point, and that point.
pub fn centred(kp: &[DVec3]) -> (Vec<DVec3>, DVec3) {
    let (l, r) = hips();
    let c = 0.5 * (kp[l] + kp[r]);
    (kp.iter().map(|p| *p - c).collect(), c)
}

/// `n` pairs: keypoints (n × 15 × 3, centred), θ (n × 72), β (n × 10), with per-keypoint noise of
/// `noise_m` (the network must tolerate triangulation noise).
pub fn generate(body: &Body, n: usize, seed: u64, noise_m: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let prior = LyingPrior {
        head_turn_max_deg: 40.0,
        ..LyingPrior::default()
    };
    let mut rng = Rng::new(seed);
    let mut posed = PosedBody::for_model(&body.model);
    let (mut kps, mut thetas, mut betas) = (
        Vec::with_capacity(n * 45),
        Vec::with_capacity(n * 72),
        Vec::with_capacity(n * 10),
    );
    for _ in 0..n {
        let s = prior.sample(&body.model, &mut rng);
        body.model.forward(&s.params, &mut posed);
        let kp = body.keypoints.keypoints(KeypointSet::Paper15, &posed);
        let (c, _) = centred(&kp);
        for p in c {
            kps.extend([
                p.x + rng.normal() * noise_m,
                p.y + rng.normal() * noise_m,
                p.z + rng.normal() * noise_m,
            ]);
        }
        thetas.extend(s.params.theta72());
        betas.extend(s.params.betas);
    }
    (kps, thetas, betas)
}
