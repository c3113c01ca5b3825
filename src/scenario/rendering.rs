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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderingConfig {
    /// The procedural texture of every surface.
    pub texture: render::TextureStyle,
    /// Appearance groups with their own texture (`[[rendering.groups]]`): every surface
    /// of the group (`appearance_group` of a `[[world.shapes]]` entry, or a generated
    /// look-alike group) uses it instead of `[rendering.texture]`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<GroupTexture>,
    /// The image sensor.
    pub sensor: render::SensorModel,
}

/// One `[[rendering.groups]]` entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupTexture {
    /// The appearance group.
    pub appearance_group: u32,
    /// Its texture; fields left out take [`render::TextureStyle`]'s defaults (not
    /// `[rendering.texture]`'s).
    #[serde(default)]
    pub texture: render::TextureStyle,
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
        for (i, g) in self.groups.iter().enumerate() {
            if let Some((field, message)) = g.texture.invalid_field() {
                return Err((format!("rendering.groups[{i}].texture.{field}"), message));
            }
            if self.groups[..i]
                .iter()
                .any(|h| h.appearance_group == g.appearance_group)
            {
                return Err((
                    format!("rendering.groups[{i}].appearance_group"),
                    format!("group {} is listed twice", g.appearance_group),
                ));
            }
        }
        if let Some((field, message)) = self.sensor.invalid_field() {
            return Err((format!("rendering.sensor.{field}"), message));
        }
        Ok(())
    }
}

impl RenderingConfig {
    /// The renderer's per-seed texture styles of the groups.
    pub fn texture_overrides(&self) -> Vec<(u64, render::TextureStyle)> {
        self.groups
            .iter()
            .map(|g| {
                (
                    render::sim_world::appearance_group_seed(g.appearance_group),
                    g.texture,
                )
            })
            .collect()
    }
}
