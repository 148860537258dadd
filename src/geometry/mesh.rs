//! Triangle meshes: a builder for simple solids (boxes, cylinders, swept arcs), and OBJ in and
//! out. The C-arm and table CAD models, the simulated equipment, and the virtual test run's surface
//! samples all use these.

use std::io::Write as _;
use std::path::Path;

use glam::{Mat3, Vec3};

/// An indexed triangle mesh with per-vertex normals, in metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit normals, one per position.
    pub normals: Vec<Vec3>,
    /// Triangles (counter-clockwise seen from outside).
    pub triangles: Vec<[u32; 3]>,
}

/// A beam of rectangular cross-section swept along a circular arc around `centre`.
///
/// The arc lies in the plane spanned by `start` (a unit vector at angle 0) and `toward` (unit, at
/// 90°); `angles` are in radians. `radial` is the thickness toward the centre and `width` the size
/// across the plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArcBeam {
    /// The arc's centre.
    pub centre: Vec3,
    /// The radius of the beam's centre line.
    pub radius: f32,
    /// The direction at angle 0.
    pub start: Vec3,
    /// The direction at angle 90°.
    pub toward: Vec3,
    /// The angular span, radians.
    pub angles: (f32, f32),
    /// Thickness toward the centre.
    pub radial: f32,
    /// Size across the plane.
    pub width: f32,
    /// Segments along the arc.
    pub segments: u32,
}

/// What can go wrong reading a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read or parsed.
    #[error("mesh file {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

