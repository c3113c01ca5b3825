//! ROS 2 bags out: `testbed export --format ros2` writes a rosbag2 folder
//! (`metadata.yaml` and one MCAP file, via the `mcap` crate) that
//! `ros2 bag play` replays into a ROS 2 VIO.
//!
//! * [`cdr`]: the CDR encoding of ROS 2 messages.
//! * [`msgs`]: `sensor_msgs/Imu`, `Image`, `CameraInfo`,
//!   `geometry_msgs/PoseStamped`, `nav_msgs/Odometry`, `tf2_msgs/TFMessage`
//!   and their `ros2msg` schemas.
//! * [`bag`]: [`write_bag`], the bag of a dataset folder: topics `/imu0`,
//!   `/cam{i}/image_raw`, `/cam{i}/camera_info` (what OpenVINS's and
//!   VINS-Fusion's EuRoC configurations subscribe to), the ground truth on
//!   `/groundtruth/pose` and `/groundtruth/odometry`, the camera extrinsics
//!   `imu0 → cam{i}` on `/tf_static`; stamps on the dataset's clock.
//!
//! `export --format ros2` renders the scenario's EuRoC export first
//! (`ros2/euroc/` beside the bag is not kept: the bag is made from a
//! temporary copy), so the bag's messages are the EuRoC export's values.

pub mod bag;
pub mod cdr;
pub mod msgs;

pub use bag::write_bag;
