//! `testbed export --format ros2` read back by real readers (issue #16):
//! the `rosbags` Python package (PyPI; `.ci/setup` installs it) reads every
//! message of the bag, and the counts, stamps and values equal the rendered
//! EuRoC export the bag was made from; `evo_traj bag2` reads the
//! ground-truth topic, and `evo_ape` against it equals `evo_ape` against the
//! export's `groundtruth.txt`. Without rosbags/evo the checks print a note
//! and pass, except under CI=true.

use std::path::Path;
use std::process::Command;

use testbed::dataset::{DatasetExport, export_dataset, read_dataset};
use testbed::scenario::Scenario;

/// Reads every message with rosbags and prints one JSON object: per topic
/// the count and stamps, the IMU samples, the ground-truth poses and
/// velocities, the camera infos, the static transforms; the first and last
/// image of each camera are written raw to OUT/<cam>_{first,last}.raw.
const READ_BAG_PY: &str = r#"
import json, sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

bag, out = Path(sys.argv[1]), Path(sys.argv[2])
F = lambda x: repr(float(x))  # floats as shortest round-trip text: exact in Rust
res = {"topics": {}, "imu": [], "pose": [], "odom": [], "info": {}, "tf": [], "images": {}}
with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
    for con in r.connections:
        res["topics"][con.topic] = {"type": con.msgtype, "count": 0, "stamps": []}
    last = {}
    for con, t, raw in r.messages():
        m = r.deserialize(raw, con.msgtype)
        top = res["topics"][con.topic]
        top["count"] += 1
        if hasattr(m, "header"):
            stamp = m.header.stamp.sec * 1000000000 + m.header.stamp.nanosec
            top["stamps"].append(stamp)
            assert stamp == t, (con.topic, stamp, t)
        if con.topic == "/imu0":
            g, a = m.angular_velocity, m.linear_acceleration
            res["imu"].append([stamp] + [F(v) for v in (g.x, g.y, g.z, a.x, a.y, a.z)] + [m.header.frame_id])
        elif con.topic == "/groundtruth/pose":
            p, q = m.pose.position, m.pose.orientation
            res["pose"].append([stamp] + [F(v) for v in (p.x, p.y, p.z, q.w, q.x, q.y, q.z)] + [m.header.frame_id])
        elif con.topic == "/groundtruth/odometry":
            v = m.twist.twist.linear
            res["odom"].append([stamp, F(v.x), F(v.y), F(v.z), m.child_frame_id])
        elif con.topic.endswith("/camera_info"):
            res["info"][con.topic] = {"k": [F(v) for v in m.k], "d": [F(v) for v in m.d], "model": m.distortion_model,
                                     "w": m.width, "h": m.height, "frame": m.header.frame_id}
        elif con.topic.endswith("/image_raw"):
            cam = con.topic.split("/")[1]
            if cam not in res["images"]:
                (out / f"{cam}_first.raw").write_bytes(bytes(m.data))
                res["images"][cam] = {"first": stamp, "w": m.width, "h": m.height,
                                      "encoding": m.encoding, "frame": m.header.frame_id}
            last[cam] = (stamp, bytes(m.data))
        elif con.topic == "/tf_static":
            for tr in m.transforms:
                x, q = tr.transform.translation, tr.transform.rotation
                res["tf"].append([tr.header.frame_id, tr.child_frame_id] + [F(v) for v in (x.x, x.y, x.z, q.w, q.x, q.y, q.z)])
    for cam, (stamp, data) in last.items():
        (out / f"{cam}_last.raw").write_bytes(data)
        res["images"][cam]["last"] = stamp
print(json.dumps(res))
"#;

fn have_python_module(m: &str) -> bool {
    Command::new("python3")
        .args(["-c", &format!("import {m}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn skip_or_fail(what: &str) -> bool {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{what} is not installed (CI=true): run .ci/setup");
    }
    println!("note: {what} not installed; skipping");
    true
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(|s| s.trim().to_string()).collect())
        .collect()
}

