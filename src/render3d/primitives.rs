//! Geometry builders for the 3D view: the floor grid, the room axes, and simple shaded solids.

use std::sync::Arc;

use glam::Vec3;

use super::scene::{Geometry, LineVertex, MeshVertex, PointVertex};
use crate::cloud::PointCloud;

/// A square grid on the plane `z = z_m`, `half_size_m` from the origin each way.
pub fn floor_grid(z_m: f32, half_size_m: f32, step_m: f32) -> Geometry {
    let mut v = Vec::new();
    let n = (half_size_m / step_m).round() as i32;
    for i in -n..=n {
        let t = i as f32 * step_m;
        let major = i % 5 == 0;
        let c = if major {
            [96, 104, 116, 255]
        } else {
            [58, 63, 72, 255]
        };
        v.push(LineVertex {
            pos: [t, -half_size_m, z_m],
            color: c,
        });
        v.push(LineVertex {
            pos: [t, half_size_m, z_m],
            color: c,
        });
        v.push(LineVertex {
            pos: [-half_size_m, t, z_m],
            color: c,
        });
        v.push(LineVertex {
            pos: [half_size_m, t, z_m],
            color: c,
        });
    }
    Geometry::Lines(Arc::new(v))
}

/// The room frame's axes at the isocenter: X red, Y green, Z blue.
pub fn axes(length_m: f32) -> Geometry {
    let o = [0.0, 0.0, 0.0];
    let v = vec![
        LineVertex {
            pos: o,
            color: [230, 70, 60, 255],
        },
        LineVertex {
            pos: [length_m, 0.0, 0.0],
            color: [230, 70, 60, 255],
        },
        LineVertex {
            pos: o,
            color: [80, 200, 90, 255],
        },
        LineVertex {
            pos: [0.0, length_m, 0.0],
            color: [80, 200, 90, 255],
        },
        LineVertex {
            pos: o,
            color: [70, 130, 240, 255],
        },
        LineVertex {
            pos: [0.0, 0.0, length_m],
            color: [70, 130, 240, 255],
        },
    ];
    Geometry::Lines(Arc::new(v))
}

/// A point cloud as a points layer (grey when it has no colours).
pub fn cloud_points(cloud: &PointCloud) -> Geometry {
    let colored = cloud.has_colors();
    let v = cloud
        .positions_m
        .iter()
        .enumerate()
        .map(|(i, p)| PointVertex {
            pos: *p,
            color: if colored {
                let c = cloud.colors[i];
                [c[0], c[1], c[2], 255]
            } else {
                [200, 200, 200, 255]
            },
        })
        .collect();
    Geometry::Points(Arc::new(v))
}

/// A triangle mesh with flat-shaded normals from positions and triangle indices.
pub fn flat_mesh(positions: &[Vec3], triangles: &[[u32; 3]], color: [u8; 4]) -> Geometry {
    let mut vertices = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        let [a, b, c] = t.map(|i| positions.get(i as usize).copied().unwrap_or(Vec3::ZERO));
        let n = (b - a).cross(c - a).normalize_or_zero();
        for p in [a, b, c] {
            vertices.push(MeshVertex {
                pos: p.into(),
                normal: n.into(),
                color,
            });
        }
    }
    let indices = (0..vertices.len() as u32).collect();
    Geometry::Mesh {
        vertices: Arc::new(vertices),
        indices: Arc::new(indices),
    }
}

/// A mesh with smooth normals averaged over the triangles that share each vertex.
pub fn smooth_mesh(positions: &[Vec3], triangles: &[[u32; 3]], colors: &[[u8; 4]]) -> Geometry {
    let mut normals = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| i as usize);
        if a >= positions.len() || b >= positions.len() || c >= positions.len() {
            continue;
        }
        let n = (positions[b] - positions[a]).cross(positions[c] - positions[a]);
        normals[a] += n;
        normals[b] += n;
        normals[c] += n;
    }
    let vertices = positions
        .iter()
        .enumerate()
        .map(|(i, p)| MeshVertex {
            pos: (*p).into(),
            normal: normals[i].normalize_or_zero().into(),
            color: colors
                .get(i)
                .or(colors.first())
                .copied()
                .unwrap_or([200, 200, 200, 255]),
        })
        .collect();
    let indices = triangles
        .iter()
        .filter(|t| t.iter().all(|i| (*i as usize) < positions.len()))
        .flat_map(|t| *t)
        .collect();
    Geometry::Mesh {
        vertices: Arc::new(vertices),
        indices: Arc::new(indices),
    }
}

/// An axis-aligned box from `min` to `max`, flat-shaded.
pub fn box_mesh(min: Vec3, max: Vec3, color: [u8; 4]) -> Geometry {
    let (p, t) = box_triangles(min, max);
    flat_mesh(&p, &t, color)
}

/// The 8 corners and 12 triangles of an axis-aligned box (outward winding).
pub fn box_triangles(min: Vec3, max: Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let p = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { min.x } else { max.x },
                if i & 2 == 0 { min.y } else { max.y },
                if i & 4 == 0 { min.z } else { max.z },
            )
        })
        .collect();
    let t = vec![
        [0, 2, 1],
        [1, 2, 3], // -z
        [4, 5, 6],
        [5, 7, 6], // +z
        [0, 1, 4],
        [1, 5, 4], // -y
        [2, 6, 3],
        [3, 6, 7], // +y
        [0, 4, 2],
        [2, 4, 6], // -x
        [1, 3, 5],
        [3, 7, 5], // +x
    ];
    (p, t)
}

/// A UV sphere.
pub fn sphere_triangles(
    center: Vec3,
    radius: f32,
    rings: u32,
    segments: u32,
) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut p = Vec::new();
    for r in 0..=rings {
        let phi = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..=segments {
            let th = std::f32::consts::TAU * s as f32 / segments as f32;
            p.push(
                center + radius * Vec3::new(phi.sin() * th.cos(), phi.sin() * th.sin(), phi.cos()),
            );
        }
    }
    let mut t = Vec::new();
    let w = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let a = r * w + s;
            let b = a + w;
            t.push([a, b, a + 1]);
            t.push([a + 1, b, b + 1]);
        }
    }
    (p, t)
}

/// A flat-shaded marker: a small sphere.
pub fn marker(center: Vec3, radius: f32, color: [u8; 4]) -> Geometry {
    let (p, t) = sphere_triangles(center, radius, 8, 12);
    let colors = vec![color; p.len()];
    smooth_mesh(&p, &t, &colors)
}
