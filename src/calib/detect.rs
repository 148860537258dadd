//! Detection of the calibration markers in colour images: adaptive threshold, dark connected
//! components, a quadrilateral fit to each component's convex hull with sub-pixel corners from
//! line fits, and decoding of the 4 × 4 code through a homography (any rotation, one wrong bit
//! corrected).

use nalgebra::{Matrix3, Point2, SMatrix, SVector};

use crate::sensors::RgbImage;
use crate::sim::markers::{GRID, dictionary, rotations};

/// A detected marker.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The marker id.
    pub id: u32,
    /// Corners (top-left, top-right, bottom-right, bottom-left of the marker), pixels.
    pub corners: [Point2<f64>; 4],
    /// Bits that had to be corrected.
    pub corrected_bits: u32,
}

fn gray(img: &RgbImage) -> Vec<f32> {
    img.data
        .chunks_exact(3)
        .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
        .collect()
}

/// Detects markers in an image.
pub fn detect(img: &RgbImage) -> Vec<Detection> {
    let (w, h) = (img.width as usize, img.height as usize);
    let g = gray(img);
    // Integral image for the local mean over a 31 × 31 window.
    let mut integral = vec![0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            row += f64::from(g[y * w + x]);
            integral[(y + 1) * (w + 1) + x + 1] = integral[y * (w + 1) + x + 1] + row;
        }
    }
    let r = 15usize;
    let dark: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let (x0, y0, x1, y1) = (
                x.saturating_sub(r),
                y.saturating_sub(r),
                (x + r + 1).min(w),
                (y + r + 1).min(h),
            );
            let s = integral[y1 * (w + 1) + x1]
                - integral[y0 * (w + 1) + x1]
                - integral[y1 * (w + 1) + x0]
                + integral[y0 * (w + 1) + x0];
            let mean = s / ((x1 - x0) * (y1 - y0)) as f64;
            f64::from(g[i]) < mean - 12.0
        })
        .collect();
    // Connected components (4-connected) of dark pixels.
    let mut label = vec![u32::MAX; w * h];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !dark[start] || label[start] != u32::MAX {
            continue;
        }
        let id = start as u32;
        let mut pixels = Vec::new();
        stack.push(start);
        label[start] = id;
        while let Some(p) = stack.pop() {
            pixels.push(p);
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if dark[q] && label[q] == u32::MAX {
                    label[q] = id;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        if pixels.len() < 60 || pixels.len() > w * h / 20 {
            continue;
        }
        if let Some(d) = quad_of(&pixels, w, h, &g) {
            out.push(d);
        }
    }
    // One detection per id: keep the largest.
    out.sort_by(|a: &Detection, b| a.id.cmp(&b.id).then(area(b).total_cmp(&area(a))));
    out.dedup_by_key(|d| d.id);
    out
}

fn area(d: &Detection) -> f64 {
    let c = &d.corners;
    0.5 * ((c[0].x * c[1].y - c[1].x * c[0].y)
        + (c[1].x * c[2].y - c[2].x * c[1].y)
        + (c[2].x * c[3].y - c[3].x * c[2].y)
        + (c[3].x * c[0].y - c[0].x * c[3].y))
        .abs()
}

fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], *p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

