//! A rosbag2 folder (`metadata.yaml` + one MCAP file, storage `mcap`,
//! serialization `cdr`) from a dataset folder ([`crate::dataset::Dataset`]),
//! with the topic names and frame ids that OpenVINS's and VINS-Fusion's
//! EuRoC configurations subscribe to.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;

use super::msgs::{self, MsgType};
use crate::dataset::Dataset;

/// The IMU topic (OpenVINS `kalibr_imu_chain.yaml`, VINS-Fusion `imu_topic`).
pub const IMU_TOPIC: &str = "/imu0";
/// The world frame of the ground truth.
pub const WORLD_FRAME: &str = "world";
/// The IMU frame.
pub const IMU_FRAME: &str = "imu0";
/// The ground-truth pose topic (`geometry_msgs/PoseStamped`; evo reads it).
pub const GT_POSE_TOPIC: &str = "/groundtruth/pose";
/// The ground-truth odometry topic (`nav_msgs/Odometry`, with velocity).
pub const GT_ODOMETRY_TOPIC: &str = "/groundtruth/odometry";
/// The static extrinsics.
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// Camera `i`'s image topic (`/cam0/image_raw`: OpenVINS `kalibr_imucam_chain.yaml`,
/// VINS-Fusion `image0_topic`).
pub fn image_topic(i: usize) -> String {
    format!("/cam{i}/image_raw")
}

/// Camera `i`'s calibration topic.
pub fn camera_info_topic(i: usize) -> String {
    format!("/cam{i}/camera_info")
}

/// Camera `i`'s frame id.
pub fn camera_frame(i: usize) -> String {
    format!("cam{i}")
}

/// `/tf_static` is latched: rosbag2 replays it to late subscribers with this
/// QoS (transient local, keep last 1).
const TF_STATIC_QOS: &str = "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false";

/// One topic of the bag.
struct Topic {
    name: String,
    ty: MsgType,
    qos: &'static str,
    channel: u16,
    count: u64,
}

/// What one bag holds, in time order.
enum Event {
    Tf,
    Imu(usize),
    Frame(usize),
    Truth(usize),
}

/// Messages in time order: `/tf_static` first, then by stamp (IMU before
/// images before ground truth at one stamp).
fn events(ds: &Dataset) -> Vec<(i64, u8, Event)> {
    let mut ev: Vec<(i64, u8, Event)> = Vec::new();
    let t_first = ds.imu.first().map_or(0, |m| m.t_ns);
    ev.push((t_first, 0, Event::Tf));
    ev.extend(
        ds.imu
            .iter()
            .enumerate()
            .map(|(i, m)| (m.t_ns, 1, Event::Imu(i))),
    );
    ev.extend(
        ds.frames()
            .iter()
            .enumerate()
            .map(|(i, f)| (f.0, 2, Event::Frame(i))),
    );
    if let Some(gt) = &ds.ground_truth {
        ev.extend(
            gt.samples
                .iter()
                .enumerate()
                .map(|(i, g)| (g.t_ns, 3, Event::Truth(i))),
        );
    }
    ev.sort_by_key(|e| (e.0, e.1));
    ev
}

struct BagWriter {
    mcap: mcap::Writer<BufWriter<std::fs::File>>,
    topics: Vec<Topic>,
    sequence: u32,
}

impl BagWriter {
    fn topic(&mut self, name: &str, ty: MsgType, qos: &'static str) -> anyhow::Result<usize> {
        let schema = self
            .mcap
            .add_schema(ty.name, "ros2msg", ty.schema.as_bytes())?;
        let meta = BTreeMap::from([("offered_qos_profiles".to_string(), qos.to_string())]);
        let channel = self.mcap.add_channel(schema, name, "cdr", &meta)?;
        self.topics.push(Topic {
            name: name.to_string(),
            ty,
            qos,
            channel,
            count: 0,
        });
        Ok(self.topics.len() - 1)
    }

    fn write(&mut self, topic: usize, t_ns: i64, data: &[u8]) -> anyhow::Result<()> {
        let t = &mut self.topics[topic];
        t.count += 1;
        self.sequence += 1;
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: t.channel,
                sequence: self.sequence,
                log_time: t_ns as u64,
                publish_time: t_ns as u64,
            },
            data,
        )?;
        Ok(())
    }
}

/// Discrete white-noise variance of a density at the IMU's rate.
fn variance(density: f64, imu: &[estimator::ImuMeasurement]) -> f64 {
    let dt_ns = imu
        .windows(2)
        .next()
        .map_or(5_000_000, |w| w[1].t_ns - w[0].t_ns)
        .max(1);
    density * density * 1e9 / dt_ns as f64
}

