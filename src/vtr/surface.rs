//! Surface samples of the C-arm's links: points spread over the meshes' triangles at a given
//! spacing, so that no point of a surface is farther than `spacing / √2` from a sample, each
//! tagged with its link.

use glam::Vec3;

use crate::carm::robot::Robot;

/// A spatial cluster of samples: a ball that contains them, for culling.
#[derive(Clone, Debug)]
pub struct Chunk {
    /// Ball centre, link frame.
    pub centre: Vec3,
    /// Ball radius.
    pub radius: f32,
    /// The samples' range in [`LinkSamples::points`].
    pub range: std::ops::Range<usize>,
}

/// Samples of one link, in the link's frame, grouped into chunks.
#[derive(Clone, Debug)]
pub struct LinkSamples {
    /// The link's index in the robot.
    pub link: usize,
    /// The link's name.
    pub name: String,
    /// Points in the link frame, ordered by chunk.
    pub points: Vec<Vec3>,
    /// The chunks.
    pub chunks: Vec<Chunk>,
}

fn chunked(points: Vec<Vec3>, cell: f32) -> (Vec<Vec3>, Vec<Chunk>) {
    let mut groups: std::collections::BTreeMap<(i32, i32, i32), Vec<Vec3>> =
        std::collections::BTreeMap::new();
    for p in points {
        groups
            .entry((
                (p.x / cell).floor() as i32,
                (p.y / cell).floor() as i32,
                (p.z / cell).floor() as i32,
            ))
            .or_default()
            .push(p);
    }
    let mut out = Vec::new();
    let mut chunks = Vec::new();
    for (_, g) in groups {
        let centre = g.iter().fold(Vec3::ZERO, |a, b| a + *b) / g.len() as f32;
        let radius = g.iter().map(|p| (*p - centre).length()).fold(0.0, f32::max);
        let start = out.len();
        out.extend(g);
        chunks.push(Chunk {
            centre,
            radius,
            range: start..out.len(),
        });
    }
    (out, chunks)
}

/// Samples of a robot at a spacing, computed once per (robot file, spacing) and shared.
pub fn cached(robot: &Robot, spacing: f32) -> std::sync::Arc<Vec<LinkSamples>> {
    type Cache = std::sync::Mutex<
        std::collections::HashMap<(std::path::PathBuf, u32), std::sync::Arc<Vec<LinkSamples>>>,
    >;
    static CACHE: std::sync::OnceLock<Cache> = std::sync::OnceLock::new();
    let key = (robot.path.clone(), (spacing * 1e4).round() as u32);
    let cache = CACHE.get_or_init(Default::default);
    if let Some(s) = cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
        return s;
    }
    let s = std::sync::Arc::new(sample_robot(robot, spacing));
    if let Ok(mut c) = cache.lock() {
        c.insert(key, s.clone());
    }
    s
}

/// Samples every link with visuals at `spacing` metres: every point of a link's surface is then
/// within `spacing / √2` of a sample (see [`sample_triangle`]), which the test run's reach counts
/// on. Deterministic.
pub fn sample_robot(robot: &Robot, spacing: f32) -> Vec<LinkSamples> {
    let mut out = Vec::new();
    for (li, link) in robot.links.iter().enumerate() {
        let mut points = Vec::new();
        for vis in &link.visuals {
            let m = crate::geometry::iso_to_mat4(&vis.link_from_visual);
            for t in &vis.mesh.triangles {
                let [a, b, c] = t.map(|i| m.transform_point3(vis.mesh.positions[i as usize]));
                sample_triangle(a, b, c, spacing, &mut points);
            }
        }
        if !points.is_empty() {
            // Drop exact duplicates (the vertices and edge ends that triangles share); merging
            // near ones would loosen the coverage radius.
            let mut seen = std::collections::HashSet::with_capacity(points.len());
            points.retain(|p| seen.insert(p.to_array().map(f32::to_bits)));
            let (points, chunks) = chunked(points, 0.08);
            out.push(LinkSamples {
                link: li,
                name: link.name.clone(),
                points,
                chunks,
            });
        }
    }
    out
}

