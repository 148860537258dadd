//! Camera pose from 2D–3D correspondences: EPnP (Lepetit et al., 2009) for a closed-form start,
//! RANSAC over it against outliers, and Levenberg–Marquardt on the reprojection error.
//!
//! Image points are undistorted and normalised first (x = (u − cx) / fx, ...), so the solvers
//! work with an ideal pinhole; errors are reported in pixels.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::geometry::camera::Intrinsics;
use crate::util::rng::Rng;

/// A solved pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PnpResult {
    /// Maps room coordinates into the camera (x_cam = cam_from_room · x_room).
    pub cam_from_room: Isometry3<f64>,
    /// Root-mean-square reprojection error over the inliers, pixels.
    pub rms_px: f64,
    /// Which correspondences are inliers.
    pub inliers: Vec<bool>,
}

fn normalise(k: &Intrinsics, px: &Point2<f64>) -> Point2<f64> {
    let (x, y) = k.undistort_normalized(px);
    Point2::new(x, y)
}

/// Rigid transform that best maps `a` onto `b` (Kabsch/Umeyama without scale).
pub fn absolute_orientation(a: &[Point3<f64>], b: &[Point3<f64>]) -> Isometry3<f64> {
    let n = a.len() as f64;
    let ca = a.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p.coords - ca) * (q.coords - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Isometry3::identity();
    };
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb - rot * ca;
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// EPnP on normalised image points; needs at least 4 (6 recommended) non-degenerate points.
pub fn epnp(world: &[Point3<f64>], image: &[Point2<f64>]) -> Option<Isometry3<f64>> {
    let n = world.len();
    if n < 4 || image.len() != n {
        return None;
    }
    // Control points: the centroid and the principal directions.
    let c0 = world.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n as f64;
    let mut cov = Matrix3::zeros();
    for p in world {
        let d = p.coords - c0;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut cw = [c0; 4];
    for k in 0..3 {
        let s = (eig.eigenvalues[k].max(1e-12) / n as f64).sqrt();
        cw[k + 1] = c0 + eig.eigenvectors.column(k) * s;
    }
    let basis = Matrix3::from_columns(&[cw[1] - c0, cw[2] - c0, cw[3] - c0]);
    let inv = basis.try_inverse()?;
    let alphas: Vec<[f64; 4]> = world
        .iter()
        .map(|p| {
            let a = inv * (p.coords - c0);
            [1.0 - a.x - a.y - a.z, a.x, a.y, a.z]
        })
        .collect();
    let mut m = DMatrix::zeros(2 * n, 12);
    for (i, (a, q)) in alphas.iter().zip(image).enumerate() {
        for j in 0..4 {
            m[(2 * i, 3 * j)] = a[j];
            m[(2 * i, 3 * j + 2)] = -a[j] * q.x;
            m[(2 * i + 1, 3 * j + 1)] = a[j];
            m[(2 * i + 1, 3 * j + 2)] = -a[j] * q.y;
        }
    }
    let mtm = m.transpose() * &m;
    let e = mtm.symmetric_eigen();
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|a, b| e.eigenvalues[*a].total_cmp(&e.eigenvalues[*b]));
    let v: Vec<[Vector3<f64>; 4]> = order[..4]
        .iter()
        .map(|&k| {
            let col = e.eigenvectors.column(k);
            std::array::from_fn(|j| Vector3::new(col[3 * j], col[3 * j + 1], col[3 * j + 2]))
        })
        .collect();
    // Distance constraints between control points: L (6 × 10) β̃ = ρ.
    let pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let mut l = DMatrix::zeros(6, 10);
    let mut rho = nalgebra::DVector::zeros(6);
    for (r, (a, b)) in pairs.iter().enumerate() {
        let dv: Vec<Vector3<f64>> = (0..4).map(|k| v[k][*a] - v[k][*b]).collect();
        let row = [
            dv[0].dot(&dv[0]),
            2.0 * dv[0].dot(&dv[1]),
            dv[1].dot(&dv[1]),
            2.0 * dv[0].dot(&dv[2]),
            2.0 * dv[1].dot(&dv[2]),
            dv[2].dot(&dv[2]),
            2.0 * dv[0].dot(&dv[3]),
            2.0 * dv[1].dot(&dv[3]),
            2.0 * dv[2].dot(&dv[3]),
            dv[3].dot(&dv[3]),
        ];
        for (c, x) in row.iter().enumerate() {
            l[(r, c)] = *x;
        }
        rho[r] = (cw[*a] - cw[*b]).norm_squared();
    }
    let solve = |cols: &[usize]| -> Option<nalgebra::DVector<f64>> {
        let sub = DMatrix::from_fn(6, cols.len(), |r, c| l[(r, cols[c])]);
        sub.svd(true, true).solve(&rho, 1e-12).ok()
    };
    let mut candidates: Vec<[f64; 4]> = Vec::new();
    if let Some(b) = solve(&[0, 1, 3, 6]) {
        let b1 = b[0].abs().sqrt();
        if b1 > 0.0 {
            let s = b[0].signum();
            candidates.push([b1 * s, b[1] / b1 * s, b[2] / b1 * s, b[3] / b1 * s]);
        }
    }
    if let Some(b) = solve(&[0, 1, 2]) {
        let (b1, b2) = (b[0].abs().sqrt(), b[2].abs().sqrt());
        let b2 = if b[1] < 0.0 { -b2 } else { b2 };
        candidates.push([b1, b2, 0.0, 0.0]);
    }
    if let Some(b) = solve(&[0, 1, 2, 3, 4]) {
        let (b1, b2) = (b[0].abs().sqrt(), b[2].abs().sqrt());
        let b2 = if b[1] < 0.0 { -b2 } else { b2 };
        let b3 = if b1 > 0.0 { b[3] / b1 } else { 0.0 };
        candidates.push([b1, b2, b3, 0.0]);
    }
    let pose_of = |beta: &[f64; 4]| -> Option<Isometry3<f64>> {
        let mut cc = [Vector3::zeros(); 4];
        for (j, c) in cc.iter_mut().enumerate() {
            for k in 0..4 {
                *c += v[k][j] * beta[k];
            }
        }
        let mut pc: Vec<Point3<f64>> = alphas
            .iter()
            .map(|a| Point3::from(cc[0] * a[0] + cc[1] * a[1] + cc[2] * a[2] + cc[3] * a[3]))
            .collect();
        if pc.iter().filter(|p| p.z < 0.0).count() * 2 > pc.len() {
            pc.iter_mut().for_each(|p| p.coords = -p.coords);
        }
        Some(absolute_orientation(world, &pc))
    };
    let mut best: Option<(Isometry3<f64>, f64)> = None;
    for c in candidates {
        let c = gauss_newton_betas(&l, &rho, c);
        if let Some(p) = pose_of(&c) {
            let err = mean_error_normalised(&p, world, image);
            if best.as_ref().is_none_or(|b| err < b.1) {
                best = Some((p, err));
            }
        }
    }
    best.map(|b| b.0)
}