/// A float the reader printed as Python's shortest round-trip text.
fn f(v: &serde_json::Value) -> f64 {
    v.as_str().unwrap().parse().unwrap()
}

#[test]
fn ros2_bag_reads_back_as_the_euroc_export() {
    if !have_python_module("rosbags") && skip_or_fail("rosbags (pip install rosbags)") {
        return;
    }
    let text = include_str!("../scenarios/euroc_export.toml")
        .replacen("laps = 2", "laps = 1", 1)
        .replacen("rest_start_s = 5.0", "rest_start_s = 1.0", 1);
    let sc = Scenario::from_toml_str(&text, "euroc_export (test)").unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let euroc = tmp.path().join("euroc");
    let opts = DatasetExport {
        rendered: true,
        depth: false,
        ..Default::default()
    };
    export_dataset(&sc, 0, &euroc, &opts).unwrap();
    let bag = tmp.path().join("bag");
    testbed::ros2::write_bag(&read_dataset(&euroc).unwrap(), &bag).unwrap();
    let o = Command::new("python3")
        .args(["-c", READ_BAG_PY])
        .arg(&bag)
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let res: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let topics = &res["topics"];
    for (t, ty) in [
        ("/imu0", "sensor_msgs/msg/Imu"),
        ("/cam0/image_raw", "sensor_msgs/msg/Image"),
        ("/cam1/image_raw", "sensor_msgs/msg/Image"),
        ("/cam0/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/cam1/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/groundtruth/pose", "geometry_msgs/msg/PoseStamped"),
        ("/groundtruth/odometry", "nav_msgs/msg/Odometry"),
        ("/tf_static", "tf2_msgs/msg/TFMessage"),
    ] {
        assert_eq!(topics[t]["type"], ty, "{t}");
    }
    // IMU: every sample, bit for bit.
    let imu = csv_rows(&euroc.join("mav0/imu0/data.csv"));
    let got = res["imu"].as_array().unwrap();
    assert_eq!(got.len(), imu.len());
    for (g, e) in got.iter().zip(&imu) {
        assert_eq!(g[0].as_i64().unwrap(), e[0].parse::<i64>().unwrap());
        for k in 1..7 {
            assert_eq!(f(&g[k]), e[k].parse::<f64>().unwrap(), "imu {e:?}");
        }
        assert_eq!(g[7], "imu0");
    }
    // Ground truth: every pose and velocity.
    let gt = csv_rows(&euroc.join("mav0/state_groundtruth_estimate0/data.csv"));
    let (poses, odom) = (
        res["pose"].as_array().unwrap(),
        res["odom"].as_array().unwrap(),
    );
    assert_eq!((poses.len(), odom.len()), (gt.len(), gt.len()));
    for ((p, v), e) in poses.iter().zip(odom).zip(&gt) {
        assert_eq!(p[0].as_i64().unwrap(), e[0].parse::<i64>().unwrap());
        for k in 1..8 {
            assert_eq!(f(&p[k]), e[k].parse::<f64>().unwrap(), "pose {e:?}");
        }
        // The twist is in the IMU frame: back to the world it is the CSV's.
        let q = nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            f(&p[4]),
            f(&p[5]),
            f(&p[6]),
            f(&p[7]),
        ));
        let v_world = q * nalgebra::Vector3::new(f(&v[1]), f(&v[2]), f(&v[3]));
        for k in 0..3 {
            assert!(
                (v_world[k] - e[8 + k].parse::<f64>().unwrap()).abs() < 1e-12,
                "velocity {e:?}"
            );
        }
    }
    // Images: every stamp of data.csv, pixels of the first and last frame.
    for cam in ["cam0", "cam1"] {
        let rows = csv_rows(&euroc.join(format!("mav0/{cam}/data.csv")));
        let stamps: Vec<i64> = topics[format!("/{cam}/image_raw")]["stamps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap())
            .collect();
        let expected: Vec<i64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert_eq!(stamps, expected, "{cam}");
        let info = &res["images"][cam];
        assert_eq!(
            (info["encoding"].as_str(), info["frame"].as_str()),
            (Some("mono8"), Some(cam))
        );
        for (which, row) in [("first", &rows[0]), ("last", rows.last().unwrap())] {
            let raw = std::fs::read(tmp.path().join(format!("{cam}_{which}.raw"))).unwrap();
            let png = testbed::dataset::image::read_gray(
                &euroc.join(format!("mav0/{cam}/data/{}", row[1])),
            )
            .unwrap();
            assert!(raw == png.data, "{cam} {which} image differs");
        }
        let ci = &res["info"][format!("/{cam}/camera_info")];
        let ds = read_dataset(&euroc).unwrap();
        let c = &ds.cameras[if cam == "cam0" { 0 } else { 1 }].calibration;
        let k = ci["k"].as_array().unwrap();
        assert_eq!(
            (f(&k[0]), f(&k[4]), f(&k[2]), f(&k[5])),
            (
                c.intrinsics[0],
                c.intrinsics[1],
                c.intrinsics[2],
                c.intrinsics[3]
            )
        );
        assert_eq!(ci["model"], "plumb_bob");
        assert_eq!(
            (ci["w"].as_u64(), ci["h"].as_u64()),
            (Some(c.width as u64), Some(c.height as u64))
        );
    }
    // The extrinsics on /tf_static.
    let tf = res["tf"].as_array().unwrap();
    let ds = read_dataset(&euroc).unwrap();
    assert_eq!(tf.len(), 2);
    for (i, t) in tf.iter().enumerate() {
        assert_eq!(
            (t[0].as_str(), t[1].as_str()),
            (Some("imu0"), Some(format!("cam{i}").as_str()))
        );
        let x = ds.cameras[i].calibration.imu_from_cam.translation.vector;
        assert_eq!((f(&t[2]), f(&t[3]), f(&t[4])), (x.x, x.y, x.z));
    }
    evo_reads_the_ground_truth_topic(&bag, &euroc, tmp.path());
}

