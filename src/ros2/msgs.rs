//! The ROS 2 messages of the bag, CDR-encoded ([`super::cdr`]), and their
//! `ros2msg` schemas (the definition, then every nested type after a line of
//! 80 `=` and `MSG: pkg/Type`, as rosbag2's MCAP storage writes them). The
//! field lists are those of the ROS 2 interface packages (`std_msgs`,
//! `builtin_interfaces`, `geometry_msgs`, `sensor_msgs`, `nav_msgs`,
//! `tf2_msgs`), comments and constants left out.

use nalgebra::{Isometry3, Vector3};

use super::cdr::CdrWriter;

const SEP: &str =
    "================================================================================\n";

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const TWIST: &str = "Vector3 linear\nVector3 angular\n";
const TRANSFORM: &str = "Vector3 translation\nQuaternion rotation\n";

fn schema(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, def) in deps {
        s.push_str(SEP);
        s.push_str(&format!("MSG: {name}\n{def}"));
    }
    s
}

/// A message type: its ROS 2 name and `ros2msg` schema.
pub struct MsgType {
    /// `pkg/msg/Type`.
    pub name: &'static str,
    /// The schema text.
    pub schema: String,
}

/// `sensor_msgs/msg/Imu`.
pub fn imu_type() -> MsgType {
    MsgType {
        name: "sensor_msgs/msg/Imu",
        schema: schema(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
                ("geometry_msgs/Quaternion", QUATERNION),
                ("geometry_msgs/Vector3", VECTOR3),
            ],
        ),
    }
}

/// `sensor_msgs/msg/Image`.
pub fn image_type() -> MsgType {
    MsgType {
        name: "sensor_msgs/msg/Image",
        schema: schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
            ],
        ),
    }
}

/// `sensor_msgs/msg/CameraInfo`.
pub fn camera_info_type() -> MsgType {
    MsgType {
        name: "sensor_msgs/msg/CameraInfo",
        schema: schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
            &[
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
                (
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ),
            ],
        ),
    }
}

/// `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped_type() -> MsgType {
    MsgType {
        name: "geometry_msgs/msg/PoseStamped",
        schema: schema(
            "std_msgs/Header header\nPose pose\n",
            &[
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
                ("geometry_msgs/Pose", POSE),
                ("geometry_msgs/Point", POINT),
                ("geometry_msgs/Quaternion", QUATERNION),
            ],
        ),
    }
}

/// `nav_msgs/msg/Odometry`.
pub fn odometry_type() -> MsgType {
    MsgType {
        name: "nav_msgs/msg/Odometry",
        schema: schema(
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            &[
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
                (
                    "geometry_msgs/PoseWithCovariance",
                    "Pose pose\nfloat64[36] covariance\n",
                ),
                ("geometry_msgs/Pose", POSE),
                ("geometry_msgs/Point", POINT),
                ("geometry_msgs/Quaternion", QUATERNION),
                (
                    "geometry_msgs/TwistWithCovariance",
                    "Twist twist\nfloat64[36] covariance\n",
                ),
                ("geometry_msgs/Twist", TWIST),
                ("geometry_msgs/Vector3", VECTOR3),
            ],
        ),
    }
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message_type() -> MsgType {
    MsgType {
        name: "tf2_msgs/msg/TFMessage",
        schema: schema(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                (
                    "geometry_msgs/TransformStamped",
                    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                ),
                ("std_msgs/Header", HEADER),
                ("builtin_interfaces/Time", TIME),
                ("geometry_msgs/Transform", TRANSFORM),
                ("geometry_msgs/Vector3", VECTOR3),
                ("geometry_msgs/Quaternion", QUATERNION),
            ],
        ),
    }
}

fn header(w: &mut CdrWriter, t_ns: i64, frame_id: &str) {
    w.i32(t_ns.div_euclid(1_000_000_000) as i32)
        .u32(t_ns.rem_euclid(1_000_000_000) as u32)
        .string(frame_id);
}

fn vector3(w: &mut CdrWriter, v: &Vector3<f64>) {
    w.f64(v.x).f64(v.y).f64(v.z);
}

