//! Linear triangulation (DLT): the 3D point whose projections best fit a set of 2D observations,
//! from the smallest singular vector of the stacked projection constraints.

use nalgebra::{Matrix3x4, Point2, Point3, SMatrix};

/// Triangulates from (projection matrix, normalised-free pixel, weight) triples; at least two.
///
/// Each view adds the rows `w (x P₃ − P₁)` and `w (y P₃ − P₂)`; rows are scaled so that a view's
/// weight, not its depth, sets its influence.
pub fn triangulate(views: &[(&Matrix3x4<f64>, Point2<f64>, f64)]) -> Option<Point3<f64>> {
    if views.len() < 2 {
        return None;
    }
    let mut ata = SMatrix::<f64, 4, 4>::zeros();
    for (p, x, w) in views {
        for row in [p.row(0) - p.row(2) * x.x, p.row(1) - p.row(2) * x.y] {
            let n = row.norm();
            if n < 1e-12 {
                continue;
            }
            let r = row * (*w / n);
            ata += r.transpose() * r;
        }
    }
    let eig = ata.symmetric_eigen();
    let k = (0..4).min_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]))?;
    let v = eig.eigenvectors.column(k);
    if v[3].abs() < 1e-12 {
        return None;
    }
    let p = Point3::new(v[0] / v[3], v[1] / v[3], v[2] / v[3]);
    p.coords.iter().all(|c| c.is_finite()).then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::{Camera, Intrinsics};

    #[test]
    fn exact_for_clean_views() {
        let cams: Vec<Camera> = [[2.0, -1.0, 1.5], [-2.0, -1.5, 1.2], [0.3, -2.5, 1.8]]
            .iter()
            .map(|e| {
                Camera::looking_at(
                    "c",
                    Intrinsics::l515_640x480(),
                    Point3::from(*e),
                    Point3::origin(),
                )
            })
            .collect();
        let truth = Point3::new(0.1, -0.2, 0.05);
        let ps: Vec<_> = cams.iter().map(|c| c.projection_matrix()).collect();
        let obs: Vec<_> = cams
            .iter()
            .zip(&ps)
            .map(|(c, p)| (p, c.project(&truth).unwrap().0, 1.0))
            .collect();
        let x = triangulate(&obs).unwrap();
        assert!((x - truth).norm() < 1e-9);
    }
}
