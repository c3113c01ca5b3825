//! Feature camera: exact projection, occlusion, distortion inverse,
//! analytic occlusion tests vs parry.

mod common;

use nalgebra::{Isometry3, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::config::{CameraConfig, DistortionConfig, DistortionModel, LayoutKind, OrientationRule};
use sim::{ShapeConfig, ShapeKind, SimConfig, Simulation};

/// Independent re-implementation of the projection (OpenCV radtan / fisheye).
fn reference_projection(cfg: &CameraConfig, p_c: &Vector3<f64>) -> Vector2<f64> {
    let (x, y) = (p_c.x / p_c.z, p_c.y / p_c.z);
    let k = &cfg.distortion.coefficients;
    let (xd, yd) = match cfg.distortion.model {
        DistortionModel::None => (x, y),
        DistortionModel::Radtan => {
            let r2 = x * x + y * y;
            let f = 1.0 + k[0] * r2 + k[1] * r2 * r2;
            (
                x * f + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
                y * f + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y,
            )
        }
        DistortionModel::Equidistant => {
            let r = (x * x + y * y).sqrt();
            let th = r.atan();
            let thd = th
                * (1.0
                    + k[0] * th.powi(2)
                    + k[1] * th.powi(4)
                    + k[2] * th.powi(6)
                    + k[3] * th.powi(8));
            let s = if r > 1e-12 { thd / r } else { 1.0 };
            (x * s, y * s)
        }
    };
    let i = cfg.intrinsics;
    Vector2::new(i[0] * xd + i[2], i[1] * yd + i[3])
}

fn check_reprojection(cfg: &SimConfig) -> (usize, f64) {
    let sim = Simulation::new(cfg).unwrap();
    let frames = sim.camera_frames();
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for f in frames.iter().step_by(7) {
        let c = &cfg.cameras[f.camera];
        let t_true = f.t_ns - c.time_offset_ns();
        let s = sim.truth_at(t_true);
        let world_from_cam = Isometry3::from_parts(s.p_imu_in_world.into(), s.rot_world_from_imu)
            * c.imu_from_cam_isometry();
        for m in &f.features {
            let l = sim.landmarks()[m.landmark_id as usize];
            assert_eq!(l.id, m.landmark_id);
            let p_c = world_from_cam
                .inverse_transform_point(&l.p_in_world.into())
                .coords;
            assert!(p_c.z > 0.0);
            let uv = reference_projection(c, &p_c);
            worst = worst.max((uv - m.uv).norm());
            n += 1;
        }
    }
    (n, worst)
}

#[test]
fn noiseless_features_reproject_exactly_radtan_stereo() {
    let mut cfg = common::scenario("vicon_loops");
    cfg.trajectory.laps = 2;
    for c in &mut cfg.cameras {
        c.pixel_noise_px = 0.0;
        c.time_offset_s = 0.0025; // exercises the timestamp convention
    }
    let (n, worst) = check_reprojection(&cfg);
    println!("radtan stereo: {n} features, max reprojection error {worst:.2e} px");
    assert!(n > 1000);
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn noiseless_features_reproject_exactly_fisheye() {
    let mut cfg = common::scenario("spencer_multifloor");
    cfg.trajectory.laps = 1;
    cfg.cameras[0].pixel_noise_px = 0.0;
    let (n, worst) = check_reprojection(&cfg);
    println!("equidistant: {n} features, max reprojection error {worst:.2e} px");
    assert!(n > 1000);
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn pixel_noise_has_the_configured_sigma() {
    let mut cfg = common::scenario("quick_loop");
    cfg.cameras[0].pixel_noise_px = 0.0;
    let clean = Simulation::new(&cfg).unwrap().camera_frames();
    cfg.cameras[0].pixel_noise_px = 1.5;
    let noisy = Simulation::new(&cfg).unwrap().camera_frames();
    let (mut s2, mut n) = (0.0, 0usize);
    for (a, b) in clean.iter().zip(&noisy) {
        assert_eq!(a.features.len(), b.features.len());
        for (x, y) in a.features.iter().zip(&b.features) {
            assert_eq!(x.landmark_id, y.landmark_id);
            s2 += (x.uv - y.uv).norm_squared();
            n += 2;
        }
    }
    let sigma = (s2 / n as f64).sqrt();
    println!("pixel noise std {sigma:.4} px over {n} values (configured 1.5)");
    assert!((sigma / 1.5 - 1.0).abs() < 0.02);
}

/// A box between the rig and a textured wall: no reported feature is
/// behind it (checked with parry-only ray casts), while wall landmarks
/// behind the box do exist in the field of view.
#[test]
fn no_landmark_is_reported_behind_an_occluder() {
    let mut cfg = SimConfig::default();
    cfg.world.layout = LayoutKind::Shapes;
    cfg.world.landmark_count = 3000;
    let wall = ShapeConfig {
        kind: ShapeKind::Cuboid,
        position_m: [8.0, 0.0, 2.0],
        half_extents_m: [0.2, 6.0, 2.0],
        ..ShapeConfig::default()
    };
    let occluder = ShapeConfig {
        kind: ShapeKind::Cuboid,
        position_m: [4.0, 0.0, 1.2],
        half_extents_m: [0.4, 0.8, 0.8],
        ..ShapeConfig::default()
    };
    cfg.world.shapes = vec![
        ShapeConfig {
            kind: ShapeKind::Ground,
            half_extent_m: 12.0,
            ..ShapeConfig::default()
        },
        wall,
        occluder,
    ];
    cfg.trajectory.waypoints = vec![
        [0.0, -1.5, 1.2],
        [0.5, 0.0, 1.4],
        [0.0, 1.5, 1.2],
        [-0.5, 0.0, 1.0],
    ];
    cfg.trajectory.orientation = OrientationRule::LookAt;
    cfg.trajectory.look_at_m = [8.0, 0.0, 1.2];
    cfg.trajectory.laps = 2;
    cfg.cameras[0].max_features = 400;
    cfg.cameras[0].pixel_noise_px = 0.0;
    let sim = Simulation::new(&cfg).unwrap();
    let frames = sim.camera_frames();
    let world = sim.world();
    let model = &sim.cameras()[0];
    let mut reported = 0;
    let mut hidden_in_view = 0;
    let mut on_occluder = 0;
    for f in frames.iter().step_by(3) {
        let s = sim.truth_at(f.t_ns);
        let w_c = Isometry3::from_parts(s.p_imu_in_world.into(), s.rot_world_from_imu)
            * model.imu_from_cam;
        let c = w_c.translation.vector;
        for m in &f.features {
            let l = sim.landmarks()[m.landmark_id as usize];
            assert!(
                world.segment_is_clear_parry(&c, &l.p_in_world, 1e-3),
                "landmark {} reported behind an occluder",
                l.id
            );
            reported += 1;
            if sim.landmark_surfaces()[l.id as usize].object == 2 {
                on_occluder += 1;
            }
        }
        let ids: std::collections::HashSet<u64> =
            f.features.iter().map(|m| m.landmark_id).collect();
        for l in sim.landmarks() {
            let p_c = w_c.inverse_transform_point(&l.p_in_world.into()).coords;
            if model.project(&p_c).is_some()
                && !world.segment_is_clear_parry(&c, &l.p_in_world, 1e-3)
            {
                hidden_in_view += 1;
                assert!(!ids.contains(&l.id));
            }
        }
    }
    println!(
        "occlusion scene: {reported} reported, {on_occluder} on the box, {hidden_in_view} hidden-but-in-view rejected"
    );
    assert!(reported > 1000 && on_occluder > 100 && hidden_in_view > 1000);
}

/// The analytic segment tests (cuboid, cylinder, ball) agree with parry.
#[test]
fn fast_occlusion_tests_agree_with_parry() {
    let cfg = common::scenario("quick_loop");
    let sim = Simulation::new(&cfg).unwrap();
    let w = sim.world();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (lo, hi) = w.bounds();
    let (mut blocked, mut disagree) = (0, 0);
    for _ in 0..20000 {
        let r = |rng: &mut ChaCha8Rng| {
            Vector3::new(
                rng.random_range(lo.x..hi.x),
                rng.random_range(lo.y..hi.y),
                rng.random_range(0.0..3.0),
            )
        };
        let (a, b) = (r(&mut rng), r(&mut rng));
        let fast = w.segment_is_clear(&a, &b, 1e-3);
        let reference = w.segment_is_clear_parry(&a, &b, 1e-3);
        if fast != reference {
            disagree += 1;
        }
        if !reference {
            blocked += 1;
        }
    }
    println!("20000 random segments: {blocked} blocked, {disagree} disagreements");
    assert!(blocked > 1000);
    assert_eq!(disagree, 0);
}

#[test]
fn unprojection_inverts_projection() {
    for cfg in [
        CameraConfig::default(),
        CameraConfig {
            width: 640,
            height: 480,
            intrinsics: [255.0, 255.0, 320.0, 240.0],
            distortion: DistortionConfig {
                model: DistortionModel::Equidistant,
                coefficients: vec![-0.0045, 0.0125, -0.0085, 0.0015],
            },
            ..CameraConfig::default()
        },
    ] {
        let cam = sim::CameraModel::new(&cfg, "cameras[0]").unwrap();
        for u in (0..cfg.width).step_by(37) {
            for v in (0..cfg.height).step_by(29) {
                let uv = Vector2::new(u as f64, v as f64);
                // Fisheye corners see beyond the 85 degree limit: skip them.
                let r_px = (uv - Vector2::new(cfg.intrinsics[2], cfg.intrinsics[3])).norm();
                if cfg.distortion.model == DistortionModel::Equidistant
                    && r_px > 1.4 * cfg.intrinsics[0]
                {
                    continue;
                }
                let m = cam
                    .unproject_normalized(&uv)
                    .expect("inside the valid radius");
                assert!(m.norm() <= cam.max_normalized_radius());
                let back = cam.pixel_of_normalized(&m);
                assert!((back - uv).norm() < 1e-8, "{uv} -> {back}");
            }
        }
    }
}

/// Landmarks lie on surfaces and laps re-observe the same ids.
#[test]
fn laps_reobserve_the_same_landmarks() {
    let cfg = common::scenario("quick_loop");
    let sim = Simulation::new(&cfg).unwrap();
    for l in sim.landmarks().iter().step_by(50) {
        assert!(sim.world().distance_to_solid(&l.p_in_world, 1.0) < 1e-6);
    }
    let frames = sim.camera_frames();
    let lap_frames = (sim.trajectory().lap_s() * 20.0) as usize;
    let ids = |f: &sim::FeatureFrame| {
        f.features
            .iter()
            .map(|m| m.landmark_id)
            .collect::<std::collections::HashSet<_>>()
    };
    let a = ids(&frames[10]);
    let b = ids(&frames[10 + 2 * lap_frames]);
    let common = a.intersection(&b).count();
    println!(
        "frame 10 vs two laps later: {} / {} ids shared",
        common,
        a.len()
    );
    assert!(common * 2 > a.len());
    let counts: Vec<usize> = frames.iter().map(|f| f.features.len()).collect();
    assert!(
        counts.iter().all(|&c| (100..=150).contains(&c)),
        "{:?}",
        counts.iter().min()
    );
}