fn pose(w: &mut CdrWriter, p: &Isometry3<f64>) {
    vector3(w, &p.translation.vector);
    let q = p.rotation.quaternion();
    w.f64(q.i).f64(q.j).f64(q.k).f64(q.w);
}

fn diag3(v: f64) -> [f64; 9] {
    [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]
}

/// An IMU sample: no orientation (`covariance[0] = −1`, the ROS convention),
/// the discrete white-noise variances on the diagonals.
pub fn imu(
    t_ns: i64,
    frame_id: &str,
    gyro: &Vector3<f64>,
    accel: &Vector3<f64>,
    var_gyro: f64,
    var_accel: f64,
) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, t_ns, frame_id);
    w.f64(0.0).f64(0.0).f64(0.0).f64(1.0);
    let mut no_orientation = [0.0; 9];
    no_orientation[0] = -1.0;
    w.f64_array(&no_orientation);
    vector3(&mut w, gyro);
    w.f64_array(&diag3(var_gyro));
    vector3(&mut w, accel);
    w.f64_array(&diag3(var_accel));
    w.finish()
}

/// An 8-bit gray image (`mono8`).
pub fn image(t_ns: i64, frame_id: &str, width: u32, height: u32, data: &[u8]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, t_ns, frame_id);
    w.u32(height)
        .u32(width)
        .string("mono8")
        .u8(0)
        .u32(width)
        .bytes(data);
    w.finish()
}

/// A camera's calibration: `plumb_bob` (radtan, `d = [k1, k2, p1, p2, 0]`)
/// or `equidistant` (`d = [k1, k2, k3, k4]`), unrectified (`r` identity,
/// `p = [K | 0]`).
pub fn camera_info(t_ns: i64, frame_id: &str, c: &estimator::CameraCalibration) -> Vec<u8> {
    let [fx, fy, cx, cy] = c.intrinsics;
    let (model, d) = match c.distortion {
        estimator::Distortion::Radtan { k1, k2, p1, p2 } => {
            ("plumb_bob", vec![k1, k2, p1, p2, 0.0])
        }
        estimator::Distortion::Equidistant { k1, k2, k3, k4 } => {
            ("equidistant", vec![k1, k2, k3, k4])
        }
    };
    let mut w = CdrWriter::new();
    header(&mut w, t_ns, frame_id);
    w.u32(c.height).u32(c.width).string(model).f64_seq(&d);
    w.f64_array(&[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]);
    w.f64_array(&diag3(1.0));
    w.f64_array(&[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]);
    w.u32(0).u32(0);
    w.u32(0).u32(0).u32(0).u32(0).u8(0);
    w.finish()
}

/// A ground-truth pose.
pub fn pose_stamped(t_ns: i64, frame_id: &str, world_from_imu: &Isometry3<f64>) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, t_ns, frame_id);
    pose(&mut w, world_from_imu);
    w.finish()
}

/// A ground-truth pose with velocity: the twist in the child (IMU) frame,
/// as `nav_msgs/Odometry` has it; angular velocity not given (zeros,
/// covariance −1 on its diagonal), covariances otherwise zero (exact truth).
pub fn odometry(
    t_ns: i64,
    frame_id: &str,
    child: &str,
    world_from_imu: &Isometry3<f64>,
    v_in_world: &Vector3<f64>,
) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, t_ns, frame_id);
    w.string(child);
    pose(&mut w, world_from_imu);
    w.f64_array(&[0.0; 36]);
    vector3(
        &mut w,
        &world_from_imu.rotation.inverse_transform_vector(v_in_world),
    );
    vector3(&mut w, &Vector3::zeros());
    let mut cov = [0.0; 36];
    for k in 3..6 {
        cov[k * 6 + k] = -1.0;
    }
    w.f64_array(&cov);
    w.finish()
}

/// `/tf_static`: `parent_from_child` for every `(parent, child, transform)`.
pub fn tf_message(t_ns: i64, transforms: &[(String, String, Isometry3<f64>)]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(transforms.len() as u32);
    for (parent, child, t) in transforms {
        header(&mut w, t_ns, parent);
        w.string(child);
        pose(&mut w, t);
    }
    w.finish()
}
