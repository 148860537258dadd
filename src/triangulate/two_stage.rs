//! Two-stage confidence-weighted triangulation (the paper's eq. 1), then a robust refinement.
//!
//! For each joint:
//! 1. every subset C of the cameras that saw it with |C| ≥ 2 gives a candidate, the DLT point of
//!    those views (the minimum-views rule lives in one place: [`ViewSubset`]);
//! 2. the candidate with the lowest reprojection error over *all* views, each view weighted by
//!    its detection confidence ρ, wins;
//!    (our addition: each view's error is squared and capped in that score, as MSAC scores a
//!    hypothesis, so one confident outlier cannot outweigh the views that agree, and when all
//!    views agree their joint point beats a two-view one, which the paper's plain sum of errors
//!    favours; a winner that fewer than two views confirm is refused);
//!    (and a candidate outside the [`JointBounds`], when they are set, is not a joint);
//! 3. the winner is refined by Levenberg–Marquardt on the ρ-weighted reprojection error with a
//!    Huber loss, over the winning subset's views plus any other view that agrees with it.
//!
//! The result carries the score vector V = (ρ, v, 1/ℓ), averaged over the views used, where ℓ is
//! the mean reprojection error in pixels.
//!
//! Everything here happens in the undistorted image, where the DLT's projection matrices hold:
//! observations come undistorted ([`crate::geometry::camera::Intrinsics::undistort_px`]) and
//! points reproject by the pinhole model ([`Camera::project_undistorted`]). Reprojecting through
//! the lens instead put undistorted pixels up to 6 cm off behind a wide-angle lens.

use nalgebra::{Matrix3, Matrix3x4, Point2, Point3, Vector3};

use super::bounds::JointBounds;
use super::dlt;
use super::noise::NoiseEstimate;
use crate::geometry::camera::Camera;

/// The Huber threshold over the estimated per-axis noise σ, with
/// [`TriangulatorOptions::adaptive_huber`]: the residual of a view is a 2D norm, whose RMS is
/// σ√2, and 1.345 of a standard deviation is the classic threshold at which Huber's estimator
/// keeps 95 % of least squares' efficiency on clean data.
pub const HUBER_NOISE_FACTOR: f64 = 1.345 * std::f64::consts::SQRT_2;

/// The fewest views a 3D point may come from.
pub const MIN_VIEWS: usize = 2;

/// One camera's 2D detection of a joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Pixel, in the undistorted image.
    pub uv: Point2<f64>,
    /// Detection confidence ρ in [0, 1].
    pub confidence: f64,
    /// Visibility v in [0, 1].
    pub visibility: f64,
}

/// A set of camera indices with at least [`MIN_VIEWS`] members. Constructing one is the only way
/// to triangulate, so no code path can triangulate from fewer views.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ViewSubset(Vec<usize>);

impl ViewSubset {
    /// A subset, or `None` when it has fewer than [`MIN_VIEWS`] cameras.
    pub fn new(cameras: Vec<usize>) -> Option<Self> {
        (cameras.len() >= MIN_VIEWS).then_some(Self(cameras))
    }

    /// The cameras.
    pub fn cameras(&self) -> &[usize] {
        &self.0
    }
}

/// Up to this many views, stage 1 tries every subset of at least [`MIN_VIEWS`] (2^n of them:
/// 4083 for 12); beyond it, all views and those leaving out one or two, so that a rig of many
/// cameras costs n² candidates, not 2^n.
pub const FULL_SEARCH_VIEWS: usize = 12;

/// The candidate subsets of the `valid` views (those that saw the joint).
fn candidate_subsets(valid: &[usize]) -> Vec<ViewSubset> {
    let n = valid.len();
    let keep = |left_out: &dyn Fn(usize) -> bool| {
        ViewSubset::new(
            valid
                .iter()
                .enumerate()
                .filter(|(i, _)| !left_out(*i))
                .map(|(_, c)| *c)
                .collect(),
        )
    };
    if n <= FULL_SEARCH_VIEWS {
        return (1u32..(1 << n))
            .filter_map(|mask| keep(&|i| mask >> i & 1 == 0))
            .collect();
    }
    let mut out: Vec<ViewSubset> = keep(&|_| false).into_iter().collect();
    for a in 0..n {
        out.extend(keep(&|i| i == a));
        for b in a + 1..n {
            out.extend(keep(&|i| i == a || i == b));
        }
    }
    out
}

