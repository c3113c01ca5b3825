//! The `[rendering]` effects reach the rendered camera's images: motion blur over the
//! exposure lowers the image's sharpness on a moving camera (and not at an exposure of
//! 0), auto exposure brings a too-dark start to its target mean with the lag of its time
//! constant, plain, low-contrast surfaces cut the FAST corners, and a group's own texture
//! (`[[rendering.groups]]`) reaches that group's surfaces only. Fails (does not skip)
//! without a GPU adapter (lavapipe on CI).

mod common;

use testbed::rendered::{RenderedOptions, RenderedSource};
use testbed::runner;
use testbed::scenario::Scenario;

/// The delivered camera-0 images of the first `seconds` of run 0.
fn frames(sc: &Scenario, seconds: f64) -> Vec<render::GrayImage> {
    let data = runner::simulate(sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(seconds),
        ..RenderedOptions::for_scenario(sc)
    };
    RenderedSource::start(&data, &options)
        .unwrap()
        .map(|f| f.unwrap().frame.images.swap_remove(0))
        .collect()
}

/// Mean absolute horizontal plus vertical gray-level difference (sharpness).
fn sharpness(img: &render::GrayImage) -> f64 {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut sum = 0.0;
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            let p = img.data[y * w + x] as f64;
            sum += (img.data[y * w + x + 1] as f64 - p).abs()
                + (img.data[(y + 1) * w + x] as f64 - p).abs();
        }
    }
    sum / ((w - 1) * (h - 1)) as f64
}

fn mean(img: &render::GrayImage) -> f64 {
    img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len() as f64
}

fn quiet_quick_loop() -> Scenario {
    let mut sc = common::scenario("quick_loop");
    sc.trajectory.laps = 1;
    // Noise off, so only the effect under test changes the images.
    sc.rendering.sensor.full_well_e = 0.0;
    sc.rendering.sensor.read_noise_dn = 0.0;
    sc
}

#[test]
fn motion_blur_softens_a_moving_camera() {
    let sharp_sc = quiet_quick_loop();
    let mut blur_sc = sharp_sc.clone();
    blur_sc.rendering.sensor.exposure_s = 0.015;
    let (a, b) = (frames(&sharp_sc, 0.3), frames(&blur_sc, 0.3));
    assert_eq!(a.len(), b.len());
    let ratio: f64 = a
        .iter()
        .zip(&b)
        .map(|(x, y)| sharpness(y) / sharpness(x))
        .sum::<f64>()
        / a.len() as f64;
    assert!(ratio < 0.9, "blurred / sharp sharpness {ratio:.3}");
    // Same brightness: the blur averages, it does not darken.
    let dm = (mean(&a[2]) - mean(&b[2])).abs();
    assert!(dm < 2.0, "mean moved by {dm}");
}

#[test]
fn auto_exposure_reaches_its_target_with_its_lag() {
    let mut sc = quiet_quick_loop();
    let s = &mut sc.rendering.sensor;
    s.full_scale_exposure_s = 0.02;
    s.exposure_s = 0.002;
    s.auto_exposure.enabled = true;
    s.auto_exposure.time_constant_s = 0.1;
    s.auto_exposure.target_mean_dn = 110.0;
    let imgs = frames(&sc, 1.5);
    let means: Vec<f64> = imgs.iter().map(mean).collect();
    assert!(means[0] < 40.0, "first frame mean {}", means[0]);
    // After one time constant (2 frames at 20 Hz) it is not there yet; after 1 s it is.
    assert!(means[2] < 95.0, "third frame mean {} (no lag?)", means[2]);
    let last = means[means.len() - 5..].iter().sum::<f64>() / 5.0;
    assert!(
        (last - 110.0).abs() < 15.0,
        "settled mean {last}, means {means:?}"
    );
}

#[test]
fn plain_low_contrast_surfaces_cut_the_corners() {
    let base = quiet_quick_loop();
    let mut hard = base.clone();
    hard.rendering.texture.plain_share = 0.5;
    hard.rendering.texture.contrast = 0.5;
    let corners = |sc: &Scenario| {
        frames(sc, 0.2)
            .iter()
            .map(|i| render::analysis::fast9(i, 20).len())
            .sum::<usize>()
    };
    let (a, b) = (corners(&base), corners(&hard));
    assert!((b as f64) < 0.6 * a as f64, "FAST corners {b} against {a}");
}

#[test]
fn a_groups_texture_reaches_its_surfaces_only() {
    let mut base = common::scenario("lookalike_rooms");
    base.rendering.sensor.full_well_e = 0.0;
    base.rendering.sensor.read_noise_dn = 0.0;
    let data = runner::simulate(&base, 0).unwrap();
    let mut groups: Vec<u32> = data
        .sim
        .world()
        .objects
        .iter()
        .filter_map(|o| o.appearance_group)
        .collect();
    groups.sort_unstable();
    groups.dedup();
    assert!(!groups.is_empty(), "lookalike_rooms has appearance groups");
    let plain = render::TextureStyle {
        plain_share: 1.0,
        ..render::TextureStyle::default()
    };
    let with = |ids: &[u32]| {
        let mut sc = base.clone();
        sc.rendering.groups = ids
            .iter()
            .map(|&g| testbed::scenario::GroupTexture {
                appearance_group: g,
                texture: plain,
            })
            .collect();
        frames(&sc, 0.5)
    };
    let (a, b) = (frames(&base, 0.5), with(&groups));
    let corners = |v: &[render::GrayImage]| {
        v.iter()
            .map(|i| render::analysis::fast9(i, 20).len())
            .sum::<usize>()
    };
    assert!(
        corners(&b) < corners(&a),
        "plain groups: {} corners against {}",
        corners(&b),
        corners(&a)
    );
    // A group no surface belongs to changes nothing.
    let absent = groups.iter().max().unwrap() + 1000;
    assert_eq!(
        with(&[absent]).iter().map(|i| &i.data).collect::<Vec<_>>(),
        a.iter().map(|i| &i.data).collect::<Vec<_>>()
    );
}
