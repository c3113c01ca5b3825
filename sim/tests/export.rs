//! Dataset export: layout, formats, atomicity.

mod common;

use sim::export::{EXPORT_EPOCH_NS, ExportError, ns_to_s_string, write_atomic};
use sim::{Simulation, write_dataset};

#[test]
fn dataset_has_euroc_and_tum_layout() {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.laps = 1;
    let sim = Simulation::new(&cfg).unwrap();
    let imu = sim.imu_stream();
    let frames = sim.camera_frames();
    let dir = tempfile::tempdir().unwrap();
    write_dataset(&sim, &imu, &frames, dir.path()).unwrap();
    let read = |p: &str| std::fs::read_to_string(dir.path().join(p)).unwrap();

    let imu_csv = read("mav0/imu0/data.csv");
    let lines: Vec<&str> = imu_csv.lines().collect();
    assert!(lines[0].starts_with("#timestamp [ns],w_RS_S_x [rad s^-1]"));
    assert!(lines[0].ends_with("a_RS_S_z [m s^-2]"));
    assert_eq!(lines.len(), imu.samples.len() + 1);
    let first: Vec<f64> = lines[1].split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(first.len(), 7);
    // The export clock: the simulator's plus the epoch (19 digits, like EuRoC).
    let stamp: i64 = lines[1].split(',').next().unwrap().parse().unwrap();
    assert_eq!(stamp, imu.samples[0].t_ns + EXPORT_EPOCH_NS);
    assert_eq!(stamp.to_string().len(), 19);
    assert_eq!(first[4], imu.samples[0].accel.x); // lossless

    let gt = read("mav0/state_groundtruth_estimate0/data.csv");
    let l1: Vec<f64> = gt
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(l1.len(), 17);
    let q = imu.truth[0].rot_world_from_imu;
    assert_eq!(l1[4], q.w);
    assert_eq!(l1[5], q.i);

    let tum = read("groundtruth.txt");
    assert_eq!(tum.lines().next(), Some(sim::export::TUM_HEADER));
    let t1: Vec<&str> = tum.lines().nth(2).unwrap().split(' ').collect();
    assert_eq!(t1.len(), 8);
    assert_eq!(t1[0], "1400000000.005000000");
    assert_eq!(
        t1[7].parse::<f64>().unwrap(),
        imu.truth[1].rot_world_from_imu.w
    );

    // Feature level: no image exists, so none is listed.
    let cam = read("mav0/cam0/data.csv");
    assert_eq!(cam, "#timestamp [ns],filename\n");
    assert!(!dir.path().join("mav0/depth0").exists());
    let yaml = read("mav0/cam0/sensor.yaml");
    assert!(yaml.contains("feature level, no images"), "{yaml}");
    assert!(yaml.contains("timeshift_cam_imu: 0.0\n"), "{yaml}");
    assert!(yaml.contains("distortion_model: radial-tangential"));
    assert!(yaml.contains("intrinsics: [458.654, 457.296, 367.215, 248.375]"));
    assert!(yaml.contains("resolution: [752, 480]"));
    let imu_yaml = read("mav0/imu0/sensor.yaml");
    assert!(imu_yaml.contains("gyroscope_noise_density: 1.6968e-4"));
    assert!(imu_yaml.contains("accelerometer_random_walk: 3e-3"));

    let feats = read("features_cam0.csv");
    let n: usize = frames.iter().map(|f| f.features.len()).sum();
    assert_eq!(feats.lines().count(), n + 1);
    assert_eq!(
        feats.lines().next().unwrap(),
        "timestamp_ns,landmark_id,u,v"
    );
    let lm = read("landmarks.csv");
    assert_eq!(lm.lines().count(), sim.landmarks().len() + 1);
    // No temporary files left behind.
    for e in std::fs::read_dir(dir.path()).unwrap() {
        assert!(!e.unwrap().file_name().to_string_lossy().starts_with('.'));
    }
}

/// Rendered images are listed under fixed-width names that sort in time
/// order as text; depth gets its own data.csv and sensor.yaml.
#[test]
fn rendered_export_lists_its_images_and_depth() {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.laps = 1;
    let sim = Simulation::new(&cfg).unwrap();
    let imu = sim.imu_stream();
    let frames = sim.camera_frames();
    let stamps: Vec<i64> = frames.iter().map(|f| f.t_ns).collect();
    let dir = tempfile::tempdir().unwrap();
    let options = sim::export::ExportOptions {
        images: sim::export::CameraImages::Rendered {
            stamps_ns: stamps.clone(),
            depth: true,
        },
        ..Default::default()
    };
    sim::export::write_dataset_with(
        &sim,
        &imu,
        &imu.samples,
        &frames,
        None,
        &options,
        sim::export::GroundTruthLayout::TumVi,
        dir.path(),
    )
    .unwrap();
    let read = |p: &str| std::fs::read_to_string(dir.path().join(p)).unwrap();
    let cam = read("mav0/cam0/data.csv");
    let names: Vec<&str> = cam
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap())
        .collect();
    assert_eq!(names.len(), stamps.len());
    assert_eq!(names[0], "1400000000000000000.png");
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(sorted, names, "text order is time order");
    assert!(read("mav0/cam0/sensor.yaml").contains("rendered images"));
    assert_eq!(read("mav0/depth0/data.csv"), cam);
    let depth = read("mav0/depth0/sensor.yaml");
    assert!(depth.contains("sensor_type: depth") && depth.contains("depth_scale_m: 0.001"));
    // TUM-VI layout: the ground truth is mocap0 (pose only).
    assert!(!dir.path().join("mav0/state_groundtruth_estimate0").exists());
    let mocap = read("mav0/mocap0/data.csv");
    assert_eq!(mocap.lines().count(), imu.truth.len() + 1);
    assert_eq!(mocap.lines().nth(1).unwrap().split(',').count(), 8);
}

#[test]
fn invalid_input_writes_nothing() {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.laps = 1;
    let sim = Simulation::new(&cfg).unwrap();
    let imu = sim.imu_stream();
    let mut frames = sim.camera_frames();
    frames[3].camera = 5;
    let dir = tempfile::tempdir().unwrap();
    let err = write_dataset(&sim, &imu, &frames, dir.path()).unwrap_err();
    assert!(matches!(err, ExportError::InvalidInput(_)), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn failed_write_leaves_old_file_intact_and_no_temp() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("a.csv");
    write_atomic(&target, b"old").unwrap();
    // Renaming a file over a directory fails: the write must clean up.
    let blocker = dir.path().join("sub");
    std::fs::create_dir(&blocker).unwrap();
    std::fs::write(blocker.join("x"), b"keep").unwrap();
    assert!(write_atomic(&blocker, b"new").is_err());
    assert_eq!(std::fs::read(&target).unwrap(), b"old");
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp-")), "{names:?}");
    write_atomic(&target, b"new").unwrap();
    assert_eq!(std::fs::read(&target).unwrap(), b"new");
}

#[test]
fn seconds_formatting_is_exact() {
    assert_eq!(ns_to_s_string(0), "0.000000000");
    assert_eq!(ns_to_s_string(1_234_567_890_123), "1234.567890123");
    assert_eq!(ns_to_s_string(-5_000_000), "-0.005000000");
}
