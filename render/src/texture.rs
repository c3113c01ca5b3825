//! Procedural grayscale textures, generated on the CPU, deterministic per seed.
//!
//! The base pattern is a *dead-leaves* image: random opaque shapes (ellipses, rotated
//! rectangles, triangles and strokes) of uniform random gray, painted one over another,
//! with sizes drawn from the scale-invariant density `n(r) ∝ r⁻³` between
//! [`TextureStyle::min_radius_m`] and [`TextureStyle::max_radius_m`]. Dead leaves are the
//! classic model of natural-image statistics: non-periodic, scale-invariant (corners appear
//! at every viewing distance), full of T- and L-junctions that FAST and Harris respond to,
//! and different for every seed, so every place looks distinct.
//!
//! On top: a multi-octave value-noise "illumination" modulation (low frequency) and a
//! per-texel grain (small amplitude, under typical FAST thresholds, but enough gradient for
//! KLT inside otherwise flat shapes). Shape edges are anti-aliased from a signed distance.
//!
//! Texture sizes are powers of two and everything (noise lattice, shapes) wraps around, so
//! the texture is seamless when a surface is larger than the texture (capped at
//! [`TextureStyle::max_dim`] texels); only then does it repeat, with a period of
//! `max_dim / texels_per_metre` metres.
//!
//! Same `(seed, width, height, style)` → identical bytes (all draws come from one
//! `ChaCha8Rng` seeded from the seed and integer hashes; no floating-point reductions that
//! depend on threading).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seeded::mix64;
use serde::{Deserialize, Serialize};

/// What an object's surface looks like.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TextureSpec {
    /// Seeded procedural dead-leaves texture.
    Procedural {
        /// Seed; objects with the same seed and size look the same.
        seed: u64,
    },
    /// Uniform gray albedo in `[0, 1]` (markers and calibration walls in tests).
    Solid {
        /// Albedo.
        gray: f32,
    },
}

/// Parameters of the procedural textures (shared by all objects of a scene).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextureStyle {
    /// Texel density on every surface, texels per metre. 128 → 7.8 mm texels: a 752x480
    /// camera with fx ≈ 460 px sees one texel per pixel at 3.6 m (closer surfaces are
    /// magnified; shape edges stay sharp at the shape scale).
    pub texels_per_metre: f64,
    /// Largest texture side, texels (power of two). Larger surfaces repeat the texture.
    pub max_dim: u32,
    /// Smallest shape radius, metres.
    pub min_radius_m: f64,
    /// Largest shape radius, metres.
    pub max_radius_m: f64,
    /// Mean number of shapes covering a point (dead-leaves depth); ≥ 3 leaves little
    /// background showing.
    pub coverage: f64,
    /// Peak-to-peak amplitude of the low-frequency illumination modulation (fraction).
    pub illumination_amplitude: f32,
    /// Peak-to-peak amplitude of the per-texel grain (fraction of full scale).
    pub grain_amplitude: f32,
    /// Contrast of the dead-leaves pattern: each leaf's gray `g` becomes
    /// `0.5 + contrast · (g − 0.5)` (1 = today's full 0.03–0.97 spread, 0 = uniform).
    pub contrast: f32,
    /// Share of the surfaces that are plain (painted walls, bare floors): one
    /// uniform gray with only the grain and the illumination modulation on it.
    /// Drawn per texture seed, so an appearance group is plain or patterned as a whole.
    pub plain_share: f64,
    /// Spread of the surfaces' lighting in stops (factors of two): each surface's
    /// albedo is scaled by `2^(−u · light_spread_stops)`, `u` uniform in `[0, 1)` per
    /// texture seed (lit areas against dim corners; 0 = every surface equally lit).
    pub light_spread_stops: f32,
}

impl Default for TextureStyle {
    fn default() -> Self {
        Self {
            texels_per_metre: 128.0,
            max_dim: 4096,
            min_radius_m: 0.02,
            max_radius_m: 0.5,
            coverage: 2.5,
            illumination_amplitude: 0.3,
            grain_amplitude: 0.04,
            contrast: 1.0,
            plain_share: 0.0,
            light_spread_stops: 0.0,
        }
    }
}