/// Options.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangulatorOptions {
    /// Detections below this confidence are ignored.
    pub min_confidence: f64,
    /// The Huber threshold of the refinement, pixels (the least one, with `adaptive_huber`).
    pub huber_px: f64,
    /// The Huber threshold follows the detections' noise: it is [`HUBER_NOISE_FACTOR`] times
    /// the triangulator's running estimate of it ([`Triangulator::noise_px`]) when that is
    /// above `huber_px`. A fixed threshold tuned to a precise detector throws away much of a
    /// noisier one's information: with σ = 5 px and a 4 px threshold, the refined points were
    /// further from the truth than a plain DLT's.
    pub adaptive_huber: bool,
    /// A view joins the refinement when its error at the stage-2 winner is below this, pixels.
    pub inlier_px: f64,
    /// Use the confidences as weights (the paper's method); false gives plain reprojection error.
    pub weighted: bool,
    /// Run the subset search; false triangulates from all views at once (the baseline).
    pub subset_search: bool,
    /// Run the robust refinement.
    pub refine: bool,
    /// Caps each view's error in the stage-2 score at this many pixels, so one gross outlier
    /// cannot outweigh the views that agree (`None` = the paper's plain weighted sum).
    pub truncate_px: Option<f64>,
    /// Scores stage 2 by squared errors (capped at `truncate_px`²), as MSAC does, rather than by
    /// the paper's plain errors. A sum of plain errors favours a two-view candidate, which fits
    /// two views exactly, over the all-view point even when every view agrees; squares favour the
    /// least-squares point of the views that agree.
    pub squared_cost: bool,
    /// Refuses a joint whose best candidate is confirmed by fewer than two views within
    /// `inlier_px` (with three cameras: two of them are wrong, and no point is trustworthy).
    pub require_consensus: bool,
}

impl Default for TriangulatorOptions {
    fn default() -> Self {
        Self {
            min_confidence: 0.05,
            huber_px: 4.0,
            adaptive_huber: true,
            inlier_px: 15.0,
            weighted: true,
            subset_search: true,
            refine: true,
            truncate_px: Some(15.0),
            squared_cost: true,
            require_consensus: true,
        }
    }
}

/// A triangulated joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Triangulated {
    /// The point, room frame.
    pub point: Point3<f64>,
    /// Mean confidence ρ over the views used.
    pub confidence: f64,
    /// Mean visibility v over the views used.
    pub visibility: f64,
    /// Mean reprojection error ℓ over the views used, pixels.
    pub reprojection_px: f64,
    /// The cameras used (indices).
    pub cameras: Vec<usize>,
}

impl Triangulated {
    /// The score vector V = (ρ, v, 1/ℓ); 1/ℓ is capped at 10 (ℓ below 0.1 px).
    pub fn scores(&self) -> [f64; 3] {
        [
            self.confidence,
            self.visibility,
            1.0 / self.reprojection_px.max(0.1),
        ]
    }
}

/// One joint's triangulation before it is counted in the exclusion statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    /// The point, or `None` when the joint was refused (or fewer than two views offered).
    pub point: Option<Triangulated>,
    /// The cameras whose observations were offered (confident enough and finite).
    pub offered: Vec<usize>,
}

/// Triangulates joints for a fixed set of cameras and keeps exclusion statistics.
pub struct Triangulator {
    cameras: Vec<Camera>,
    projections: Vec<Matrix3x4<f64>>,
    /// Options.
    pub options: TriangulatorOptions,
    seen: Vec<u64>,
    excluded: Vec<u64>,
    refused: u64,
    attempted: u64,
    bounds: Option<JointBounds>,
    noise: NoiseEstimate,
}

impl Triangulator {
    /// A triangulator for these cameras.
    pub fn new(cameras: Vec<Camera>, options: TriangulatorOptions) -> Self {
        let projections = cameras.iter().map(Camera::projection_matrix).collect();
        let n = cameras.len();
        Self {
            cameras,
            projections,
            options,
            seen: vec![0; n],
            excluded: vec![0; n],
            refused: 0,
            attempted: 0,
            bounds: None,
            noise: NoiseEstimate::default(),
        }
    }

    /// Sets where joints can be (`None`: anywhere); the table moves, so the tracker sets it for
    /// every frameset.
    pub fn set_bounds(&mut self, bounds: Option<JointBounds>) {
        self.bounds = bounds;
    }

    fn in_bounds(&self, x: &Point3<f64>) -> bool {
        self.bounds.as_ref().is_none_or(|b| b.contains(x))
    }

