// The 3D view's shaders: unlit points and lines, lit meshes, and the blit into egui's pass.

struct Camera {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    key_light: vec4<f32>,
};

struct Layer {
    room_from_layer: mat4x4<f32>,
    tint: vec4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var<uniform> layer: Layer;

struct FlatIn {
    @location(0) pos: vec3<f32>,
    @location(1) color: vec4<f32>,
};

struct FlatOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) color: vec4<f32>,
};

@vertex
fn vs_flat(v: FlatIn) -> FlatOut {
    var out: FlatOut;
    out.clip = camera.view_proj * layer.room_from_layer * vec4<f32>(v.pos, 1.0);
    out.color = v.color * layer.tint;
    return out;
}

@fragment
fn fs_flat(v: FlatOut) -> @location(0) vec4<f32> {
    return v.color;
}

struct MeshIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

struct MeshOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_mesh(v: MeshIn) -> MeshOut {
    var out: MeshOut;
    let world = layer.room_from_layer * vec4<f32>(v.pos, 1.0);
    out.clip = camera.view_proj * world;
    out.world = world.xyz;
    out.normal = (layer.room_from_layer * vec4<f32>(v.normal, 0.0)).xyz;
    out.color = v.color * layer.tint;
    return out;
}

@fragment
fn fs_mesh(v: MeshOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    var n = normalize(v.normal);
    let to_eye = normalize(camera.eye.xyz - v.world);
    // Two-sided: light the face the viewer sees.
    if (dot(n, to_eye) < 0.0) {
        n = -n;
    }
    let key = normalize(camera.key_light.xyz);
    let head = max(dot(n, to_eye), 0.0);
    let diffuse = max(dot(n, key), 0.0);
    let half_v = normalize(key + to_eye);
    let spec = pow(max(dot(n, half_v), 0.0), 32.0) * 0.15;
    let shade = 0.28 + 0.42 * head + 0.38 * diffuse;
    return vec4<f32>(min(v.color.rgb * shade + vec3<f32>(spec), vec3<f32>(1.0)), v.color.a);
}
