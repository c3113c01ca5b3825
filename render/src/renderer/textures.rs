//! The scene's textures: one per distinct (spec, size), generated on the CPU in parallel,
//! uploaded with their mip chains, and bound with the one trilinear sampler.

use crate::error::RenderError;
use crate::gpu::GpuContext;
use crate::mesh::Scene;
use crate::texture::{self, TextureSpec, TextureStyles, texture_dim_for_extent};

use super::pipeline::GRAY_FORMAT;
use super::scene::validate_mesh;

/// A texture to generate: its spec, width and height in texels. Meshes with equal keys
/// share one texture.
pub(super) type TextureKey = (TextureSpec, u32, u32);

/// The distinct texture keys of a scene in first-use order, and the index of each mesh's
/// key. Validates every mesh on the way (the first malformed one is the error).
pub(super) fn texture_keys(
    scene: &Scene,
    styles: &TextureStyles<'_>,
) -> Result<(Vec<TextureKey>, Vec<usize>), RenderError> {
    let mut keys: Vec<TextureKey> = Vec::new();
    let mut mesh_key = Vec::with_capacity(scene.meshes.len());
    for (i, m) in scene.meshes.iter().enumerate() {
        validate_mesh(i, m)?;
        let style = styles.for_spec(&m.texture);
        let (w, h) = match m.texture {
            TextureSpec::Solid { .. } => (1, 1),
            TextureSpec::Procedural { .. } => (
                texture_dim_for_extent(m.texture_extent_m[0], style),
                texture_dim_for_extent(m.texture_extent_m[1], style),
            ),
        };
        let key = (m.texture, w, h);
        let k = keys.iter().position(|x| *x == key).unwrap_or_else(|| {
            keys.push(key);
            keys.len() - 1
        });
        mesh_key.push(k);
    }
    Ok((keys, mesh_key))
}

/// Generate all textures, in parallel over the available cores (each one deterministic).
pub(super) fn generate_textures(
    keys: &[TextureKey],
    styles: &TextureStyles<'_>,
) -> Vec<texture::MipChain> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(keys.len().max(1));
    let mut out: Vec<Option<texture::MipChain>> = vec![None; keys.len()];
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(&mut out);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= keys.len() {
                        break;
                    }
                    let (spec, w, h) = keys[i];
                    let chain = texture::build_texture(&spec, w, h, styles.for_spec(&spec));
                    results.lock().expect("texture worker panicked")[i] = Some(chain);
                }
            });
        }
    });
    out.into_iter()
        .map(|c| c.expect("every texture generated"))
        .collect()
}

/// Upload every texture and bind it with the shared sampler (repeat, trilinear, no
/// anisotropy): one material bind group per texture, in `chains` order.
pub(super) fn material_bind_groups(
    ctx: &GpuContext,
    chains: &[texture::MipChain],
    material_layout: &wgpu::BindGroupLayout,
) -> Vec<wgpu::BindGroup> {
    let device = &ctx.device;
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("albedo"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: wgpu::MipmapFilterMode::Linear,
        anisotropy_clamp: 1,
        ..Default::default()
    });
    chains
        .iter()
        .map(|chain| {
            let view = upload_texture(ctx, chain);
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("material"),
                layout: material_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Sampler(&sampler),
                    },
                ],
            })
        })
        .collect()
}

/// One texture with all its mip levels on the device.
fn upload_texture(ctx: &GpuContext, chain: &texture::MipChain) -> wgpu::TextureView {
    let tex = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("albedo"),
        size: wgpu::Extent3d {
            width: chain.width,
            height: chain.height,
            depth_or_array_layers: 1,
        },
        mip_level_count: chain.levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: GRAY_FORMAT,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (level, data) in chain.levels.iter().enumerate() {
        let w = (chain.width >> level).max(1);
        let h = (chain.height >> level).max(1);
        ctx.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &tex,
                mip_level: level as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            data,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w),
                rows_per_image: Some(h),
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
    }
    tex.create_view(&Default::default())
}
