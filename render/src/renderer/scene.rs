//! The scene on the device: all meshes in one vertex and one index buffer, one draw per
//! mesh with its material and bounds, and the per-frame choice and order of the draws
//! (frustum culling, near to far).

use std::ops::Range;

use nalgebra::{Isometry3, Vector3};

use crate::error::RenderError;
use crate::gpu::GpuContext;
use crate::mesh::{Scene, TexturedMesh};
use crate::texture::TextureStyles;

use super::pipeline::Vertex;
use super::textures::{self, TextureKey};

/// One mesh's slice of the index buffer and its material.
pub(super) struct Draw {
    pub(super) bind_group: wgpu::BindGroup,
    pub(super) indices: Range<u32>,
    /// Bounding sphere (world frame) for frustum culling.
    centre: Vector3<f64>,
    radius: f64,
    /// Bounding box (world frame) for near-to-far ordering.
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// The uploaded scene.
pub(super) struct SceneBuffers {
    /// Every mesh's vertices, world frame, f32.
    pub(super) vertices: wgpu::Buffer,
    /// Every mesh's triangles, indices into [`SceneBuffers::vertices`].
    pub(super) indices: wgpu::Buffer,
    /// One draw per non-empty mesh, in scene order.
    pub(super) draws: Vec<Draw>,
}

/// Check that a mesh is a well-formed triangle list (mesh `index` of the scene).
pub(super) fn validate_mesh(index: usize, m: &TexturedMesh) -> Result<(), RenderError> {
    if m.positions.len() != m.surface_m.len() {
        return Err(RenderError::InvalidMesh {
            mesh: index,
            reason: format!(
                "{} positions but {} surface coordinates",
                m.positions.len(),
                m.surface_m.len()
            ),
        });
    }
    if !m.indices.len().is_multiple_of(3)
        || m.indices.iter().any(|&k| k as usize >= m.positions.len())
    {
        return Err(RenderError::InvalidMesh {
            mesh: index,
            reason: "index out of range or not a triangle list".into(),
        });
    }
    Ok(())
}

/// Validate the scene, generate and upload its textures, and upload its geometry.
pub(super) fn upload_scene(
    ctx: &GpuContext,
    scene: &Scene,
    styles: &TextureStyles<'_>,
    material_layout: &wgpu::BindGroupLayout,
) -> Result<SceneBuffers, RenderError> {
    upload_scene_with_vertices(ctx, scene, styles, material_layout).map(|(b, _, _)| b)
}

/// The moving objects on the device: their meshes in their own (body)
/// frames, kept here, and a vertex buffer rewritten in the world frame at
/// every [`MovingBuffers::set_poses`]; textures stay fixed to the body.
pub(super) struct MovingBuffers {
    /// The uploaded meshes (world-frame vertices after `set_poses`).
    pub(super) buffers: SceneBuffers,
    /// Every mesh's vertices in its body frame.
    body_vertices: Vec<Vertex>,
    /// Per draw: its mesh (= the pose index) and vertex range.
    draw_meshes: DrawMeshes,
    /// Number of meshes (poses expected).
    meshes: usize,
}

impl MovingBuffers {
    /// Uploads `scene` (meshes in their body frames, drawn at the identity
    /// until the first `set_poses`).
    pub(super) fn upload(
        ctx: &GpuContext,
        scene: &Scene,
        styles: &TextureStyles<'_>,
        material_layout: &wgpu::BindGroupLayout,
    ) -> Result<Self, RenderError> {
        let (buffers, body_vertices, draw_meshes) =
            upload_scene_with_vertices(ctx, scene, styles, material_layout)?;
        Ok(Self {
            buffers,
            body_vertices,
            draw_meshes,
            meshes: scene.meshes.len(),
        })
    }