/// Appends samples of the triangle `abc` such that each of its points is within `spacing / √2` of
/// one, in about `area / spacing² + perimeter / spacing` points however thin it is.
///
/// The samples are a square lattice of side `spacing` in the triangle's plane, aligned with its
/// longest edge, plus the triangle's corners and every point where an edge crosses a lattice
/// line. The triangle's part of each lattice square is then a convex polygon whose corners are
/// all samples; a point of a convex polygon is no farther from its nearest corner than the
/// radius of a circle around all the corners, here at most the square's half-diagonal.
///
/// (A barycentric lattice with `longest edge / spacing` steps along two edges, used before, put
/// tens of thousands of points on a long thin triangle: a 2 m by 4 mm side of the mattress.)
pub fn sample_triangle(a: Vec3, b: Vec3, c: Vec3, spacing: f32, out: &mut Vec<Vec3>) {
    // Name the corners so that b–c is the longest edge and a the corner opposite it.
    let (ab, bc, ca) = ((b - a).length(), (c - b).length(), (a - c).length());
    let (a, b, c) = if bc >= ab && bc >= ca {
        (a, b, c)
    } else if ca >= ab {
        (b, c, a)
    } else {
        (c, a, b)
    };
    out.extend([a, b, c]);
    let len = (c - b).length();
    if !(len > 1e-9 && spacing > 0.0) {
        return;
    }
    let ex = (c - b) / len;
    let r = a - b;
    // The foot of the apex lies on b–c, since b–c is the longest edge.
    let ax = r.dot(ex).clamp(0.0, len);
    let perp = r - ex * r.dot(ex);
    let h = perp.length();
    let ey = if h > 1e-9 { perp / h } else { Vec3::ZERO };
    let at = |x: f32, y: f32| b + ex * x + ey * y;
    let d = spacing;
    // Rows of the lattice (y = j d), with their ends on the two short edges; row 0 is b–c.
    let rows = if h > 1e-9 { (h / d).floor() as i64 } else { 0 };
    for j in 0..=rows {
        let y = j as f32 * d;
        let t = if h > 1e-9 { (y / h).min(1.0) } else { 0.0 };
        let (xl, xr) = (ax * t, len - (len - ax) * t);
        out.push(at(xl, y));
        out.push(at(xr, y));
        let (i0, i1) = ((xl / d).ceil() as i64, (xr / d).floor() as i64);
        out.extend((i0..=i1).map(|i| at(i as f32 * d, y)));
    }
    // Where the short edges cross the lattice's columns (x = i d).
    if h > 1e-9 {
        let columns = (len / d).floor() as i64;
        for i in 1..=columns {
            let x = i as f32 * d;
            if x < ax {
                out.push(at(x, h * x / ax));
            } else if x > ax && len > ax {
                out.push(at(x, h * (len - x) / (len - ax)));
            }
        }
    }
}

/// A link's meshes for exact queries: parry meshes (with their bounding-volume trees) and the
/// link-from-mesh transforms.
pub type LinkMeshes = Vec<(parry3d::shape::TriMesh, glam::Affine3A)>;

