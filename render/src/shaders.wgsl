// Unlit textured meshes into an undistorted pinhole image: R8 albedo and reversed-Z depth
// (d = near / z). The distortion remap runs on the CPU (remap.rs).

struct Camera {
    clip_from_world: mat4x4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var albedo: texture_2d<f32>;
@group(1) @binding(1) var albedo_sampler: sampler;

struct MeshOut {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_mesh(@location(0) p_world: vec3<f32>, @location(1) uv: vec2<f32>) -> MeshOut {
    var out: MeshOut;
    out.position = camera.clip_from_world * vec4<f32>(p_world, 1.0);
    out.uv = uv;
    return out;
}

@fragment
fn fs_mesh(in: MeshOut) -> @location(0) vec4<f32> {
    let g = textureSample(albedo, albedo_sampler, in.uv).r;
    return vec4<f32>(g, 0.0, 0.0, 1.0);
}