/// The first `(field, value, in range)` of `checks` whose value is not finite or not in
/// range, as `(field, message)` (the settings' `invalid_field` checks).
pub(crate) fn first_out_of_range(
    checks: &[(&'static str, f64, bool)],
) -> Option<(&'static str, String)> {
    checks
        .iter()
        .find(|(_, v, ok)| !v.is_finite() || !ok)
        .map(|(field, v, _)| (*field, format!("{v} is out of range")))
}

/// Salt of the per-seed draw that decides whether a surface is plain.
const PLAIN_SALT: u64 = 0x706c_6169_6e00;
/// Salt of the per-seed draw of a surface's lighting.
const LIGHT_SALT: u64 = 0x6c69_6768_7400;

impl TextureStyle {
    /// A field that is out of range, as `(field, message)` (field names as in the
    /// scenario's `[rendering.texture]`).
    pub fn invalid_field(&self) -> Option<(&'static str, String)> {
        let checks: [(&'static str, f64, bool); 9] = [
            (
                "texels_per_metre",
                self.texels_per_metre,
                self.texels_per_metre >= 1.0 && self.texels_per_metre <= 4096.0,
            ),
            ("min_radius_m", self.min_radius_m, self.min_radius_m > 0.0),
            (
                "max_radius_m",
                self.max_radius_m,
                self.max_radius_m >= self.min_radius_m,
            ),
            (
                "coverage",
                self.coverage,
                (0.0..=20.0).contains(&self.coverage),
            ),
            (
                "illumination_amplitude",
                self.illumination_amplitude as f64,
                (0.0..=1.0).contains(&self.illumination_amplitude),
            ),
            (
                "grain_amplitude",
                self.grain_amplitude as f64,
                (0.0..=1.0).contains(&self.grain_amplitude),
            ),
            (
                "contrast",
                self.contrast as f64,
                (0.0..=1.0).contains(&self.contrast),
            ),
            (
                "plain_share",
                self.plain_share,
                (0.0..=1.0).contains(&self.plain_share),
            ),
            (
                "light_spread_stops",
                self.light_spread_stops as f64,
                (0.0..=8.0).contains(&self.light_spread_stops),
            ),
        ];
        if let Some(bad) = first_out_of_range(&checks) {
            return Some(bad);
        }
        if !self.max_dim.is_power_of_two() || !(8..=8192).contains(&self.max_dim) {
            return Some((
                "max_dim",
                format!("{} is not a power of two in [8, 8192]", self.max_dim),
            ));
        }
        None
    }

    /// Whether the surface of texture `seed` is plain ([`TextureStyle::plain_share`]).
    pub fn is_plain(&self, seed: u64) -> bool {
        self.plain_share > 0.0 && (hash_unit(seed ^ PLAIN_SALT, 0, 0) as f64) < self.plain_share
    }

    /// The lighting factor of the surface of texture `seed`
    /// ([`TextureStyle::light_spread_stops`]); exactly 1 at a spread of 0.
    pub fn light_factor(&self, seed: u64) -> f32 {
        if self.light_spread_stops <= 0.0 {
            return 1.0;
        }
        (-hash_unit(seed ^ LIGHT_SALT, 0, 0) * self.light_spread_stops).exp2()
    }
}

/// The texture style of every surface: `base`, unless the surface's procedural texture
/// seed is listed in `by_seed`.
#[derive(Clone, Copy, Debug)]
pub struct TextureStyles<'a> {
    /// The world's style.
    pub base: TextureStyle,
    /// Per texture seed, its own style.
    pub by_seed: &'a [(u64, TextureStyle)],
}

impl TextureStyles<'_> {
    /// The style of a texture `spec` (solid textures take the base style).
    pub fn for_spec(&self, spec: &TextureSpec) -> &TextureStyle {
        match spec {
            TextureSpec::Procedural { seed } => self
                .by_seed
                .iter()
                .find(|(s, _)| s == seed)
                .map_or(&self.base, |(_, style)| style),
            TextureSpec::Solid { .. } => &self.base,
        }
    }
}

/// A texture with its full mip chain (level 0 first), 8-bit gray.
#[derive(Clone, Debug, PartialEq)]
pub struct MipChain {
    /// Width of level 0.
    pub width: u32,
    /// Height of level 0.
    pub height: u32,
    /// Levels, each `max(1, w >> i) * max(1, h >> i)` bytes, row-major.
    pub levels: Vec<Vec<u8>>,
}

/// Texture side in texels for a surface extent in metres: the next power of two of
/// `extent · density`, clamped to `[8, max_dim]`.
pub fn texture_dim_for_extent(extent_m: f64, style: &TextureStyle) -> u32 {
    let need = (extent_m * style.texels_per_metre).ceil().max(8.0);
    let dim = (need as u64).next_power_of_two().min(style.max_dim as u64);
    dim as u32
}

fn hash_unit(seed: u64, a: u64, b: u64) -> f32 {
    let h = mix64(seed ^ mix64(a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ mix64(b)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Periodic value noise at one octave: lattice of `nx × ny` cells over a `w × h` texture.
fn value_noise(seed: u64, x: u32, y: u32, w: u32, h: u32, nx: u32, ny: u32) -> f32 {
    let fx = x as f32 * nx as f32 / w as f32;
    let fy = y as f32 * ny as f32 / h as f32;
    let (ix, iy) = (fx.floor() as u32, fy.floor() as u32);
    let (tx, ty) = (fx - ix as f32, fy - iy as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let at = |i: u32, j: u32| hash_unit(seed, (i % nx) as u64, (j % ny) as u64);
    let (a, b) = (at(ix, iy), at(ix + 1, iy));
    let (c, d) = (at(ix, iy + 1), at(ix + 1, iy + 1));
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Generate level 0 of a procedural texture (row-major, `width * height` bytes).
///
/// `width` and `height` must be powers of two.
pub fn generate_procedural(seed: u64, width: u32, height: u32, style: &TextureStyle) -> Vec<u8> {
    assert!(width.is_power_of_two() && height.is_power_of_two());
    let (w, h) = (width as usize, height as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x7465_7874_7572_6531));
    let mut img = vec![rng.random_range(0.2f32..0.8); w * h];
    if !style.is_plain(seed) {
        paint_dead_leaves(&mut rng, &mut img, w, h, style);
    }
    modulate(&img, seed, width, height, style)
}

/// Dead leaves over `img`. Radii in texels with density n(r) ∝ r^-3 on [r0, r1], enough
/// leaves that a point is covered [`TextureStyle::coverage`] times on average.
fn paint_dead_leaves(
    rng: &mut ChaCha8Rng,
    img: &mut [f32],
    w: usize,
    h: usize,
    style: &TextureStyle,
) {
    let tpm = style.texels_per_metre;
    let r0 = (style.min_radius_m * tpm).max(1.0);
    let r1 = (style.max_radius_m * tpm).max(r0 * 1.01);
    let (a0, a1) = (r0.powi(-2), r1.powi(-2));
    // E[r²] for this density = ln(r1/r0) / ((a0 - a1) / 2); shapes have area ≈ π r² · 0.8.
    let mean_area = std::f64::consts::PI * 0.8 * (r1 / r0).ln() / ((a0 - a1) / 2.0);
    let count = (style.coverage * (w * h) as f64 / mean_area).round() as usize;
    for _ in 0..count {
        let u: f64 = rng.random();
        let r = (a0 - u * (a0 - a1)).powf(-0.5) as f32;
        let cx = rng.random_range(0.0..w as f32);
        let cy = rng.random_range(0.0..h as f32);
        let mut gray = rng.random_range(0.03f32..0.97);
        if style.contrast != 1.0 {
            gray = 0.5 + style.contrast * (gray - 0.5);
        }
        let angle = rng.random_range(0.0..std::f32::consts::TAU);
        let shape = random_leaf(rng, r);
        paint(img, w, h, cx, cy, angle, r * 1.3 + 1.0, &shape, gray);
    }
}

/// One leaf of radius `r` texels: ellipse, rectangle, triangle or stroke, equally likely.
fn random_leaf(rng: &mut ChaCha8Rng, r: f32) -> Shape {
    let kind = rng.random_range(0u32..4);
    let aspect = rng.random_range(0.35f32..1.0);
    match kind {
        0 => Shape::Ellipse {
            a: r,
            b: r * aspect,
        },
        1 => Shape::Rect {
            a: r * 0.9,
            b: r * 0.9 * aspect,
        },
        2 => {
            let mut v = [[0.0f32; 2]; 3];
            let mut th = [0.0f32; 3];
            for t in &mut th {
                *t = rng.random_range(0.0..std::f32::consts::TAU);
            }
            th.sort_by(|a, b| a.total_cmp(b));
            for (vi, t) in v.iter_mut().zip(th) {
                *vi = [r * 1.2 * t.cos(), r * 1.2 * t.sin()];
            }
            Shape::Triangle { v }
        }
        _ => Shape::Stroke {
            half_len: r,
            half_width: (r * 0.12 * aspect).max(0.8),
        },
    }
}

/// Spacing of the coarse grid the illumination modulation is evaluated on, texels.
const ILLUMINATION_STEP: usize = 8;

/// Illumination modulation and grain applied to the leaves, quantized to bytes.
fn modulate(img: &[f32], seed: u64, width: u32, height: u32, style: &TextureStyle) -> Vec<u8> {
    let (w, h) = (width as usize, height as usize);
    let coarse = illumination_grid(seed, width, height, style);
    let ill = style.illumination_amplitude;
    let grain = style.grain_amplitude;
    let light = style.light_factor(seed);
    const STEP: usize = ILLUMINATION_STEP;
    let (gw, gh) = (w.div_ceil(STEP), h.div_ceil(STEP));
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        let (gy, fy) = (y / STEP, (y % STEP) as f32 / STEP as f32);
        let gy1 = (gy + 1) % gh;
        for x in 0..w {
            let (gx, fx) = (x / STEP, (x % STEP) as f32 / STEP as f32);
            let gx1 = (gx + 1) % gw;
            let top = coarse[gy * gw + gx] * (1.0 - fx) + coarse[gy * gw + gx1] * fx;
            let bottom = coarse[gy1 * gw + gx] * (1.0 - fx) + coarse[gy1 * gw + gx1] * fx;
            let n = top * (1.0 - fy) + bottom * fy;
            let g = hash_unit(seed ^ 0x6772_6169_6e00, x as u64, y as u64) - 0.5;
            let mut v = img[y * w + x] * (1.0 - ill * 0.5 + ill * n) + grain * g;
            if light != 1.0 {
                v *= light;
            }
            out[y * w + x] = (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        }
    }
    out
}

/// The illumination modulation (3 octaves of periodic value noise, periods ≥ 1/8 of the
/// texture) on a grid every [`ILLUMINATION_STEP`] texels (it is smooth: cells ≥ 4 texels ×
/// 8), row-major, `ceil(w / step) × ceil(h / step)`; [`modulate`] interpolates it
/// bilinearly, wrapping.
fn illumination_grid(seed: u64, width: u32, height: u32, style: &TextureStyle) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let tpm = style.texels_per_metre;
    let octaves: Vec<(u32, u32, f32)> = [(1u32, 0.5f32), (2, 0.3), (4, 0.2)]
        .iter()
        .map(|&(div, amp)| {
            // Lattice about one cell per 1.5 m at the base octave, at least 1 cell.
            let cell = (1.5 * tpm / div as f64).max(4.0);
            let nx = ((w as f64 / cell).round() as u32).max(1);
            let ny = ((h as f64 / cell).round() as u32).max(1);
            (nx, ny, amp)
        })
        .collect();
    const STEP: usize = ILLUMINATION_STEP;
    let (gw, gh) = (w.div_ceil(STEP), h.div_ceil(STEP));
    let mut coarse = vec![0.0f32; gw * gh];
    for gy in 0..gh {
        for gx in 0..gw {
            let (x, y) = ((gx * STEP) as u32, (gy * STEP) as u32);
            let mut n = 0.0;
            for (k, &(nx, ny, amp)) in octaves.iter().enumerate() {
                n +=
                    amp * value_noise(seed.wrapping_add(k as u64 + 1), x, y, width, height, nx, ny);
            }
            coarse[gy * gw + gx] = n;
        }
    }
    coarse
}

enum Shape {
    Ellipse { a: f32, b: f32 },
    Rect { a: f32, b: f32 },
    Triangle { v: [[f32; 2]; 3] },
    Stroke { half_len: f32, half_width: f32 },
}

impl Shape {
    /// Approximate signed distance (texels, negative inside) in the shape's local frame.
    fn sdf(&self, x: f32, y: f32) -> f32 {
        match *self {
            Shape::Ellipse { a, b } => {
                let (qx, qy) = (x / a, y / b);
                let len = (qx * qx + qy * qy).sqrt();
                let gx = qx / a;
                let gy = qy / b;
                let g = (gx * gx + gy * gy).sqrt().max(1e-6) / len.max(1e-6);
                (len - 1.0) / g
            }
            Shape::Rect { a, b } => (x.abs() - a).max(y.abs() - b),
            Shape::Triangle { v } => {
                let mut d = f32::MIN;
                for i in 0..3 {
                    let p = v[i];
                    let q = v[(i + 1) % 3];
                    let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
                    let len = (ex * ex + ey * ey).sqrt().max(1e-6);
                    // Vertices are counter-clockwise: outward normal is (ey, -ex).
                    let dist = ((x - p[0]) * ey - (y - p[1]) * ex) / len;
                    d = d.max(dist);
                }
                d
            }
            Shape::Stroke {
                half_len,
                half_width,
            } => {
                let cx = x.clamp(-half_len, half_len);
                ((x - cx).powi(2) + y * y).sqrt() - half_width
            }
        }
    }
}

/// Paint one anti-aliased shape, wrapping around the texture edges.
fn paint(
    img: &mut [f32],
    w: usize,
    h: usize,
    cx: f32,
    cy: f32,
    angle: f32,
    extent: f32,
    shape: &Shape,
    gray: f32,
) {
    let (s, c) = angle.sin_cos();
    let x0 = (cx - extent).floor() as i64;
    let x1 = (cx + extent).ceil() as i64;
    let y0 = (cy - extent).floor() as i64;
    let y1 = (cy + extent).ceil() as i64;
    for py in y0..=y1 {
        let dy = py as f32 + 0.5 - cy;
        let row = py.rem_euclid(h as i64) as usize * w;
        for px in x0..=x1 {
            let dx = px as f32 + 0.5 - cx;
            let lx = c * dx + s * dy;
            let ly = -s * dx + c * dy;
            let alpha = (0.5 - shape.sdf(lx, ly)).clamp(0.0, 1.0);
            if alpha > 0.0 {
                let i = row + px.rem_euclid(w as i64) as usize;
                img[i] += (gray - img[i]) * alpha;
            }
        }
    }
}

/// Full mip chain by 2x2 box filtering (wrapping; sides are powers of two, or 1x1).
pub fn mip_chain(base: Vec<u8>, width: u32, height: u32) -> MipChain {
    let mut levels = vec![base];
    let (mut w, mut h) = (width as usize, height as usize);
    while w > 1 || h > 1 {
        let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
        let prev = levels.last().expect("level 0 exists");
        let mut next = vec![0u8; nw * nh];
        for y in 0..nh {
            for x in 0..nw {
                let (xa, xb) = ((2 * x) % w, (2 * x + 1) % w);
                let (ya, yb) = ((2 * y) % h, (2 * y + 1) % h);
                let sum = prev[ya * w + xa] as u32
                    + prev[ya * w + xb] as u32
                    + prev[yb * w + xa] as u32
                    + prev[yb * w + xb] as u32;
                next[y * nw + x] = ((sum + 2) / 4) as u8;
            }
        }
        levels.push(next);
        (w, h) = (nw, nh);
    }
    MipChain {
        width,
        height,
        levels,
    }
}

/// Texture for a spec at a given size (solid textures are 1x1 whatever the size).
pub fn build_texture(
    spec: &TextureSpec,
    width: u32,
    height: u32,
    style: &TextureStyle,
) -> MipChain {
    match *spec {
        TextureSpec::Solid { gray } => {
            mip_chain(vec![(gray.clamp(0.0, 1.0) * 255.0 + 0.5) as u8], 1, 1)
        }
        TextureSpec::Procedural { seed } => mip_chain(
            generate_procedural(seed, width, height, style),
            width,
            height,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_bytes_different_seed_different() {
        let style = TextureStyle::default();
        let a = generate_procedural(7, 256, 128, &style);
        let b = generate_procedural(7, 256, 128, &style);
        let c = generate_procedural(8, 256, 128, &style);
        assert_eq!(a, b);
        let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
        assert!(differ > a.len() / 2);
    }

    #[test]
    fn texture_uses_the_gray_range() {
        let t = generate_procedural(1, 512, 512, &TextureStyle::default());
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
        let var = t.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / t.len() as f64;
        assert!(var.sqrt() > 40.0, "std {}", var.sqrt());
    }

    #[test]
    fn plain_share_contrast_and_lighting_do_what_they_say() {
        let base = TextureStyle::default();
        let std_of = |t: &[u8]| {
            let mean = t.iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
            let var = t.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / t.len() as f64;
            (mean, var.sqrt())
        };
        // All plain: no leaves, only grain and the smooth modulation.
        let plain = TextureStyle {
            plain_share: 1.0,
            ..base
        };
        assert!(plain.is_plain(1) && !base.is_plain(1));
        let (_, s_plain) = std_of(&generate_procedural(1, 512, 512, &plain));
        let (_, s_base) = std_of(&generate_procedural(1, 512, 512, &base));
        assert!(s_plain < s_base / 3.0, "plain {s_plain} against {s_base}");
        // A share: about that fraction of seeds is plain.
        let half = TextureStyle {
            plain_share: 0.4,
            ..base
        };
        let n = (0..2000u64).filter(|&s| half.is_plain(s)).count();
        assert!(
            (700..900).contains(&n),
            "{n} of 2000 plain at a share of 0.4"
        );
        // Contrast 0.5 halves the leaves' spread (about).
        let low = TextureStyle {
            contrast: 0.5,
            ..base
        };
        let (_, s_low) = std_of(&generate_procedural(1, 512, 512, &low));
        assert!(
            s_low < 0.65 * s_base && s_low > 0.35 * s_base,
            "{s_low} against {s_base}"
        );
        // Lighting: factors in (2^-stops, 1], and the mean scales by the factor.
        let dim = TextureStyle {
            light_spread_stops: 2.0,
            ..base
        };
        let f = dim.light_factor(1);
        assert!(f > 0.25 && f <= 1.0 && base.light_factor(1) == 1.0);
        let (m_dim, _) = std_of(&generate_procedural(1, 512, 512, &dim));
        let (m_base, _) = std_of(&generate_procedural(1, 512, 512, &base));
        assert!(
            (m_dim / m_base - f as f64).abs() < 0.02,
            "{m_dim} / {m_base} against {f}"
        );
    }

    #[test]
    fn styles_by_seed_override_the_base() {
        let plain = TextureStyle {
            plain_share: 1.0,
            ..TextureStyle::default()
        };
        let by_seed = [(7u64, plain)];
        let styles = TextureStyles {
            base: TextureStyle::default(),
            by_seed: &by_seed,
        };
        assert_eq!(
            *styles.for_spec(&TextureSpec::Procedural { seed: 7 }),
            plain
        );
        assert_eq!(
            *styles.for_spec(&TextureSpec::Procedural { seed: 8 }),
            TextureStyle::default()
        );
        assert_eq!(
            *styles.for_spec(&TextureSpec::Solid { gray: 0.5 }),
            TextureStyle::default()
        );
    }

    #[test]
    fn mip_chain_down_to_one() {
        let m = mip_chain(vec![100; 64 * 16], 64, 16);
        assert_eq!(m.levels.len(), 7);
        assert_eq!(m.levels.last().unwrap(), &vec![100]);
    }
}
