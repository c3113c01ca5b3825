//! Moving objects (`[[dynamic_objects]]`, `sim::dynamic`): the physics is
//! physical, the feature-level camera labels and projects the points on
//! them at their poses and lets them hide what is behind, the renderer
//! draws them where the physics put them, the export is deterministic, and
//! the estimators keep the moving points out of their updates.

mod common;

use nalgebra::{Isometry3, Point3};
use sim::dynamic::DYNAMIC_LANDMARK_ID_BASE;
use testbed::scenario::Scenario;

fn dynamic_room() -> Scenario {
    common::scenario("dynamic_room")
}

fn simulation(sc: &Scenario) -> sim::Simulation {
    sim::Simulation::new(&sc.sim_config()).unwrap()
}

fn body<'a>(s: &'a sim::Simulation, name: &str) -> &'a sim::dynamic::DynamicBody {
    s.world()
        .dynamic()
        .bodies()
        .iter()
        .find(|b| b.name == name)
        .unwrap_or_else(|| panic!("no object {name}"))
}

/// The dropped box's linear damping (the default of its entry).
fn sc_damping() -> f64 {
    let sc = dynamic_room();
    let e = sc
        .dynamic_objects
        .iter()
        .find(|o| o.name == "dropped_box")
        .unwrap();
    e.linear_damping_per_s
}

fn z_at(b: &sim::dynamic::DynamicBody, t_s: f64) -> f64 {
    b.pose_at((t_s * 1e9).round() as i64).translation.vector.z
}

/// The dropped box falls as a body with linear damping c falls,
/// `z0 − (g/c)(t − (1 − e^(−ct))/c)` (to 5 mm: rapier's symplectic Euler at
/// 1 kHz is off by g·h·t/2 ≈ 3 mm after 0.55 s), lands and comes to
/// rest on the floor at its half height; the box in the north person's way
/// is pushed along; the ball rolls; nothing moves before its start.
#[test]
fn the_physics_is_physical() {
    let s = simulation(&dynamic_room());
    let g = s.config().imu.gravity().norm();
    let dropped = body(&s, "dropped_box");
    let t0 = 12.0;
    assert_eq!(z_at(dropped, 11.9), 1.8);
    let c = sc_damping();
    for dt in [0.1, 0.3, 0.5] {
        let expected = 1.8 - g / c * (dt - (1.0 - (-c * dt).exp()) / c);
        let z = z_at(dropped, t0 + dt);
        assert!(
            (z - expected).abs() < 5e-3,
            "free fall at +{dt} s: z {z} against {expected}"
        );
    }
    let rest = z_at(dropped, 25.0);
    assert!(
        (rest - 0.15).abs() < 3e-3,
        "the dropped box rests at z {rest}"
    );
    assert!(!dropped.is_moving(25_000_000_000));
    let pushed = body(&s, "pushed_box");
    let p0 = pushed.pose_at(0).translation.vector;
    let p1 = pushed.pose_at(40_000_000_000).translation.vector;
    assert!(
        (p1 - p0).norm() > 0.3,
        "the pushed box moved {:.3} m",
        (p1 - p0).norm()
    );
    assert!(
        (p1.z - 0.15).abs() < 3e-3,
        "and stays on the floor: z {}",
        p1.z
    );
    let ball = body(&s, "ball");
    assert!(!ball.is_moving(7_000_000_000));
    assert!(ball.is_moving(9_000_000_000));
    let travelled = (ball.pose_at(12_000_000_000).translation.vector
        - ball.pose_at(8_000_000_000).translation.vector)
        .norm();
    assert!(travelled > 2.0, "the ball rolled {travelled:.2} m");
}

