//! layerguard-ros2: ROS 2 message types in CDR, so ROS tools (RViz2, Foxglove, Lichtblick,
//! rosbag2 readers) read what layerguard records and publishes.
//!
//! Layout:
//! - [`cdr`]: the CDR (XCDR1, little-endian) writer.
//! - [`msgs`]: the ROS 2 types used (PointCloud2, MarkerArray, PoseStamped, TFMessage,
//!   String): their `.msg` schemas and encoders.
//! - [`from_wire`]: layerguard's messages as those types, in metres and ROS's frames and
//!   topic names.
//!
//! Written by hand rather than through a ROS 2 client library: the encoding is small and
//! fixed, and this keeps ROS itself off the build.

pub mod cdr;
pub mod from_wire;
pub mod msgs;

pub use from_wire::{RosMessage, ros_cell, ros_topic, to_ros};
pub use msgs::RosType;