fn betas_products(b: &[f64; 4]) -> [f64; 10] {
    [
        b[0] * b[0],
        b[0] * b[1],
        b[1] * b[1],
        b[0] * b[2],
        b[1] * b[2],
        b[2] * b[2],
        b[0] * b[3],
        b[1] * b[3],
        b[2] * b[3],
        b[3] * b[3],
    ]
}

fn gauss_newton_betas(l: &DMatrix<f64>, rho: &nalgebra::DVector<f64>, mut b: [f64; 4]) -> [f64; 4] {
    for _ in 0..10 {
        let p = betas_products(&b);
        let mut jac = DMatrix::zeros(6, 4);
        let mut r = nalgebra::DVector::zeros(6);
        for row in 0..6 {
            let lr: Vec<f64> = (0..10).map(|c| l[(row, c)]).collect();
            r[row] = rho[row] - lr.iter().zip(&p).map(|(a, b)| a * b).sum::<f64>();
            jac[(row, 0)] = 2.0 * lr[0] * b[0] + lr[1] * b[1] + lr[3] * b[2] + lr[6] * b[3];
            jac[(row, 1)] = lr[1] * b[0] + 2.0 * lr[2] * b[1] + lr[4] * b[2] + lr[7] * b[3];
            jac[(row, 2)] = lr[3] * b[0] + lr[4] * b[1] + 2.0 * lr[5] * b[2] + lr[8] * b[3];
            jac[(row, 3)] = lr[6] * b[0] + lr[7] * b[1] + lr[8] * b[2] + 2.0 * lr[9] * b[3];
        }
        let Ok(step) = jac.clone().svd(true, true).solve(&r, 1e-12) else {
            break;
        };
        for k in 0..4 {
            b[k] += step[k];
        }
        if step.norm() < 1e-12 {
            break;
        }
    }
    b
}

fn mean_error_normalised(p: &Isometry3<f64>, world: &[Point3<f64>], image: &[Point2<f64>]) -> f64 {
    world
        .iter()
        .zip(image)
        .map(|(w, q)| {
            let c = p * w;
            if c.z <= 1e-9 {
                1e3
            } else {
                ((c.x / c.z - q.x).powi(2) + (c.y / c.z - q.y).powi(2)).sqrt()
            }
        })
        .sum::<f64>()
        / world.len() as f64
}