/// With noiseless pixels, every observation of a point on an object is the
/// projection of that point at the object's pose at the frame time; the
/// truth label says which object and whether it moved; no static point is
/// reported whose line of sight an object crosses at that instant; and some
/// static points that the empty room shows are hidden.
#[test]
fn the_camera_sees_the_objects_where_they_are() {
    let mut sc = dynamic_room();
    sc.trajectory.laps = 2;
    sc.cameras[0].pixel_noise_px = 0.0;
    let s = simulation(&sc);
    let dynamic = s.world().dynamic();
    let cam = &s.cameras()[0];
    let frames = s.camera_frames();
    let (mut on_objects, mut moving) = (0, 0);
    for f in &frames {
        let truth = s.truth_at(f.t_ns);
        let world_from_cam =
            Isometry3::from_parts(truth.p_imu_in_world.into(), truth.rot_world_from_imu)
                * cam.imu_from_cam;
        let c = world_from_cam.translation.vector;
        let mut labels = f.dynamic_observations.iter();
        for m in &f.features {
            if m.landmark_id < DYNAMIC_LANDMARK_ID_BASE {
                let p = s.landmarks()[m.landmark_id as usize].p_in_world;
                assert!(
                    dynamic.segment_is_clear(&c, &p, 1e-3, f.t_ns, None),
                    "static landmark {} seen through an object at t = {} ns",
                    m.landmark_id,
                    f.t_ns
                );
                continue;
            }
            let l = dynamic.landmark(m.landmark_id).expect("an object landmark");
            let label = labels.next().expect("a label per object observation");
            assert_eq!((label.landmark_id, label.object), (l.id, l.body));
            let b = &dynamic.bodies()[l.body];
            assert_eq!(label.moving, b.is_moving(f.t_ns));
            let p = b
                .pose_at(f.t_ns)
                .transform_point(&Point3::from(l.p_in_body));
            let uv = cam
                .project(&world_from_cam.inverse_transform_point(&p).coords)
                .expect("in front of the camera");
            assert!(
                (uv - m.uv).norm() < 1e-9,
                "pixel {:?} against {:?}",
                m.uv,
                uv
            );
            on_objects += 1;
            moving += label.moving as usize;
        }
        assert!(labels.next().is_none(), "a label without an observation");
    }
    assert!(
        on_objects > 1000 && moving > 500,
        "{on_objects} on objects, {moving} moving"
    );

    // The same room with nothing in it: its view of the static points is
    // larger where the people stand in front of them.
    let mut empty = sc.clone();
    empty.dynamic_objects.clear();
    let e = simulation(&empty);
    assert_eq!(e.landmarks(), s.landmarks());
    let static_seen = |fs: &[sim::FeatureFrame]| -> usize {
        fs.iter()
            .flat_map(|f| &f.features)
            .filter(|m| m.landmark_id < DYNAMIC_LANDMARK_ID_BASE)
            .count()
    };
    let (with, without) = (static_seen(&frames), static_seen(&e.camera_frames()));
    assert!(
        (with as f64) < 0.97 * without as f64,
        "objects hid too few static observations: {with} against {without}"
    );
}