/// `evo_traj bag2 BAG /groundtruth/pose --save_as_tum`, then `evo_ape` of a
/// perturbed copy of the ground truth against it and against the export's
/// `groundtruth.txt`: the same RMSE.
fn evo_reads_the_ground_truth_topic(bag: &Path, euroc: &Path, tmp: &Path) {
    if !testbed::metrics::evo_available() && skip_or_fail("evo") {
        return;
    }
    let gt_txt = euroc.join("groundtruth.txt");
    let gt = testbed::metrics::read_tum(&gt_txt).unwrap();
    let est: Vec<testbed::metrics::PoseSample> = gt
        .iter()
        .step_by(10)
        .map(|p| {
            let s = p.t_ns as f64 * 1e-9;
            testbed::metrics::PoseSample {
                p_imu_in_world: p.p_imu_in_world
                    + nalgebra::Vector3::new(0.02 * s.sin(), 0.01 * (2.0 * s).cos(), 0.005),
                ..*p
            }
        })
        .collect();
    let est_path = tmp.join("est.txt");
    testbed::metrics::write_tum(&est_path, &est).unwrap();
    let o = Command::new("evo_traj")
        .args(["bag2"])
        .arg(bag)
        .args(["/groundtruth/pose", "--save_as_tum", "--no_warnings"])
        .current_dir(tmp)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "evo_traj: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let from_bag = tmp.join("groundtruth_pose.tum");
    assert!(from_bag.is_file(), "evo_traj wrote no groundtruth_pose.tum");
    let work = tmp.join("evo");
    std::fs::create_dir_all(&work).unwrap();
    let a = testbed::metrics::evo_ape_translation(&gt_txt, &est_path, &work)
        .unwrap()
        .unwrap();
    let b = testbed::metrics::evo_ape_translation(&from_bag, &est_path, &work)
        .unwrap()
        .unwrap();
    println!(
        "evo_ape: TUM file {:.9} m, bag topic {:.9} m",
        a.rmse, b.rmse
    );
    assert!(a.rmse > 1e-3);
    assert!((a.rmse - b.rmse).abs() < 1e-9, "{} vs {}", a.rmse, b.rmse);
}
