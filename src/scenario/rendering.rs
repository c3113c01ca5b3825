//! `[rendering]`: how hard the rendered camera's images are. The world's texture
//! (`[rendering.texture]`, [`render::TextureStyle`]: texel density, dead-leaves scale and
//! contrast, the share of plain surfaces, the spread of the lighting) and the image
//! sensor (`[rendering.sensor]`, [`render::SensorModel`]: exposure time and motion blur,
//! auto exposure with its lag, shot and read noise at the gain, vignetting, defocus).
//!
//! Only the rendered camera (`--camera rendered`, `audit-frontend`, `render`, the
//! rendered exports) reads it; the feature-level camera does not. At its default the
//! images are today's bit for bit (`tests/rendered_defaults.rs`), and a scenario
//! without the section keeps its identity (the section is not written when default).

use serde::{Deserialize, Serialize};

/// The `[rendering]` section.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderingConfig {
    /// The procedural texture of every surface.
    pub texture: render::TextureStyle,
    /// The image sensor.
    pub sensor: render::SensorModel,
}

impl RenderingConfig {
    /// Everything at its default (today's images): the section is not written.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The first out-of-range field, as `(dotted field, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if let Some((field, message)) = self.texture.invalid_field() {
            return Err((format!("rendering.texture.{field}"), message));
        }
        if let Some((field, message)) = self.sensor.invalid_field() {
            return Err((format!("rendering.sensor.{field}"), message));
        }
        Ok(())
    }
}
