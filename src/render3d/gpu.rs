//! The wgpu side of the 3D view.
//!
//! [`Render3dResources`] lives in egui-wgpu's callback resources. Each frame the view hands a
//! [`ViewCallback`] to egui: in `prepare` it syncs the layers' GPU buffers with the scene snapshot
//! and renders them into the view's own colour + depth target (egui's own pass has no depth
//! attachment); in `paint` it blits that target into egui's pass.

use std::collections::HashMap;
use std::sync::Arc;

use eframe::egui_wgpu::{self, wgpu};
use wgpu::util::DeviceExt as _;

use super::scene::{Geometry, Layer, MeshVertex, PointVertex};

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The camera block of the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CameraUniform {
    /// Projection × view.
    pub view_proj: [[f32; 4]; 4],
    /// Eye position (w unused).
    pub eye: [f32; 4],
    /// Direction toward the key light (w unused).
    pub key_light: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct LayerUniform {
    room_from_layer: [[f32; 4]; 4],
    tint: [f32; 4],
}

/// What one frame of one view draws.
#[derive(Clone, Debug)]
pub struct FrameData {
    /// The visible layers, in draw order.
    pub layers: Vec<(String, Layer)>,
    /// The camera.
    pub camera: CameraUniform,
    /// Background colour (linear 0..1 as written to the target).
    pub clear: [f64; 4],
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Points,
    Lines,
    Mesh,
}

struct GpuLayer {
    version: u64,
    kind: Kind,
    vertices: wgpu::Buffer,
    indices: Option<wgpu::Buffer>,
    count: u32,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

struct Target {
    size: [u32; 2],
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    blit_bind_group: wgpu::BindGroup,
}

struct ViewGpu {
    camera_buffer: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    target: Option<Target>,
    layers: HashMap<String, GpuLayer>,
}

/// Pipelines and per-view GPU state, stored in egui-wgpu's callback resources.
pub struct Render3dResources {
    camera_layout: wgpu::BindGroupLayout,
    layer_layout: wgpu::BindGroupLayout,
    blit_layout: wgpu::BindGroupLayout,
    points: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    mesh: wgpu::RenderPipeline,
    mesh_blend: wgpu::RenderPipeline,
    blit: wgpu::RenderPipeline,
    sampler: wgpu::Sampler,
    views: HashMap<u64, ViewGpu>,
}

fn uniform_layout(device: &wgpu::Device, label: &str) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    })
}

impl Render3dResources {
    /// Creates the pipelines and installs them into an egui-wgpu render state.
    pub fn install(render_state: &egui_wgpu::RenderState) {
        let resources = Self::new(&render_state.device, render_state.target_format);
        render_state
            .renderer
            .write()
            .callback_resources
            .insert(resources);
    }

    fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render3d shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let blit_shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render3d blit"),
            source: wgpu::ShaderSource::Wgsl(include_str!("blit.wgsl").into()),
        });
        let camera_layout = uniform_layout(device, "render3d camera");
        let layer_layout = uniform_layout(device, "render3d layer");
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render3d blit"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let scene_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render3d scene"),
            bind_group_layouts: &[Some(&camera_layout), Some(&layer_layout)],
            immediate_size: 0,
        });
        let point_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Unorm8x4];
        let point_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<PointVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &point_attrs,
        })];
        let mesh_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4];
        let mesh_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<MeshVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &mesh_attrs,
        })];
        let pipeline = |label: &str,
                        vs: &str,
                        fs: &str,
                        buffers: &[Option<wgpu::VertexBufferLayout<'_>>],
                        topology: wgpu::PrimitiveTopology,
                        blend: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&scene_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(!blend),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend: blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let points = pipeline(
            "render3d points",
            "vs_flat",
            "fs_flat",
            &point_buffers,
            wgpu::PrimitiveTopology::PointList,
            false,
        );
        let lines = pipeline(
            "render3d lines",
            "vs_flat",
            "fs_flat",
            &point_buffers,
            wgpu::PrimitiveTopology::LineList,
            false,
        );
        let mesh = pipeline(
            "render3d mesh",
            "vs_mesh",
            "fs_mesh",
            &mesh_buffers,
            wgpu::PrimitiveTopology::TriangleList,
            false,
        );
        let mesh_blend = pipeline(
            "render3d mesh blended",
            "vs_mesh",
            "fs_mesh",
            &mesh_buffers,
            wgpu::PrimitiveTopology::TriangleList,
            true,
        );
        let blit_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render3d blit"),
            bind_group_layouts: &[Some(&blit_layout)],
            immediate_size: 0,
        });
        let blit = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("render3d blit"),
            layout: Some(&blit_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &blit_shader,
                entry_point: Some("vs_blit"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &blit_shader,
                entry_point: Some("fs_blit"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target_format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("render3d blit"),
            ..Default::default()
        });
        Self {
            camera_layout,
            layer_layout,
            blit_layout,
            points,
            lines,
            mesh,
            mesh_blend,
            blit,
            sampler,
            views: HashMap::new(),
        }
    }
}

fn view_mut<'a>(
    views: &'a mut HashMap<u64, ViewGpu>,
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    id: u64,
) -> &'a mut ViewGpu {
    views.entry(id).or_insert_with(|| {
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render3d camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render3d camera"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buffer.as_entire_binding(),
            }],
        });
        ViewGpu {
            camera_buffer,
            camera_bind_group,
            target: None,
            layers: HashMap::new(),
        }
    })
}

