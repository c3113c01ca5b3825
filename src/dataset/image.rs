//! Image decoding for the dataset reader: PNG, 8- or 16-bit, gray, gray with
//! alpha, RGB or RGBA (16-bit keeps its high byte; colour is converted with
//! the ITU-R BT.601 luma weights, as OpenCV's `cvtColor` does).

use std::io::BufReader;
use std::path::Path;

use frontend::GrayImage;

use super::error::{DatasetError, Result};

/// Decodes `path` into an 8-bit gray image.
pub fn read_gray(path: &Path) -> Result<GrayImage> {
    let bad = |what: String| DatasetError::Image {
        path: path.to_path_buf(),
        what,
    };
    let file = std::fs::File::open(path).map_err(DatasetError::io(path))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| bad(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("image too large".into()))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(e.to_string()))?;
    let bytes_per_sample = match info.bit_depth {
        png::BitDepth::Sixteen => 2,
        _ => 1,
    };
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err(bad("indexed colour after expansion".into())),
    };
    let (w, h) = (info.width as usize, info.height as usize);
    let mut data = Vec::with_capacity(w * h);
    for row in buf[..info.line_size * h].chunks(info.line_size) {
        for px in row[..w * channels * bytes_per_sample].chunks(channels * bytes_per_sample) {
            // The high byte of each sample (big-endian in PNG).
            let s = |c: usize| px[c * bytes_per_sample] as f64;
            let v = if channels >= 3 {
                (0.299 * s(0) + 0.587 * s(1) + 0.114 * s(2)).round() as u8
            } else {
                px[0]
            };
            data.push(v);
        }
    }
    Ok(GrayImage {
        width: info.width,
        height: info.height,
        data,
    })
}
