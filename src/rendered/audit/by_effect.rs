//! The audit per image effect (`audit-frontend --by-effect`): the same run audited with
//! `[rendering]` at its default (today's images), with the scenario's whole profile, and
//! with each of the profile's effects switched on alone, so a reader sees which effect
//! costs what.

use std::fmt::Write as _;

use render::{SensorModel, TextureStyle};

use super::AuditReport;
use crate::scenario::RenderingConfig;

/// The profiles audited for a scenario's `[rendering]` `hard`: `("default", default)`,
/// `("profile", hard)`, then one per effect the profile changes, alone on the default.
/// An effect the profile leaves at its default gets no row.
pub fn effect_profiles(hard: &RenderingConfig) -> Vec<(String, RenderingConfig)> {
    let base = RenderingConfig::default();
    let mut rows = vec![
        ("default".to_string(), base.clone()),
        ("profile".to_string(), hard.clone()),
    ];
    for (name, texture) in texture_effects(&hard.texture) {
        let cfg = RenderingConfig {
            texture,
            ..base.clone()
        };
        rows.push((name.to_string(), cfg));
    }
    if !hard.groups.is_empty() {
        let cfg = RenderingConfig {
            groups: hard.groups.clone(),
            ..base.clone()
        };
        rows.push(("group textures".to_string(), cfg));
    }
    for (name, sensor) in sensor_effects(&hard.sensor) {
        let cfg = RenderingConfig {
            sensor,
            ..base.clone()
        };
        rows.push((name.to_string(), cfg));
    }
    rows
}

/// The texture effects `t` changes, each alone on the default texture.
fn texture_effects(t: &TextureStyle) -> Vec<(&'static str, TextureStyle)> {
    let d = TextureStyle::default();
    let scale = TextureStyle {
        contrast: d.contrast,
        plain_share: d.plain_share,
        light_spread_stops: d.light_spread_stops,
        ..*t
    };
    let plain = TextureStyle {
        plain_share: t.plain_share,
        ..d
    };
    let contrast = TextureStyle {
        contrast: t.contrast,
        ..d
    };
    let light = TextureStyle {
        light_spread_stops: t.light_spread_stops,
        ..d
    };
    [
        ("texture scale", scale),
        ("plain surfaces", plain),
        ("contrast", contrast),
        ("lighting spread", light),
    ]
    .into_iter()
    .filter(|(_, style)| *style != d)
    .collect()
}

/// The sensor effects `s` changes, each alone on the default sensor. Motion blur alone is
/// the profile's longest exposure, fixed, at unchanged brightness; auto exposure alone
/// runs on today's evenly lit texture with the profile's brightness (so it brings its
/// blur and gain along).
fn sensor_effects(s: &SensorModel) -> Vec<(&'static str, SensorModel)> {
    let d = SensorModel::default();
    let blur_s = if s.auto_exposure.enabled {
        s.auto_exposure.max_exposure_s
    } else {
        s.exposure_s
    };
    let blur = SensorModel {
        exposure_s: blur_s,
        motion_blur_subframes: s.motion_blur_subframes,
        ..d
    };
    let ae = SensorModel {
        exposure_s: s.exposure_s,
        full_scale_exposure_s: s.full_scale_exposure_s,
        motion_blur_subframes: s.motion_blur_subframes,
        auto_exposure: s.auto_exposure,
        ..d
    };
    let noise = SensorModel {
        full_well_e: s.full_well_e,
        read_noise_dn: s.read_noise_dn,
        ..d
    };
    let vignetting = SensorModel {
        vignetting: s.vignetting,
        ..d
    };
    let defocus = SensorModel {
        defocus_sigma_px: s.defocus_sigma_px,
        ..d
    };
    let rows = [
        ("motion blur", blur, s.exposure_s > 0.0),
        (
            "auto exposure (with its blur and gain)",
            ae,
            s.auto_exposure.enabled,
        ),
        ("sensor noise", noise, noise != d),
        ("vignetting", vignetting, vignetting != d),
        ("defocus", defocus, defocus != d),
    ];
    rows.into_iter()
        .filter(|r| r.2)
        .map(|(name, model, _)| (name, model))
        .collect()
}

/// The audit figures of each profile as a Markdown table.
pub fn effect_table(rows: &[(String, AuditReport)]) -> String {
    let mut out = String::from(
        "| profile | FAST corners median | p10 | grid cells >= 5 corners | KLT error median px | p90 px | drifted obs % | drift at 20-49 frames px | track length median | frames < 50 tracks % | tracks/frame | loop precision % | recall % |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, r) in rows {
        let drift_20 = r.drift_by_age.get(3).map_or(f64::NAN, |b| b.1);
        let _ = writeln!(
            out,
            "| {name} | {:.0} | {:.0} | {:.0} % | {:.3} | {:.3} | {:.2} | {:.2} | {:.0} | {:.1} | {:.0} | {:.1} | {:.1} |",
            r.fast_corners_median,
            r.fast_corners_p10,
            100.0 * r.fast_coverage5_mean,
            r.klt_median_px,
            r.klt_p90_px,
            100.0 * r.drift_fraction,
            drift_20,
            r.tracks_rendered.median,
            100.0 * r.few_tracks_fraction,
            r.tracks_per_frame,
            100.0 * r.loop_precision(),
            100.0 * r.recall(),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_changed_effect_gets_a_row_alone() {
        let mut hard = RenderingConfig::default();
        hard.texture.plain_share = 0.5;
        hard.sensor.vignetting = 0.3;
        let rows = effect_profiles(&hard);
        let names: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(
            names,
            ["default", "profile", "plain surfaces", "vignetting"]
        );
        assert!(rows[0].1.is_default());
        assert_eq!(rows[2].1.texture.plain_share, 0.5);
        assert_eq!(rows[2].1.sensor, SensorModel::default());
        assert_eq!(rows[3].1.sensor.vignetting, 0.3);
        assert_eq!(rows[3].1.texture, TextureStyle::default());
        // Nothing changed: only the default and the (equal) profile.
        assert_eq!(effect_profiles(&RenderingConfig::default()).len(), 2);
    }
}