impl TriMesh {
    /// An empty mesh.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends another mesh.
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    fn quad(&mut self, corners: [Vec3; 4], normal: Vec3) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&corners);
        self.normals.extend_from_slice(&[normal; 4]);
        self.triangles.push([base, base + 1, base + 2]);
        self.triangles.push([base, base + 2, base + 3]);
    }

    /// Adds an axis-aligned box (in the mesh frame) from `min` to `max`.
    pub fn add_box(&mut self, min: Vec3, max: Vec3) -> &mut Self {
        self.add_oriented_box(0.5 * (min + max), 0.5 * (max - min), Mat3::IDENTITY)
    }

    /// Adds a box with centre, half extents and orientation.
    pub fn add_oriented_box(&mut self, centre: Vec3, half: Vec3, rot: Mat3) -> &mut Self {
        let axes = [rot.x_axis, rot.y_axis, rot.z_axis];
        for (a, &axis) in axes.iter().enumerate() {
            let (u, v) = (axes[(a + 1) % 3], axes[(a + 2) % 3]);
            let (hu, hv) = (half[(a + 1) % 3], half[(a + 2) % 3]);
            for sign in [1.0f32, -1.0] {
                let c = centre + axis * half[a] * sign;
                let (du, dv) = (u * hu, v * hv * sign);
                self.quad(
                    [c - du - dv, c + du - dv, c + du + dv, c - du + dv],
                    axis * sign,
                );
            }
        }
        self
    }

    /// Adds a cylinder between two points, with caps.
    pub fn add_cylinder(&mut self, p0: Vec3, p1: Vec3, radius: f32, segments: u32) -> &mut Self {
        self.add_frustum(p0, p1, radius, radius, segments)
    }

    /// Adds a truncated cone between two points, with caps.
    pub fn add_frustum(
        &mut self,
        p0: Vec3,
        p1: Vec3,
        r0: f32,
        r1: f32,
        segments: u32,
    ) -> &mut Self {
        let axis = (p1 - p0).normalize_or(Vec3::Z);
        let (u, v) = axis.any_orthonormal_pair();
        let n = segments.max(3);
        let slope = (r0 - r1) / (p1 - p0).length().max(1e-6);
        let base = self.positions.len() as u32;
        for i in 0..=n {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            let dir = u * a.cos() + v * a.sin();
            let normal = (dir + axis * slope).normalize();
            self.positions.push(p0 + dir * r0);
            self.normals.push(normal);
            self.positions.push(p1 + dir * r1);
            self.normals.push(normal);
        }
        for i in 0..n {
            let a = base + 2 * i;
            self.triangles.push([a, a + 2, a + 1]);
            self.triangles.push([a + 1, a + 2, a + 3]);
        }
        for (centre, r, normal) in [(p0, r0, -axis), (p1, r1, axis)] {
            if r <= 0.0 {
                continue;
            }
            let c = self.positions.len() as u32;
            self.positions.push(centre);
            self.normals.push(normal);
            for i in 0..=n {
                let a = std::f32::consts::TAU * i as f32 / n as f32;
                self.positions
                    .push(centre + (u * a.cos() + v * a.sin()) * r);
                self.normals.push(normal);
            }
            for i in 0..n {
                let (p, q) = (c + 1 + i, c + 2 + i);
                if normal.dot(axis) > 0.0 {
                    self.triangles.push([c, p, q]);
                } else {
                    self.triangles.push([c, q, p]);
                }
            }
        }
        self
    }

    /// Adds a beam of rectangular cross-section swept along a circular arc ([`ArcBeam`]).
    pub fn add_arc_beam(&mut self, arc: &ArcBeam) -> &mut Self {
        let ArcBeam {
            centre,
            radius,
            start,
            toward,
            angles,
            radial,
            width,
            segments,
        } = *arc;
        let plane_normal = start.cross(toward).normalize();
        let n = segments.max(2);
        let (r_in, r_out) = (radius - 0.5 * radial, radius + 0.5 * radial);
        let at = |t: f32| {
            let a = angles.0 + (angles.1 - angles.0) * t;
            start * a.cos() + toward * a.sin()
        };
        // Four faces: outer, inner, and the two sides.
        let faces: [(f32, f32, f32, f32, bool); 4] = [
            (r_out, r_out, -0.5, 0.5, true),
            (r_in, r_in, 0.5, -0.5, false),
            (r_in, r_out, 0.5, 0.5, true),
            (r_out, r_in, -0.5, -0.5, true),
        ];
        for (k, (ra, rb, wa, wb, _)) in faces.into_iter().enumerate() {
            let base = self.positions.len() as u32;
            for i in 0..=n {
                let d = at(i as f32 / n as f32);
                let normal = match k {
                    0 => d,
                    1 => -d,
                    2 => plane_normal,
                    _ => -plane_normal,
                };
                self.positions
                    .push(centre + d * ra + plane_normal * width * wa);
                self.normals.push(normal);
                self.positions
                    .push(centre + d * rb + plane_normal * width * wb);
                self.normals.push(normal);
            }
            for i in 0..n {
                let a = base + 2 * i;
                let tri1 = [a, a + 1, a + 2];
                let tri2 = [a + 1, a + 3, a + 2];
                // Orient each triangle so that it faces along its normal.
                for t in [tri1, tri2] {
                    let [p, q, r] = t.map(|i| self.positions[i as usize]);
                    let nrm = self.normals[t[0] as usize];
                    if (q - p).cross(r - p).dot(nrm) >= 0.0 {
                        self.triangles.push(t);
                    } else {
                        self.triangles.push([t[0], t[2], t[1]]);
                    }
                }
            }
        }
        // End caps.
        for (t, sign) in [(0.0f32, -1.0f32), (1.0, 1.0)] {
            let d = at(t);
            let tangent = plane_normal.cross(d) * sign;
            let c = |r: f32, w: f32| centre + d * r + plane_normal * width * w;
            let corners = [c(r_in, -0.5), c(r_out, -0.5), c(r_out, 0.5), c(r_in, 0.5)];
            let base = self.positions.len() as u32;
            self.quad(corners, tangent);
            let [p, q, r] = [0, 1, 2].map(|i| self.positions[base as usize + i]);
            if (q - p).cross(r - p).dot(tangent) < 0.0 {
                let l = self.triangles.len();
                for tri in &mut self.triangles[l - 2..] {
                    tri.swap(1, 2);
                }
            }
        }
        self
    }

    /// Adds a UV sphere.
    pub fn add_sphere(
        &mut self,
        centre: Vec3,
        radius: f32,
        rings: u32,
        segments: u32,
    ) -> &mut Self {
        let base = self.positions.len() as u32;
        for r in 0..=rings {
            let phi = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..=segments {
                let th = std::f32::consts::TAU * s as f32 / segments as f32;
                let n = Vec3::new(phi.sin() * th.cos(), phi.sin() * th.sin(), phi.cos());
                self.positions.push(centre + n * radius);
                self.normals.push(n);
            }
        }
        let w = segments + 1;
        for r in 0..rings {
            for s in 0..segments {
                let a = base + r * w + s;
                self.triangles.push([a, a + w, a + 1]);
                self.triangles.push([a + 1, a + w, a + w + 1]);
            }
        }
        self
    }

    /// Applies a transform to every vertex.
    pub fn transformed(&self, m: &glam::Affine3A) -> TriMesh {
        let rot = Mat3::from(m.matrix3);
        TriMesh {
            positions: self
                .positions
                .iter()
                .map(|p| m.transform_point3(*p))
                .collect(),
            normals: self
                .normals
                .iter()
                .map(|n| (rot * *n).normalize_or_zero())
                .collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// The bounding box.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.positions.iter();
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
    }

    /// The total surface area.
    pub fn area(&self) -> f32 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    /// Writes a Wavefront OBJ (positions, normals, triangles) atomically.
    pub fn write_obj(&self, path: &Path, comment: &str) -> std::io::Result<()> {
        crate::util::write_atomically(path, |w| {
            writeln!(w, "# {comment}")?;
            writeln!(
                w,
                "# units: metres; generated by autocbct (src/carm/cadgen.rs)"
            )?;
            for p in &self.positions {
                writeln!(w, "v {:.5} {:.5} {:.5}", p.x, p.y, p.z)?;
            }
            for n in &self.normals {
                writeln!(w, "vn {:.4} {:.4} {:.4}", n.x, n.y, n.z)?;
            }
            for t in &self.triangles {
                let [a, b, c] = t.map(|i| i + 1);
                writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
            }
            Ok(())
        })
    }

    /// Reads an OBJ file (all its shapes merged) with `tobj`.
    pub fn read_obj(path: &Path) -> Result<TriMesh, MeshError> {
        let err = |reason: String| MeshError::Read {
            path: path.display().to_string(),
            reason,
        };
        if !path.is_file() {
            return Err(err("the file does not exist".into()));
        }
        let opts = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let (models, _) = tobj::load_obj(path, &opts).map_err(|e| err(e.to_string()))?;
        let mut out = TriMesh::new();
        for m in models {
            let mesh = m.mesh;
            let mut part = TriMesh::new();
            part.positions = mesh
                .positions
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0], c[1], c[2]))
                .collect();
            if mesh.normals.len() == mesh.positions.len() {
                part.normals = mesh
                    .normals
                    .chunks_exact(3)
                    .map(|c| Vec3::new(c[0], c[1], c[2]))
                    .collect();
            }
            part.triangles = mesh
                .indices
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            if part
                .triangles
                .iter()
                .flatten()
                .any(|i| *i as usize >= part.positions.len())
            {
                return Err(err("a face refers to a missing vertex".into()));
            }
            if part.normals.len() != part.positions.len() {
                part.recompute_normals();
            }
            out.append(&part);
        }
        if out.triangles.is_empty() {
            return Err(err("no triangles".into()));
        }
        Ok(out)
    }

    /// Smooth normals from the triangles.
    pub fn recompute_normals(&mut self) {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let f = (b - a).cross(c - a);
            for i in t {
                n[*i as usize] += f;
            }
        }
        self.normals = n.into_iter().map(|v| v.normalize_or(Vec3::Z)).collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outward(m: &TriMesh, centre: Vec3) -> bool {
        m.triangles.iter().all(|t| {
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            let n = (b - a).cross(c - a);
            n.length() < 1e-9 || n.dot((a + b + c) / 3.0 - centre) > -1e-6
        })
    }

    #[test]
    fn box_faces_point_outward_and_area_is_right() {
        let mut m = TriMesh::new();
        m.add_box(Vec3::ZERO, Vec3::new(1.0, 2.0, 3.0));
        assert!(outward(&m, Vec3::new(0.5, 1.0, 1.5)));
        assert!((m.area() - 22.0).abs() < 1e-4);
    }

    #[test]
    fn cylinder_faces_point_outward() {
        let mut m = TriMesh::new();
        m.add_cylinder(Vec3::ZERO, Vec3::Z, 0.5, 24);
        assert!(outward(&m, Vec3::Z * 0.5));
    }

    #[test]
    fn obj_round_trip() {
        let mut m = TriMesh::new();
        m.add_box(Vec3::ZERO, Vec3::ONE);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.obj");
        m.write_obj(&p, "box").unwrap();
        let back = TriMesh::read_obj(&p).unwrap();
        assert_eq!(back.triangles.len(), 12);
        assert!((back.area() - 6.0).abs() < 1e-3);
    }
}