fn quad_of(pixels: &[usize], w: usize, h: usize, g: &[f32]) -> Option<Detection> {
    // Boundary pixel corners: use the outer corners of boundary pixels for the hull.
    let mut pts = Vec::new();
    for &p in pixels {
        let (x, y) = ((p % w) as f64, (p / w) as f64);
        pts.extend_from_slice(&[(x, y), (x + 1.0, y), (x, y + 1.0), (x + 1.0, y + 1.0)]);
    }
    let hull = convex_hull(pts);
    if hull.len() < 4 {
        return None;
    }
    let c = hull.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let c = (c.0 / hull.len() as f64, c.1 / hull.len() as f64);
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).powi(2) + (a.1 - b.1).powi(2);
    let i0 = (0..hull.len()).max_by(|a, b| d2(hull[*a], c).total_cmp(&d2(hull[*b], c)))?;
    let i2 =
        (0..hull.len()).max_by(|a, b| d2(hull[*a], hull[i0]).total_cmp(&d2(hull[*b], hull[i0])))?;
    let (p0, p2) = (hull[i0], hull[i2]);
    let side = |p: (f64, f64)| (p2.0 - p0.0) * (p.1 - p0.1) - (p2.1 - p0.1) * (p.0 - p0.0);
    let i1 = (0..hull.len()).max_by(|a, b| side(hull[*a]).total_cmp(&side(hull[*b])))?;
    let i3 = (0..hull.len()).min_by(|a, b| side(hull[*a]).total_cmp(&side(hull[*b])))?;
    let mut idx = [i0, i1, i2, i3];
    // Order around the hull.
    idx.sort_unstable();
    let corners0: Vec<(f64, f64)> = idx.iter().map(|i| hull[*i]).collect();
    // A quadrilateral: the hull must be close to it (area ratio).
    let quad_area = 0.5
        * (0..4)
            .map(|k| {
                let (a, b) = (corners0[k], corners0[(k + 1) % 4]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            .abs();
    let hull_area = 0.5
        * (0..hull.len())
            .map(|k| {
                let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            .abs();
    if quad_area < 0.85 * hull_area || quad_area < 80.0 {
        return None;
    }
    // Refine each side with a line fit to the hull points between its corners, then intersect.
    let mut lines = Vec::new();
    for k in 0..4 {
        let (a, b) = (idx[k], idx[(k + 1) % 4]);
        let mut seg = Vec::new();
        let mut i = a;
        loop {
            seg.push(hull[i]);
            if i == b {
                break;
            }
            i = (i + 1) % hull.len();
        }
        lines.push(fit_line(&seg));
    }
    let mut corners = [Point2::origin(); 4];
    for k in 0..4 {
        let (l1, l2) = (lines[(k + 3) % 4], lines[k]);
        let det = l1.0 * l2.1 - l2.0 * l1.1;
        if det.abs() < 1e-9 {
            return None;
        }
        corners[k] = Point2::new(
            (l1.2 * l2.1 - l2.2 * l1.1) / det,
            (l1.0 * l2.2 - l2.0 * l1.2) / det,
        );
        let p = corners[k];
        if p.x < -1.0 || p.y < -1.0 || p.x > w as f64 + 1.0 || p.y > h as f64 + 1.0 {
            return None;
        }
    }
    decode(corners, w, h, g)
}

/// A line a x + b y = c through points (total least squares).
fn fit_line(pts: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p.0 - mx, p.1 - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (a, b) = (-theta.sin(), theta.cos());
    (a, b, a * mx + b * my)
}

/// The homography that maps marker grid coordinates (0..GRID) to the image corners.
fn homography(corners: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let g = GRID as f64;
    let src = [(0.0, 0.0), (g, 0.0), (g, g), (0.0, g)];
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut bvec = SVector::<f64, 8>::zeros();
    for k in 0..4 {
        let (x, y) = src[k];
        let (u, v) = (corners[k].x, corners[k].y);
        a.set_row(
            2 * k,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                x,
                y,
                1.0,
                0.0,
                0.0,
                0.0,
                -u * x,
                -u * y,
            ]),
        );
        a.set_row(
            2 * k + 1,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                0.0,
                0.0,
                0.0,
                x,
                y,
                1.0,
                -v * x,
                -v * y,
            ]),
        );
        bvec[2 * k] = u;
        bvec[2 * k + 1] = v;
    }
    let s = a.lu().solve(&bvec)?;
    Some(Matrix3::new(
        s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], 1.0,
    ))
}

fn decode(corners: [Point2<f64>; 4], w: usize, h: usize, g: &[f32]) -> Option<Detection> {
    let hm = homography(&corners)?;
    let sample = |gx: f64, gy: f64| -> f32 {
        let p = hm * nalgebra::Vector3::new(gx, gy, 1.0);
        let (x, y) = (p.x / p.z, p.y / p.z);
        if x < 0.0 || y < 0.0 || x >= w as f64 - 1.0 || y >= h as f64 - 1.0 {
            return f32::NAN;
        }
        g[y as usize * w + x as usize]
    };
    let mut cells = [[0f32; GRID]; GRID];
    for (r, row) in cells.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            let mut s = 0.0;
            for (dx, dy) in [
                (0.35, 0.35),
                (0.65, 0.35),
                (0.35, 0.65),
                (0.65, 0.65),
                (0.5, 0.5),
            ] {
                s += sample(c as f64 + dx, r as f64 + dy);
            }
            *cell = s / 5.0;
        }
    }
    if cells.iter().flatten().any(|v| v.is_nan()) {
        return None;
    }
    let lo = cells.iter().flatten().cloned().fold(f32::MAX, f32::min);
    let hi = cells.iter().flatten().cloned().fold(f32::MIN, f32::max);
    if hi - lo < 30.0 {
        return None;
    }
    let thr = 0.5 * (lo + hi);
    let border_dark = (0..GRID).all(|k| {
        cells[0][k] < thr
            && cells[GRID - 1][k] < thr
            && cells[k][0] < thr
            && cells[k][GRID - 1] < thr
    });
    if !border_dark {
        return None;
    }
    let mut code = 0u16;
    for r in 0..4 {
        for c in 0..4 {
            if cells[r + 1][c + 1] >= thr {
                code |= 1 << (r * 4 + c);
            }
        }
    }
    // Find the dictionary entry and rotation; the image's code is the marker's code rotated.
    let mut best: Option<(u32, usize, u32)> = None;
    for (id, entry) in dictionary().iter().enumerate() {
        for (rot, r) in rotations(*entry).iter().enumerate() {
            let dist = (r ^ code).count_ones();
            if best.is_none_or(|b| dist < b.2) {
                best = Some((id as u32, rot, dist));
            }
        }
    }
    let (id, rot, dist) = best?;
    if dist > 1 {
        return None;
    }
    // The image shows the marker rotated by `rot` quarter turns clockwise: the marker's top-left
    // corner is image corner `rot` counted back.
    let mut ordered = [Point2::origin(); 4];
    for (k, slot) in ordered.iter_mut().enumerate() {
        *slot = corners[(k + rot) % 4];
    }
    Some(Detection {
        id,
        corners: ordered,
        corrected_bits: dist,
    })
}
