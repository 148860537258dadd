//! The CPU side of the 3D view: named layers of geometry with transforms and visibility.
//!
//! Geometry is shared behind `Arc`, so handing a snapshot of the scene to the renderer every frame
//! costs a few reference counts, and a layer is uploaded to the GPU only when its geometry
//! version changes.

use std::collections::BTreeMap;
use std::sync::Arc;

/// A point or line vertex: position in metres and an sRGB colour with alpha.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PointVertex {
    /// Position in the layer's frame, metres.
    pub pos: [f32; 3],
    /// sRGB colour and alpha.
    pub color: [u8; 4],
}

/// Line vertices are point vertices drawn in pairs.
pub type LineVertex = PointVertex;

/// A mesh vertex: position, normal and colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MeshVertex {
    /// Position in the layer's frame, metres.
    pub pos: [f32; 3],
    /// Unit normal in the layer's frame.
    pub normal: [f32; 3],
    /// sRGB colour and alpha.
    pub color: [u8; 4],
}

/// What a layer draws.
#[derive(Clone, Debug)]
pub enum Geometry {
    /// One pixel per point.
    Points(Arc<Vec<PointVertex>>),
    /// Line segments, two vertices each.
    Lines(Arc<Vec<LineVertex>>),
    /// An indexed triangle mesh, lit.
    Mesh {
        /// The vertices.
        vertices: Arc<Vec<MeshVertex>>,
        /// Three indices per triangle.
        indices: Arc<Vec<u32>>,
    },
}

impl Geometry {
    /// The number of primitives' vertices (points, line vertices, or mesh indices).
    pub fn element_count(&self) -> usize {
        match self {
            Self::Points(v) | Self::Lines(v) => v.len(),
            Self::Mesh { indices, .. } => indices.len(),
        }
    }
}

/// A named, drawable part of the scene.
#[derive(Clone, Debug)]
pub struct Layer {
    /// What it draws.
    pub geometry: Geometry,
    /// Maps the layer's vertices into the room frame.
    pub room_from_layer: glam::Mat4,
    /// A colour multiplier; alpha below 1 draws the layer blended, after opaque layers.
    pub tint: [f32; 4],
    /// Hidden layers are kept but not drawn.
    pub visible: bool,
    /// Changes whenever `geometry` changes; the renderer re-uploads on change.
    pub version: u64,
}

/// Named layers, drawn in name order (opaque first, then transparent).
#[derive(Clone, Debug, Default)]
pub struct Scene {
    layers: BTreeMap<String, Layer>,
    next_version: u64,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces a layer's geometry, keeping its visibility if it existed.
    pub fn set(&mut self, name: &str, geometry: Geometry) {
        self.next_version += 1;
        let version = self.next_version;
        match self.layers.get_mut(name) {
            Some(layer) => {
                layer.geometry = geometry;
                layer.version = version;
            }
            None => {
                self.layers.insert(
                    name.to_owned(),
                    Layer {
                        geometry,
                        room_from_layer: glam::Mat4::IDENTITY,
                        tint: [1.0; 4],
                        visible: true,
                        version,
                    },
                );
            }
        }
    }

    /// Sets a layer's transform (no re-upload).
    pub fn set_transform(&mut self, name: &str, room_from_layer: glam::Mat4) {
        if let Some(l) = self.layers.get_mut(name) {
            l.room_from_layer = room_from_layer;
        }
    }

    /// Sets a layer's tint (no re-upload).
    pub fn set_tint(&mut self, name: &str, tint: [f32; 4]) {
        if let Some(l) = self.layers.get_mut(name) {
            l.tint = tint;
        }
    }

    /// Shows or hides a layer.
    pub fn set_visible(&mut self, name: &str, visible: bool) {
        if let Some(l) = self.layers.get_mut(name) {
            l.visible = visible;
        }
    }

    /// Removes a layer.
    pub fn remove(&mut self, name: &str) {
        self.layers.remove(name);
    }

    /// Removes every layer whose name starts with `prefix`.
    pub fn remove_prefix(&mut self, prefix: &str) {
        self.layers.retain(|k, _| !k.starts_with(prefix));
    }

    /// A layer by name.
    pub fn get(&self, name: &str) -> Option<&Layer> {
        self.layers.get(name)
    }

    /// All layers in draw order.
    pub fn layers(&self) -> impl Iterator<Item = (&str, &Layer)> {
        self.layers.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// The bounding box of all visible geometry in the room frame, if any.
    pub fn bounds(&self) -> Option<(glam::Vec3, glam::Vec3)> {
        self.bounds_where(|_| true)
    }

    /// The bounding box of the visible layers whose names pass `keep`.
    pub fn bounds_where(&self, keep: impl Fn(&str) -> bool) -> Option<(glam::Vec3, glam::Vec3)> {
        let mut min = glam::Vec3::splat(f32::INFINITY);
        let mut max = glam::Vec3::splat(f32::NEG_INFINITY);
        let mut grow = |m: &glam::Mat4, p: [f32; 3]| {
            let q = m.transform_point3(glam::Vec3::from(p));
            if q.is_finite() {
                min = min.min(q);
                max = max.max(q);
            }
        };
        for (_, layer) in self.layers.iter().filter(|(n, l)| l.visible && keep(n)) {
            let m = &layer.room_from_layer;
            match &layer.geometry {
                Geometry::Points(v) | Geometry::Lines(v) => {
                    v.iter()
                        .step_by(1 + v.len() / 20_000)
                        .for_each(|p| grow(m, p.pos));
                }
                Geometry::Mesh { vertices, .. } => vertices
                    .iter()
                    .step_by(1 + vertices.len() / 20_000)
                    .for_each(|p| grow(m, p.pos)),
            }
        }
        min.is_finite().then_some((min, max))
    }
}