/// The same seed gives the same exported dataset, byte for byte (physics
/// included), and another world seed another one.
#[test]
fn the_export_is_deterministic() {
    let mut sc = dynamic_room();
    sc.trajectory.laps = 1;
    let export = |sc: &Scenario| -> Vec<(String, Vec<u8>)> {
        let s = simulation(sc);
        let dir = tempfile::tempdir().unwrap();
        sim::write_dataset(&s, &s.imu_stream(), &s.camera_frames(), dir.path()).unwrap();
        let mut files = Vec::new();
        for e in walk(dir.path()) {
            let rel = e.strip_prefix(dir.path()).unwrap().display().to_string();
            files.push((rel, std::fs::read(&e).unwrap()));
        }
        files.sort();
        files
    };
    let a = export(&sc);
    let b = export(&sc);
    assert!(a.len() > 3);
    assert_eq!(a, b);
    // The objects' truth is part of it: a pose per object per frame.
    let poses = a
        .iter()
        .find(|(name, _)| name == "truth/dynamic_objects.csv")
        .expect("the moving objects' poses are exported");
    let frames = simulation(&sc).camera_frames().len();
    let rows = String::from_utf8_lossy(&poses.1).lines().count() - 1;
    assert_eq!(rows, frames * sc.dynamic_objects.len());
    assert!(
        a.iter()
            .any(|(name, _)| name == "truth/dynamic_landmarks.csv")
    );
    let poses = |sc: &Scenario| {
        let s = simulation(sc);
        let b = body(&s, "pushed_box");
        b.pose_at(14_000_000_000)
    };
    let mut other = sc.clone();
    other.dynamic_objects[3].position_m[0] += 0.05;
    assert_ne!(poses(&sc), poses(&other));
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The renderer draws the objects at their physics poses: at the pixels of
/// the feature-level camera's observations of object points, the rendered
/// depth is the point's depth (to 2 cm and 1 %: the tessellation of the
/// person's cylinder), in a frame where a person walks in front of the
/// camera. Fails (does not skip) without a GPU adapter (lavapipe on CI).
#[test]
fn the_renderer_draws_the_objects_where_they_are() {
    let mut sc = dynamic_room();
    sc.cameras[0].pixel_noise_px = 0.0;
    let s = simulation(&sc);
    let frames = s.camera_frames();
    let frame = frames
        .iter()
        .find(|f| f.t_ns > 3_000_000_000 && f.dynamic_observations.len() > 40)
        .expect("a frame with an object in view");
    let mut renderer =
        render::sim_world::renderer_for(&s, render::RenderOptions::default()).unwrap();
    render::sim_world::place_moving_objects(&mut renderer, &s, frame.t_ns).unwrap();
    let poses = render::sim_world::camera_poses(&s, frame.t_ns);
    let rendered = renderer.render(&poses, frame.t_ns).unwrap();
    let depth = &rendered.depths[0];
    let dynamic = s.world().dynamic();
    let (mut checked, mut off) = (0, 0);
    for m in frame
        .features
        .iter()
        .filter(|m| m.landmark_id >= DYNAMIC_LANDMARK_ID_BASE)
    {
        let l = dynamic.landmark(m.landmark_id).unwrap();
        let p = dynamic.bodies()[l.body]
            .pose_at(frame.t_ns)
            .transform_point(&Point3::from(l.p_in_body));
        let z = poses[0].inverse_transform_point(&p).z;
        let (u, v) = (m.uv.x.round() as u32, m.uv.y.round() as u32);
        let d = depth.get(u, v) as f64;
        checked += 1;
        if (d - z).abs() > 0.02 + 0.01 * z {
            off += 1;
        }
    }
    // A pixel on an object's silhouette may see past it; nearly all agree.
    assert!(checked > 40);
    assert!(
        off * 10 < checked,
        "{off} of {checked} object pixels at another depth"
    );
    // And with the objects left where they started, the same pixels disagree.
    render::sim_world::place_moving_objects(&mut renderer, &s, 0).unwrap();
    let still = renderer.render(&poses, frame.t_ns).unwrap();
    assert_ne!(still.depths[0], rendered.depths[0]);
}

/// The estimators keep the moving points out of their updates (χ² and
/// triangulation gates): under 10 % of the observations of moving objects
/// reach an update, against over 85 % of the static world's; and the
/// estimate stays consistent.
#[test]
fn the_estimators_reject_the_moving_points() {
    let sc = dynamic_room();
    let data = testbed::runner::simulate(&sc, 0).unwrap();
    for v in [estimator::Variant::Msckf, estimator::Variant::Schmidt] {
        let trace = testbed::runner::run_estimator(&sc, &data, v, &Default::default());
        let m = testbed::runner::score(&trace, data.sim.distance_m());
        let use_ = m.moving_objects.expect("counted with moving objects");
        assert!(use_.moving.fed > 10_000, "{:?}", use_.moving);
        assert!(use_.moving.used_pct() < 10.0, "{v:?}: {:?}", use_.moving);
        assert!(use_.world.used_pct() > 85.0, "{v:?}: {:?}", use_.world);
        assert!(
            !m.diverged && m.rmse_pos_m < 0.1,
            "{v:?}: rmse {}",
            m.rmse_pos_m
        );
    }
}

/// Without `[[dynamic_objects]]` nothing is counted, and a frozen
/// `[dynamics]` table alone changes no frame.
#[test]
fn without_objects_nothing_changes() {
    let sc = common::scenario("quick_loop");
    let mut frozen = sc.clone();
    frozen.dynamics.frozen = true;
    let (a, b) = (simulation(&sc), simulation(&frozen));
    assert!(a.world().dynamic().is_empty());
    assert_eq!(a.camera_frames(), b.camera_frames());
}