fn reprojection_px(k: &Intrinsics, p: &Isometry3<f64>, w: &Point3<f64>, px: &Point2<f64>) -> f64 {
    let c = p * w;
    if c.z <= 1e-9 {
        return 1e6;
    }
    let q = k.project_cam(&c);
    (q - px).norm()
}

/// The reprojection residuals (x, y per point, pixels) of `world` under a pose against `image`;
/// a point behind the camera is far off.
fn pixel_residuals(
    k: &Intrinsics,
    cam_from_room: &Isometry3<f64>,
    world: &[Point3<f64>],
    image: &[Point2<f64>],
) -> nalgebra::DVector<f64> {
    let mut r = nalgebra::DVector::zeros(2 * world.len());
    for (i, (w, q)) in world.iter().zip(image).enumerate() {
        let c = cam_from_room * w;
        let pr = if c.z > 1e-9 {
            k.project_cam(&c)
        } else {
            Point2::new(1e6, 1e6)
        };
        r[2 * i] = pr.x - q.x;
        r[2 * i + 1] = pr.y - q.y;
    }
    r
}

/// Refines a pose with Levenberg–Marquardt on the pixel reprojection error of the given points.
pub fn refine(
    k: &Intrinsics,
    start: Isometry3<f64>,
    world: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Isometry3<f64> {
    let mut pose = start;
    let n = world.len();
    let residuals = |p: &Isometry3<f64>| pixel_residuals(k, p, world, image);
    let apply = |p: &Isometry3<f64>, d: &[f64]| -> Isometry3<f64> {
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        Isometry3::from_parts(Translation3::new(d[3], d[4], d[5]), dr) * p
    };
    let mut r = residuals(&pose);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jac = DMatrix::zeros(2 * n, 6);
        for c in 0..6 {
            let mut d = [0.0; 6];
            d[c] = 1e-7;
            let rp = residuals(&apply(&pose, &d));
            jac.set_column(c, &((rp - &r) / 1e-7));
        }
        let jt = jac.transpose();
        let jtj = &jt * &jac;
        let g = &jt * &r;
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for i in 0..6 {
                a[(i, i)] += lambda * (1.0 + a[(i, i)]);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial = apply(&pose, step.as_slice());
            let rt = residuals(&trial);
            let ct = rt.norm_squared();
            if ct < cost {
                pose = trial;
                r = rt;
                let done = cost - ct < 1e-12 * cost.max(1e-12);
                cost = ct;
                lambda = (lambda * 0.3).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

/// How well a solved pose is pinned down: one standard deviation of the camera's position and
/// of its orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseUncertainty {
    /// Of the camera centre in the room, metres (the root of the three variances' sum).
    pub position_m: f64,
    /// Of its orientation, radians (the same over the three axes).
    pub angle_rad: f64,
    /// Of where it places what it sees at the room's origin (the isocenter, where the patient
    /// lies), metres: the markers hold the view of the room steadier than the camera's own
    /// centre, whose error along the optical axis a turn partly undoes there.
    pub at_isocenter_m: f64,
}

/// The pose's uncertainty from its correspondences, each corner once, at `sigma_px` per image
/// axis: the covariance `σ² (JᵀJ)⁻¹` of a perturbation of the camera's room position and its
/// orientation (about its own centre), at the solution. `None` when the correspondences leave
/// the pose unconstrained.
pub fn pose_uncertainty(
    k: &Intrinsics,
    cam_from_room: &Isometry3<f64>,
    world: &[Point3<f64>],
    image_px: &[Point2<f64>],
    sigma_px: f64,
) -> Option<PoseUncertainty> {
    let n = world.len();
    if n < 3 || image_px.len() != n {
        return None;
    }
    let room_from_cam = cam_from_room.inverse();
    let moved = |d: &[f64; 6]| {
        Translation3::new(d[0], d[1], d[2])
            * room_from_cam
            * UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5]))
    };
    let residuals = |d: &[f64; 6]| pixel_residuals(k, &moved(d).inverse(), world, image_px);
    // The point the camera sees at the isocenter, in its own frame, and where a perturbed pose
    // puts it in the room.
    let iso_cam = cam_from_room * Point3::origin();
    let iso_room = room_from_cam * iso_cam;
    let r0 = residuals(&[0.0; 6]);
    let mut jac = DMatrix::zeros(2 * n, 6);
    let mut jac_iso = nalgebra::Matrix3x6::zeros();
    for c in 0..6 {
        let mut d = [0.0; 6];
        d[c] = 1e-6;
        jac.set_column(c, &((residuals(&d) - &r0) / 1e-6));
        jac_iso.set_column(c, &((moved(&d) * iso_cam - iso_room) / 1e-6));
    }
    let info = jac.transpose() * &jac;
    let cov = info.try_inverse()? * (sigma_px * sigma_px);
    let (pos, ang) = (
        cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)],
        cov[(3, 3)] + cov[(4, 4)] + cov[(5, 5)],
    );
    let cov6 = nalgebra::Matrix6::from_fn(|i, j| cov[(i, j)]);
    let iso = (jac_iso * cov6 * jac_iso.transpose()).trace();
    let ok = [pos, ang, iso].iter().all(|v| v.is_finite() && *v >= 0.0);
    ok.then(|| PoseUncertainty {
        position_m: pos.sqrt(),
        angle_rad: ang.sqrt(),
        at_isocenter_m: iso.sqrt(),
    })
}

