//! Image types and atomic PNG writing.

use std::io::Write;
use std::path::Path;

use crate::error::RenderError;

/// 8-bit grayscale image, row-major, no padding.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` intensities.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// Intensity at `(u, v)` (column, row).
    pub fn get(&self, u: u32, v: u32) -> u8 {
        self.data[(v * self.width + u) as usize]
    }
}

/// Metric depth image: `z` along the optical axis in metres; `+inf` where nothing is hit,
/// NaN where the pixel's ray is undefined (outside the distortion model's valid region).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` depths, metres.
    pub data: Vec<f32>,
}

impl DepthImage {
    /// Depth at `(u, v)` (column, row), metres.
    pub fn get(&self, u: u32, v: u32) -> f32 {
        self.data[(v * self.width + u) as usize]
    }
}

/// Write `bytes` produced by `encode` to `path` atomically: a temporary file in the same
/// directory, flushed and renamed over the target.
fn write_atomic(
    path: &Path,
    encode: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> Result<(), png::EncodingError>,
) -> Result<(), RenderError> {
    let io = |source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file_name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
    let file = std::fs::File::create(&tmp).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    let result = encode(&mut w).map_err(|source| RenderError::Png {
        path: path.to_path_buf(),
        source,
    });
    let result = result.and_then(|()| {
        w.flush().map_err(io)?;
        w.get_ref().sync_all().map_err(io)
    });
    drop(w);
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(io)
}

fn encode_png(
    w: &mut std::io::BufWriter<std::fs::File>,
    width: u32,
    height: u32,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), png::EncodingError> {
    let mut enc = png::Encoder::new(w, width, height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc.write_header()?;
    writer.write_image_data(data)?;
    writer.finish()
}

/// Write an 8-bit gray PNG atomically.
pub fn write_gray_png(path: &Path, image: &GrayImage) -> Result<(), RenderError> {
    write_atomic(path, |w| {
        encode_png(
            w,
            image.width,
            image.height,
            png::BitDepth::Eight,
            &image.data,
        )
    })
}

/// Write depth as a 16-bit PNG in millimetres (TUM/EuRoC convention), atomically.
/// 0 = no hit or invalid; depths beyond 65.535 m saturate at 65535.
pub fn write_depth_png_mm(path: &Path, depth: &DepthImage) -> Result<(), RenderError> {
    let mut bytes = Vec::with_capacity(depth.data.len() * 2);
    for &z in &depth.data {
        let mm = if z.is_finite() && z > 0.0 {
            (z as f64 * 1000.0).round().min(65535.0) as u16
        } else {
            0
        };
        bytes.extend_from_slice(&mm.to_be_bytes());
    }
    write_atomic(path, |w| {
        encode_png(w, depth.width, depth.height, png::BitDepth::Sixteen, &bytes)
    })
}
