//! Surface samples of the C-arm's links: points spread over the meshes' triangles at a given
//! spacing (at least one per triangle), each tagged with its link.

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

/// Samples every link with visuals at `spacing` metres (deterministic: a triangle gets points on a
/// regular barycentric lattice).
pub fn sample_robot(robot: &Robot, spacing: f32) -> Vec<LinkSamples> {
    let mut out = Vec::new();
    for (li, link) in robot.links.iter().enumerate() {
        let mut points = Vec::new();
        for vis in &link.visuals {
            let m = crate::geometry::iso_to_mat4(&vis.link_from_visual);
            for t in &vis.mesh.triangles {
                let [a, b, c] = t.map(|i| m.transform_point3(vis.mesh.positions[i as usize]));
                let longest = (b - a).length().max((c - b).length()).max((a - c).length());
                let n = ((longest / spacing).ceil() as usize).max(1);
                for i in 0..=n {
                    for j in 0..=(n - i) {
                        let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                        points.push(a + (b - a) * u + (c - a) * v);
                    }
                }
            }
        }
        if !points.is_empty() {
            // Merge near-duplicates (shared edges) on a grid of half the spacing.
            let inv = 2.0 / spacing;
            let mut seen = std::collections::HashSet::new();
            points.retain(|p| {
                seen.insert((
                    (p.x * inv).round() as i32,
                    (p.y * inv).round() as i32,
                    (p.z * inv).round() as i32,
                ))
            });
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