    /// Places mesh `k` at `world_from_body[k]`: rewrites the vertex buffer
    /// and the draws' bounds.
    pub(super) fn set_poses(
        &mut self,
        ctx: &GpuContext,
        world_from_body: &[Isometry3<f64>],
    ) -> Result<(), RenderError> {
        if world_from_body.len() != self.meshes {
            return Err(RenderError::PoseCount {
                expected: self.meshes,
                got: world_from_body.len(),
            });
        }
        let mut data = self.body_vertices.clone();
        for (d, (mesh, range)) in self.buffers.draws.iter_mut().zip(&self.draw_meshes) {
            let pose = world_from_body[*mesh];
            let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
            for v in &mut data[range.clone()] {
                let p = pose.transform_point(&nalgebra::Point3::new(
                    v.position[0] as f64,
                    v.position[1] as f64,
                    v.position[2] as f64,
                ));
                lo = lo.inf(&p.coords);
                hi = hi.sup(&p.coords);
                v.position = [p.x as f32, p.y as f32, p.z as f32];
            }
            d.centre = (lo + hi) / 2.0;
            d.radius = (hi - lo).norm() / 2.0;
            d.lo = lo;
            d.hi = hi;
        }
        ctx.queue
            .write_buffer(&self.buffers.vertices, 0, bytemuck::cast_slice(&data));
        Ok(())
    }
}

/// Per draw: its mesh index and vertex range.
type DrawMeshes = Vec<(usize, Range<usize>)>;

/// [`upload_scene`], also returning the vertex data and, per draw, its mesh
/// and vertex range.
fn upload_scene_with_vertices(
    ctx: &GpuContext,
    scene: &Scene,
    styles: &TextureStyles<'_>,
    material_layout: &wgpu::BindGroupLayout,
) -> Result<(SceneBuffers, Vec<Vertex>, DrawMeshes), RenderError> {
    let (keys, mesh_key) = textures::texture_keys(scene, styles)?;
    let chains = textures::generate_textures(&keys, styles);
    let bind_groups = textures::material_bind_groups(ctx, &chains, material_layout);
    let (vertex_data, index_data, draws, draw_meshes) =
        geometry(scene, &keys, &mesh_key, &bind_groups, styles);
    let vertices = create_buffer_init(
        ctx,
        "vertices",
        bytemuck::cast_slice(&vertex_data),
        wgpu::BufferUsages::VERTEX,
    );
    let indices = create_buffer_init(
        ctx,
        "indices",
        bytemuck::cast_slice(&index_data),
        wgpu::BufferUsages::INDEX,
    );
    Ok((
        SceneBuffers {
            vertices,
            indices,
            draws,
        },
        vertex_data,
        draw_meshes,
    ))
}

/// The vertex and index data of all meshes and one draw per mesh (sorted near to far per
/// camera and frame, for early depth rejection); bind groups shared between meshes with the
/// same texture. Texture coordinates are `surface_m · texels_per_metre / texture size`.
fn geometry(
    scene: &Scene,
    keys: &[TextureKey],
    mesh_key: &[usize],
    bind_groups: &[wgpu::BindGroup],
    styles: &TextureStyles<'_>,
) -> (Vec<Vertex>, Vec<u32>, Vec<Draw>, DrawMeshes) {
    let mut vertex_data: Vec<Vertex> = Vec::new();
    let mut index_data: Vec<u32> = Vec::new();
    let mut draws = Vec::new();
    let mut draw_meshes = Vec::new();
    for (mi, m) in scene.meshes.iter().enumerate() {
        let k = mesh_key[mi];
        let start = index_data.len() as u32;
        let base = vertex_data.len() as u32;
        let (tw, th) = (keys[k].1 as f64, keys[k].2 as f64);
        let tpm = styles.for_spec(&m.texture).texels_per_metre;
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for (p, s) in m.positions.iter().zip(&m.surface_m) {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
            vertex_data.push(Vertex {
                position: [p.x as f32, p.y as f32, p.z as f32],
                uv: [(s[0] * tpm / tw) as f32, (s[1] * tpm / th) as f32],
            });
        }
        index_data.extend(m.indices.iter().map(|&i| i + base));
        let end = index_data.len() as u32;
        if end > start {
            draw_meshes.push((mi, base as usize..vertex_data.len()));
            draws.push(Draw {
                bind_group: bind_groups[k].clone(),
                indices: start..end,
                centre: (lo + hi) / 2.0,
                radius: (hi - lo).norm() / 2.0,
                lo,
                hi,
            });
        }
    }
    if vertex_data.is_empty() {
        // An empty scene still gets one (degenerate) triangle to bind.
        vertex_data.push(Vertex {
            position: [0.0; 3],
            uv: [0.0; 2],
        });
        index_data.extend([0, 0, 0]);
    }
    (vertex_data, index_data, draws, draw_meshes)
}

/// A buffer holding `data`, zero-padded to a non-zero multiple of 4 bytes.
fn create_buffer_init(
    ctx: &GpuContext,
    label: &str,
    data: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    // Sizes must be multiples of 4 (COPY_BUFFER_ALIGNMENT) and non-zero.
    let size = (data.len() as u64).max(4).div_ceil(4) * 4;
    let buf = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut padded = data.to_vec();
    padded.resize(size as usize, 0);
    ctx.queue.write_buffer(&buf, 0, &padded);
    buf
}

/// Draws whose bounding sphere meets the view frustum, nearest first.
pub(super) fn draw_order(
    draws: &[Draw],
    view: &super::UndistortedView,
    world_from_camera: &Isometry3<f64>,
) -> Vec<usize> {
    let camera_from_world = world_from_camera.inverse();
    // Frustum side planes through the optical centre, inward normals, camera frame.
    let (w, h) = (view.width as f64, view.height as f64);
    let xs = [(-0.5 - view.cx) / view.fx, (w - 0.5 - view.cx) / view.fx];
    let ys = [(-0.5 - view.cy) / view.fy, (h - 0.5 - view.cy) / view.fy];
    let normals = [
        Vector3::new(1.0, 0.0, -xs[0]).normalize(),
        Vector3::new(-1.0, 0.0, xs[1]).normalize(),
        Vector3::new(0.0, 1.0, -ys[0]).normalize(),
        Vector3::new(0.0, -1.0, ys[1]).normalize(),
    ];
    let eye = world_from_camera.translation.vector;
    let mut keyed: Vec<(f64, usize)> = draws
        .iter()
        .enumerate()
        .filter_map(|(i, d)| {
            let c = camera_from_world * nalgebra::Point3::from(d.centre);
            let visible = normals.iter().all(|n| n.dot(&c.coords) >= -d.radius) && c.z >= -d.radius;
            // Distance from the eye to the box (walls are thin boxes: their real distance).
            let gap = (d.lo - eye).sup(&Vector3::zeros()).sup(&(eye - d.hi));
            visible.then(|| (gap.norm(), i))
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    keyed.into_iter().map(|(_, i)| i).collect()
}