    /// The cameras.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    fn error_px(&self, cam: usize, x: &Point3<f64>, uv: &Point2<f64>) -> f64 {
        match self.cameras[cam].project_undistorted(x) {
            Some((p, _)) => (p - uv).norm(),
            None => 1e4,
        }
    }

    /// Triangulates one joint from one observation per camera (`None` = not detected), and
    /// counts which cameras were left out.
    pub fn triangulate(&mut self, obs: &[Option<Observation>]) -> Option<Triangulated> {
        let solution = self.solve(obs);
        self.record(&solution);
        solution.point
    }

    /// Counts a solution in the exclusion statistics: each offered camera was seen, and left out
    /// unless the point used it (all of them when the joint was refused).
    pub fn record(&mut self, solution: &Solution) {
        if solution.offered.len() < MIN_VIEWS {
            return;
        }
        self.attempted += 1;
        if solution.point.is_none() {
            self.refused += 1;
        }
        if let Some(t) = &solution.point {
            self.noise.push(t);
        }
        let used = solution.point.as_ref().map_or(&[][..], |t| &t.cameras[..]);
        for &c in &solution.offered {
            self.seen[c] += 1;
            if !used.contains(&c) {
                self.excluded[c] += 1;
            }
        }
    }

    /// Triangulates one joint without counting it (see [`Self::record`]).
    pub fn solve(&self, obs: &[Option<Observation>]) -> Solution {
        let opts = &self.options;
        let valid: Vec<usize> = (0..obs.len().min(self.cameras.len()))
            .filter(|&c| {
                obs[c].is_some_and(|o| {
                    o.confidence >= opts.min_confidence && o.uv.x.is_finite() && o.uv.y.is_finite()
                })
            })
            .collect();
        let refused = |valid: Vec<usize>| Solution {
            point: None,
            offered: valid,
        };
        let Some(all) = ViewSubset::new(valid.clone()) else {
            return refused(valid);
        };
        let weight = |c: usize| {
            if opts.weighted {
                obs[c].map_or(0.0, |o| o.confidence)
            } else {
                1.0
            }
        };
        let dlt_of = |s: &ViewSubset| -> Option<Point3<f64>> {
            let views: Vec<_> = s
                .cameras()
                .iter()
                .map(|&c| {
                    (
                        &self.projections[c],
                        obs[c].map_or(Point2::origin(), |o| o.uv),
                        1.0,
                    )
                })
                .collect();
            dlt::triangulate(&views)
        };
        // Stage 1: candidates from every subset of at least two views (or only all views).
        let subsets: Vec<ViewSubset> = if opts.subset_search {
            candidate_subsets(&valid)
        } else {
            vec![all.clone()]
        };
        // Stage 2: the candidate with the lowest confidence-weighted error over all views.
        let mut best: Option<(Point3<f64>, ViewSubset, f64)> = None;
        for s in subsets {
            let Some(x) = dlt_of(&s).filter(|x| self.in_bounds(x)) else {
                continue;
            };
            let cap = opts.truncate_px.unwrap_or(f64::INFINITY);
            let cost: f64 = valid
                .iter()
                .map(|&c| {
                    let e = self
                        .error_px(c, &x, &obs[c].map_or(Point2::origin(), |o| o.uv))
                        .min(cap);
                    weight(c) * if opts.squared_cost { e * e } else { e }
                })
                .sum();
            if best.as_ref().is_none_or(|b| cost < b.2) {
                best = Some((x, s, cost));
            }
        }
        let Some((mut x, subset, _)) = best else {
            // No candidate: every one lies outside the bounds (or no subset gave a point).
            return refused(valid);
        };
        if opts.require_consensus {
            let agreeing = valid
                .iter()
                .filter(|&&c| {
                    self.error_px(c, &x, &obs[c].map_or(Point2::origin(), |o| o.uv))
                        < opts.inlier_px
                })
                .count();
            if agreeing < MIN_VIEWS {
                return refused(valid);
            }
        }
        // The views that agree with the winner take part in the refinement.
        let mut used: Vec<usize> = valid
            .iter()
            .copied()
            .filter(|&c| {
                subset.cameras().contains(&c)
                    || self.error_px(c, &x, &obs[c].map_or(Point2::origin(), |o| o.uv))
                        < opts.inlier_px
            })
            .collect();
        if let Some(s) = ViewSubset::new(used.clone()) {
            if opts.refine {
                let huber_px = match self.noise.sigma_px {
                    Some(n) if opts.adaptive_huber => opts.huber_px.max(HUBER_NOISE_FACTOR * n),
                    _ => opts.huber_px,
                };
                x = self.refine(x, &s, obs, &weight, huber_px);
            }
        } else {
            used = subset.cameras().to_vec();
        }
        let n = used.len() as f64;
        let err = used
            .iter()
            .map(|&c| self.error_px(c, &x, &obs[c].map_or(Point2::origin(), |o| o.uv)))
            .sum::<f64>()
            / n;
        let point = Some(Triangulated {
            point: x,
            confidence: used
                .iter()
                .map(|&c| obs[c].map_or(0.0, |o| o.confidence))
                .sum::<f64>()
                / n,
            visibility: used
                .iter()
                .map(|&c| obs[c].map_or(0.0, |o| o.visibility))
                .sum::<f64>()
                / n,
            reprojection_px: err,
            cameras: used,
        });
        Solution {
            point,
            offered: valid,
        }
    }

    /// Levenberg–Marquardt on ρ-weighted reprojection residuals with a Huber loss (IRLS weights).
    fn refine(
        &self,
        start: Point3<f64>,
        s: &ViewSubset,
        obs: &[Option<Observation>],
        weight: &dyn Fn(usize) -> f64,
        huber_px: f64,
    ) -> Point3<f64> {
        let mut x = start;
        let mut lambda = 1e-3;
        let residuals = |x: &Point3<f64>| -> Vec<(usize, nalgebra::Vector2<f64>)> {
            s.cameras()
                .iter()
                .filter_map(|&c| {
                    let (p, _) = self.cameras[c].project_undistorted(x)?;
                    Some((c, p - obs[c].map_or(Point2::origin(), |o| o.uv)))
                })
                .collect()
        };
        let huber = |r: f64| if r <= huber_px { 1.0 } else { huber_px / r };
        let cost = |x: &Point3<f64>| -> f64 {
            residuals(x)
                .iter()
                .map(|(c, r)| {
                    let e = r.norm();
                    let h = huber_px;
                    weight(*c)
                        * if e <= h {
                            0.5 * e * e
                        } else {
                            h * (e - 0.5 * h)
                        }
                })
                .sum()
        };
        let mut current = cost(&x);
        for _ in 0..20 {
            let res = residuals(&x);
            let mut jtj = Matrix3::zeros();
            let mut jtr = Vector3::zeros();
            for (c, r) in &res {
                let w = weight(*c) * huber(r.norm());
                let mut j = nalgebra::Matrix2x3::zeros();
                for k in 0..3 {
                    let mut xp = x;
                    xp[k] += 1e-6;
                    let Some((pp, _)) = self.cameras[*c].project_undistorted(&xp) else {
                        continue;
                    };
                    let rp = pp - obs[*c].map_or(Point2::origin(), |o| o.uv);
                    j.set_column(k, &((rp - r) / 1e-6));
                }
                jtj += j.transpose() * j * w;
                jtr += j.transpose() * r * w;
            }
            let mut improved = false;
            for _ in 0..8 {
                let mut a = jtj;
                for k in 0..3 {
                    a[(k, k)] += lambda * (1.0 + a[(k, k)]);
                }
                let Some(step) = a.lu().solve(&(-jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let trial = x + step;
                let c = cost(&trial);
                if c < current {
                    let done = current - c < 1e-10;
                    x = trial;
                    current = c;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = !done;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        x
    }

    /// The running estimate of the detections' noise per axis, pixels (`None` until enough
    /// joints were seen by three views): see [`super::noise`].
    pub fn noise_px(&self) -> Option<f64> {
        self.noise.sigma_px
    }

    /// The share of joints (with at least two detections) refused for lack of consensus.
    pub fn refusal_rate(&self) -> f64 {
        if self.attempted == 0 {
            0.0
        } else {
            self.refused as f64 / self.attempted as f64
        }
    }

    /// Per camera, since this triangulator was made: its detections offered (of joints that at
    /// least two cameras detected) and how many of those were left out (an outlier, or a joint
    /// refused).
    pub fn exclusion_counts(&self) -> Vec<(u64, u64)> {
        self.seen
            .iter()
            .copied()
            .zip(self.excluded.iter().copied())
            .collect()
    }

    /// How often each camera's detection was left out, as a fraction of its detections.
    pub fn exclusion_rates(&self) -> Vec<(String, f64, u64)> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                (
                    c.name.clone(),
                    if self.seen[i] > 0 {
                        self.excluded[i] as f64 / self.seen[i] as f64
                    } else {
                        0.0
                    },
                    self.seen[i],
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn many_views_cost_n_squared_candidates_and_never_fewer_than_two_views() {
        let few: Vec<usize> = (0..3).collect();
        assert_eq!(candidate_subsets(&few).len(), 4, "3 pairs and the triple");
        let many: Vec<usize> = (0..40).collect();
        let subsets = candidate_subsets(&many);
        assert_eq!(subsets.len(), 1 + 40 + 40 * 39 / 2);
        assert!(subsets.iter().all(|s| s.cameras().len() >= 38));
        assert!(candidate_subsets(&[7]).is_empty());
    }
}