/// Writes `ds` as the rosbag2 folder `out` (`metadata.yaml`, `<name>_0.mcap`).
pub fn write_bag(ds: &Dataset, out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let stem = out
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "bag".into());
    let file_name = format!("{stem}_0.mcap");
    let file = std::fs::File::create(out.join(&file_name))
        .with_context(|| format!("{}: cannot create", out.join(&file_name).display()))?;
    let mcap = mcap::WriteOptions::new()
        .compression(None)
        .profile("ros2")
        .create(BufWriter::new(file))?;
    let mut w = BagWriter {
        mcap,
        topics: Vec::new(),
        sequence: 0,
    };
    let tf = w.topic(TF_STATIC_TOPIC, msgs::tf_message_type(), TF_STATIC_QOS)?;
    let imu = w.topic(IMU_TOPIC, msgs::imu_type(), "")?;
    let mut cams = Vec::new();
    for i in 0..ds.cameras.len() {
        cams.push((
            w.topic(&image_topic(i), msgs::image_type(), "")?,
            w.topic(&camera_info_topic(i), msgs::camera_info_type(), "")?,
        ));
    }
    let gt = ds.ground_truth.as_ref();
    let gt_pose = gt
        .map(|_| w.topic(GT_POSE_TOPIC, msgs::pose_stamped_type(), ""))
        .transpose()?;
    let with_velocity = gt.is_some_and(|g| g.samples.iter().all(|s| s.v_imu_in_world.is_some()));
    let gt_odom = with_velocity
        .then(|| w.topic(GT_ODOMETRY_TOPIC, msgs::odometry_type(), ""))
        .transpose()?;
    let (var_g, var_a) = (
        variance(ds.imu_noise.gyroscope_noise_density, &ds.imu),
        variance(ds.imu_noise.accelerometer_noise_density, &ds.imu),
    );
    let frames = ds.frames();
    let extrinsics: Vec<_> = ds
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            (
                IMU_FRAME.to_string(),
                camera_frame(i),
                c.calibration.imu_from_cam,
            )
        })
        .collect();
    let pb = crate::commands::progress(frames.len() as u64, "ros2 bag");
    for (t, _, e) in events(ds) {
        match e {
            Event::Tf => w.write(tf, t, &msgs::tf_message(t, &extrinsics))?,
            Event::Imu(k) => {
                let m = &ds.imu[k];
                w.write(
                    imu,
                    t,
                    &msgs::imu(t, IMU_FRAME, &m.gyro, &m.accel, var_g, var_a),
                )?;
            }
            Event::Frame(k) => {
                for (i, path) in frames[k].1.iter().enumerate() {
                    let img = crate::dataset::image::read_gray(path)
                        .map_err(|e| crate::commands::BadInput(e.to_string()))?;
                    w.write(
                        cams[i].0,
                        t,
                        &msgs::image(t, &camera_frame(i), img.width, img.height, &img.data),
                    )?;
                    w.write(
                        cams[i].1,
                        t,
                        &msgs::camera_info(t, &camera_frame(i), &ds.cameras[i].calibration),
                    )?;
                }
                pb.inc(1);
            }
            Event::Truth(k) => {
                let s = &gt.expect("truth events come from the ground truth").samples[k];
                if let Some(p) = gt_pose {
                    w.write(p, t, &msgs::pose_stamped(t, WORLD_FRAME, &s.world_from_imu))?;
                }
                if let (Some(o), Some(v)) = (gt_odom, s.v_imu_in_world) {
                    w.write(
                        o,
                        t,
                        &msgs::odometry(t, WORLD_FRAME, IMU_FRAME, &s.world_from_imu, &v),
                    )?;
                }
            }
        }
    }
    pb.finish_and_clear();
    w.mcap.finish()?;
    let t_min = ds.imu.first().map_or(0, |m| m.t_ns);
    let t_max = ds
        .imu
        .last()
        .map_or(0, |m| m.t_ns)
        .max(frames.last().map_or(0, |f| f.0));
    let yaml = metadata_yaml(&w.topics, &file_name, t_min, t_max - t_min);
    crate::io::write_atomic(&out.join("metadata.yaml"), yaml.as_bytes())?;
    Ok(())
}

/// rosbag2's `metadata.yaml` (version 5, as ROS 2 Humble writes it).
fn metadata_yaml(topics: &[Topic], file: &str, start_ns: i64, duration_ns: i64) -> String {
    let total: u64 = topics.iter().map(|t| t.count).sum();
    let mut s = format!(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  duration:\n    nanoseconds: {duration_ns}\n  starting_time:\n    nanoseconds_since_epoch: {start_ns}\n  message_count: {total}\n  topics_with_message_count:\n"
    );
    for t in topics {
        let _ = write!(
            s,
            "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles: {:?}\n      message_count: {}\n",
            t.name, t.ty.name, t.qos, t.count
        );
    }
    let _ = write!(
        s,
        "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {file}\n  files:\n    - path: {file}\n      starting_time:\n        nanoseconds_since_epoch: {start_ns}\n      duration:\n        nanoseconds: {duration_ns}\n      message_count: {total}\n"
    );
    s
}