/// Every link's exact meshes, built once per robot file and shared (building the trees costs
/// milliseconds; the test run needs them every time).
pub fn cached_meshes(robot: &Robot) -> std::sync::Arc<Vec<LinkMeshes>> {
    type Cache = std::sync::Mutex<
        std::collections::HashMap<std::path::PathBuf, std::sync::Arc<Vec<LinkMeshes>>>,
    >;
    static CACHE: std::sync::OnceLock<Cache> = std::sync::OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(m) = cache.lock().ok().and_then(|c| c.get(&robot.path).cloned()) {
        return m;
    }
    let meshes: Vec<LinkMeshes> = robot
        .links
        .iter()
        .map(|link| {
            link.visuals
                .iter()
                .filter_map(|vis| {
                    let mesh = parry3d::shape::TriMesh::new(
                        vis.mesh.positions.clone(),
                        vis.mesh.triangles.clone(),
                    )
                    .ok()?;
                    Some((
                        mesh,
                        glam::Affine3A::from_mat4(crate::geometry::iso_to_mat4(
                            &vis.link_from_visual,
                        )),
                    ))
                })
                .collect()
        })
        .collect();
    let m = std::sync::Arc::new(meshes);
    if let Ok(mut c) = cache.lock() {
        c.insert(robot.path.clone(), m.clone());
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carm::system::{BuiltinCArm, Suite};

    /// The largest distance from random points on a robot's surface to its nearest sample, and
    /// the number of samples.
    fn coverage(robot: &Robot, spacing: f32) -> (f32, usize) {
        let samples = sample_robot(robot, spacing);
        let mut rng = crate::util::rng::Rng::new(7);
        let mut worst = 0.0f32;
        let mut count = 0;
        for s in &samples {
            count += s.points.len();
            let key = |p: Vec3| (p / spacing).floor().as_ivec3();
            let mut grid: std::collections::HashMap<glam::IVec3, Vec<Vec3>> = Default::default();
            for p in &s.points {
                grid.entry(key(*p)).or_default().push(*p);
            }
            let link = &robot.links[s.link];
            for vis in &link.visuals {
                let m = crate::geometry::iso_to_mat4(&vis.link_from_visual);
                for t in &vis.mesh.triangles {
                    let [a, b, c] = t.map(|i| m.transform_point3(vis.mesh.positions[i as usize]));
                    for _ in 0..40 {
                        let (mut u, mut v) = (rng.uniform() as f32, rng.uniform() as f32);
                        if u + v > 1.0 {
                            (u, v) = (1.0 - u, 1.0 - v);
                        }
                        let q = a + (b - a) * u + (c - a) * v;
                        let k = key(q);
                        let mut best = f32::INFINITY;
                        for dz in -1..=1 {
                            for dy in -1..=1 {
                                for dx in -1..=1 {
                                    if let Some(ps) = grid.get(&(k + glam::IVec3::new(dx, dy, dz)))
                                    {
                                        for p in ps {
                                            best = best.min((*p - q).length());
                                        }
                                    }
                                }
                            }
                        }
                        worst = worst.max(best);
                    }
                }
            }
        }
        (worst, count)
    }

    #[test]
    fn every_surface_point_is_within_the_coverage_radius_of_a_sample() {
        let floor = Suite::builtin(BuiltinCArm::Floor).unwrap();
        let ceiling = Suite::builtin(BuiltinCArm::Ceiling).unwrap();
        for (name, robot) in [
            ("floor C-arm", &floor.carm.robot),
            ("ceiling C-arm", &ceiling.carm.robot),
            ("table", &floor.table.robot),
        ] {
            for spacing in [0.01f32, 0.02] {
                let (worst, count) = coverage(robot, spacing);
                eprintln!("{name} at {spacing} m: {count} samples, worst {worst:.5} m");
                assert!(
                    worst <= spacing * std::f32::consts::FRAC_1_SQRT_2 + 1e-5,
                    "{name} at {spacing} m: a surface point is {worst} m from every sample"
                );
            }
        }
    }

    #[test]
    fn a_long_thin_triangle_gets_samples_by_its_area_and_perimeter() {
        // A side of a 2 m mattress, 4 mm thick: half of it is one triangle.
        let (a, b, c) = (
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.004),
        );
        let mut points = Vec::new();
        sample_triangle(a, b, c, 0.01, &mut points);
        // 201 lattice points on the long edge, 200 column crossings on the slanted one, the row
        // ends and the corners.
        assert!(points.len() <= 420, "{} samples", points.len());
        for k in 0..=1000 {
            let u = k as f32 / 1000.0;
            let q = a + (c - a) * u + (b - c) * (u * 0.5);
            let nearest = points
                .iter()
                .map(|p| (*p - q).length())
                .fold(f32::INFINITY, f32::min);
            assert!(nearest <= 0.01 * std::f32::consts::FRAC_1_SQRT_2 + 1e-6);
        }
        // And a degenerate one: its corners.
        let mut points = Vec::new();
        sample_triangle(a, a, a, 0.01, &mut points);
        assert_eq!(points, vec![a; 3]);
    }
}
