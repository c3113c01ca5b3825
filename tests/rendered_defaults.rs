//! Image difficulty is off by default: with `[rendering]` absent, or written
//! out with every field at its default, the rendered camera's images are the
//! ones it rendered before the setting existed, bit for bit. The golden
//! hashes were taken from `main` at d28e595 (before `[rendering]`): the first
//! 0.5 s of `quick_loop` (mono) and of `vicon_loops` (stereo), as
//! `RenderedSource` delivers them (texture, distortion remap, shot and read
//! noise of the run's seed). Fails (does not skip) without a GPU adapter
//! (lavapipe on CI).

mod common;

use testbed::rendered::{RenderedOptions, RenderedSource};
use testbed::runner;
use testbed::scenario::Scenario;

/// FNV-1a over every image of every frame, in order.
fn image_hash(sc: &Scenario, seed: u64) -> (usize, u64) {
    let data = runner::simulate(sc, seed).unwrap();
    let options = RenderedOptions {
        duration_s: Some(0.5),
        ..RenderedOptions::for_scenario(sc)
    };
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut frames = 0;
    for f in RenderedSource::start(&data, &options).unwrap() {
        let f = f.unwrap();
        frames += 1;
        for img in &f.frame.images {
            for &b in &img.data {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    (frames, h)
}

#[test]
fn default_rendering_reproduces_the_images_bit_for_bit() {
    let mut quick = common::scenario("quick_loop");
    quick.trajectory.laps = 1;
    let vicon = common::scenario("vicon_loops");
    let got = [image_hash(&quick, 0), image_hash(&vicon, 3)];
    println!("{got:?}");
    assert_eq!(got, GOLDEN);
}

const GOLDEN: [(usize, u64); 2] = [
    (11, 5_676_863_715_406_111_226),
    (11, 14_059_834_148_114_696_740),
];

/// `[rendering]` written out with every field at its default is the default: the same
/// images (the options are equal) and the same experiment identity as without it.
#[test]
fn explicit_default_section_is_the_default() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/vicon_loops.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let with = format!(
        "{text}\n[rendering.texture]\ntexels_per_metre = 128.0\nmax_dim = 4096\nmin_radius_m = 0.02\n\
         max_radius_m = 0.5\ncoverage = 2.5\nillumination_amplitude = 0.3\ngrain_amplitude = 0.04\n\
         contrast = 1.0\nplain_share = 0.0\nlight_spread_stops = 0.0\n\n[rendering.sensor]\n\
         full_well_e = 10000.0\nread_noise_dn = 1.0\nvignetting = 0.0\ndefocus_sigma_px = 0.0\n\
         exposure_s = 0.0\nfull_scale_exposure_s = 0.0\nmotion_blur_subframes = 16\n\n\
         [rendering.sensor.auto_exposure]\nenabled = false\ntarget_mean_dn = 110.0\n\
         time_constant_s = 0.25\nmax_exposure_s = 0.015\nmax_gain = 4.0\n"
    );
    let a = Scenario::from_toml_str(&text, "vicon_loops.toml").unwrap();
    let b = Scenario::from_toml_str(&with, "vicon_loops+rendering.toml").unwrap();
    assert!(b.rendering.is_default());
    let (oa, ob) = (
        RenderedOptions::for_scenario(&a),
        RenderedOptions::for_scenario(&b),
    );
    assert_eq!(oa.render, ob.render);
    assert_eq!(oa.sensor, ob.sensor);
    assert_eq!(oa.render, RenderedOptions::default().render);
    assert_eq!(a.to_toml_string(), b.to_toml_string());
    assert!(!a.to_toml_string().contains("[rendering"));
}