fn make_target(
    device: &wgpu::Device,
    size: [u32; 2],
    layout: &wgpu::BindGroupLayout,
    sampler: &wgpu::Sampler,
) -> Target {
    let extent = wgpu::Extent3d {
        width: size[0],
        height: size[1],
        depth_or_array_layers: 1,
    };
    let texture = |label: &str, format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let color = texture(
        "render3d color",
        COLOR_FORMAT,
        wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
    );
    let depth = texture(
        "render3d depth",
        DEPTH_FORMAT,
        wgpu::TextureUsages::RENDER_ATTACHMENT,
    );
    let color_view = color.create_view(&Default::default());
    let depth_view = depth.create_view(&Default::default());
    let blit_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("render3d blit"),
        layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&color_view),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::Sampler(sampler),
            },
        ],
    });
    Target {
        size,
        color_view,
        depth_view,
        blit_bind_group,
    }
}

fn upload_layer(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    name: &str,
    layer: &Layer,
) -> Option<GpuLayer> {
    let (kind, vertex_bytes, indices, count): (Kind, &[u8], Option<&[u32]>, usize) =
        match &layer.geometry {
            Geometry::Points(v) => (
                Kind::Points,
                bytemuck::cast_slice(v.as_slice()),
                None,
                v.len(),
            ),
            Geometry::Lines(v) => (
                Kind::Lines,
                bytemuck::cast_slice(v.as_slice()),
                None,
                v.len(),
            ),
            Geometry::Mesh { vertices, indices } => (
                Kind::Mesh,
                bytemuck::cast_slice(vertices.as_slice()),
                Some(indices.as_slice()),
                indices.len(),
            ),
        };
    if count == 0 || vertex_bytes.is_empty() {
        return None;
    }
    let vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(name),
        contents: vertex_bytes,
        usage: wgpu::BufferUsages::VERTEX,
    });
    let indices = indices.map(|i| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(name),
            contents: bytemuck::cast_slice(i),
            usage: wgpu::BufferUsages::INDEX,
        })
    });
    let uniform = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(name),
        size: std::mem::size_of::<LayerUniform>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(name),
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: uniform.as_entire_binding(),
        }],
    });
    Some(GpuLayer {
        version: layer.version,
        kind,
        vertices,
        indices,
        count: count as u32,
        uniform,
        bind_group,
    })
}

/// The paint callback of one 3D view for one frame.
pub struct ViewCallback {
    /// Which view (several may exist).
    pub view_id: u64,
    /// The target size in physical pixels.
    pub size_px: [u32; 2],
    /// What to draw.
    pub frame: Arc<FrameData>,
}

impl egui_wgpu::CallbackTrait for ViewCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        callback_resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(res) = callback_resources.get_mut::<Render3dResources>() else {
            return Vec::new();
        };
        let size = [self.size_px[0].max(1), self.size_px[1].max(1)];
        let Render3dResources {
            camera_layout,
            layer_layout,
            blit_layout,
            points,
            lines,
            mesh,
            mesh_blend,
            sampler,
            views,
            ..
        } = res;
        let view = view_mut(views, device, camera_layout, self.view_id);
        if view.target.as_ref().is_none_or(|t| t.size != size) {
            view.target = Some(make_target(device, size, blit_layout, sampler));
        }
        queue.write_buffer(
            &view.camera_buffer,
            0,
            bytemuck::bytes_of(&self.frame.camera),
        );

        view.layers
            .retain(|name, _| self.frame.layers.iter().any(|(n, _)| n == name));
        for (name, layer) in &self.frame.layers {
            let stale = view
                .layers
                .get(name)
                .is_none_or(|g| g.version != layer.version);
            if stale {
                match upload_layer(device, layer_layout, name, layer) {
                    Some(g) => {
                        view.layers.insert(name.clone(), g);
                    }
                    None => {
                        view.layers.remove(name);
                    }
                }
            }
            if let Some(g) = view.layers.get(name) {
                let u = LayerUniform {
                    room_from_layer: layer.room_from_layer.to_cols_array_2d(),
                    tint: layer.tint,
                };
                queue.write_buffer(&g.uniform, 0, bytemuck::bytes_of(&u));
            }
        }

        let Some(target) = view.target.as_ref() else {
            return Vec::new();
        };
        let [r, g, b, a] = self.frame.clear;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("render3d scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &target.color_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &view.camera_bind_group, &[]);
        for blended_pass in [false, true] {
            for (name, layer) in &self.frame.layers {
                let Some(g) = view.layers.get(name) else {
                    continue;
                };
                let blended = layer.tint[3] < 0.999 && g.kind == Kind::Mesh;
                if blended != blended_pass {
                    continue;
                }
                let pipeline = match (g.kind, blended) {
                    (Kind::Points, _) => &*points,
                    (Kind::Lines, _) => &*lines,
                    (Kind::Mesh, false) => &*mesh,
                    (Kind::Mesh, true) => &*mesh_blend,
                };
                pass.set_pipeline(pipeline);
                pass.set_bind_group(1, &g.bind_group, &[]);
                pass.set_vertex_buffer(0, g.vertices.slice(..));
                match &g.indices {
                    Some(ib) => {
                        pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                        pass.draw_indexed(0..g.count, 0, 0..1);
                    }
                    None => pass.draw(0..g.count, 0..1),
                }
            }
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        callback_resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(res) = callback_resources.get::<Render3dResources>() else {
            return;
        };
        let Some(target) = res.views.get(&self.view_id).and_then(|v| v.target.as_ref()) else {
            return;
        };
        render_pass.set_pipeline(&res.blit);
        render_pass.set_bind_group(0, &target.blit_bind_group, &[]);
        render_pass.draw(0..3, 0..1);
    }
}