/// Robust pose: RANSAC over EPnP on minimal samples, then EPnP and LM on the inliers.
pub fn solve(
    k: &Intrinsics,
    world: &[Point3<f64>],
    image_px: &[Point2<f64>],
    inlier_px: f64,
    seed: u64,
) -> Option<PnpResult> {
    let n = world.len();
    if n < 6 {
        return None;
    }
    let norm: Vec<Point2<f64>> = image_px.iter().map(|p| normalise(k, p)).collect();
    let mut rng = Rng::new(seed);
    let mut best: Option<(Vec<bool>, usize)> = None;
    let iterations = 200.min(20 * n);
    for _ in 0..iterations {
        let mut idx: Vec<usize> = Vec::with_capacity(6);
        while idx.len() < 6 {
            let i = rng.below(n);
            if !idx.contains(&i) {
                idx.push(i);
            }
        }
        let w: Vec<Point3<f64>> = idx.iter().map(|i| world[*i]).collect();
        let q: Vec<Point2<f64>> = idx.iter().map(|i| norm[*i]).collect();
        let Some(pose) = epnp(&w, &q) else { continue };
        let inliers: Vec<bool> = (0..n)
            .map(|i| reprojection_px(k, &pose, &world[i], &image_px[i]) < inlier_px)
            .collect();
        let count = inliers.iter().filter(|b| **b).count();
        if best.as_ref().is_none_or(|b| count > b.1) {
            best = Some((inliers, count));
        }
        if count == n {
            break;
        }
    }
    let (mut inliers, count) = best?;
    if count < 6 {
        return None;
    }
    let mut pose = Isometry3::identity();
    for _ in 0..3 {
        let sel: Vec<usize> = (0..n).filter(|i| inliers[*i]).collect();
        let w: Vec<Point3<f64>> = sel.iter().map(|i| world[*i]).collect();
        let q: Vec<Point2<f64>> = sel.iter().map(|i| norm[*i]).collect();
        let px: Vec<Point2<f64>> = sel.iter().map(|i| image_px[*i]).collect();
        pose = refine(k, epnp(&w, &q)?, &w, &px);
        inliers = (0..n)
            .map(|i| reprojection_px(k, &pose, &world[i], &image_px[i]) < inlier_px)
            .collect();
    }
    let errs: Vec<f64> = (0..n)
        .filter(|i| inliers[*i])
        .map(|i| reprojection_px(k, &pose, &world[i], &image_px[i]))
        .collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    Some(PnpResult {
        cam_from_room: pose,
        rms_px: rms,
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epnp_and_refine_recover_a_pose_exactly_from_clean_points() {
        let k = Intrinsics::l515_640x480();
        let cam = crate::geometry::camera::Camera::looking_at(
            "c",
            k,
            Point3::new(1.5, -2.0, 1.6),
            Point3::new(0.0, 0.0, 0.0),
        );
        let truth = cam.room_from_cam.inverse();
        let mut rng = Rng::new(3);
        let world: Vec<Point3<f64>> = (0..30)
            .map(|_| {
                Point3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 0.5),
                )
            })
            .collect();
        let mut image: Vec<Point2<f64>> =
            world.iter().map(|w| k.project_cam(&(truth * w))).collect();
        // Five gross outliers.
        for p in image.iter_mut().take(5) {
            p.x += 80.0;
        }
        let r = solve(&k, &world, &image, 3.0, 1).expect("solved");
        assert!((r.cam_from_room.translation.vector - truth.translation.vector).norm() < 1e-6);
        assert!(r.cam_from_room.rotation.angle_to(&truth.rotation) < 1e-8);
        assert_eq!(r.inliers.iter().filter(|b| !**b).count(), 5);
    }
}
