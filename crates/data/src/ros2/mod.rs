//! ROS 2 logs in and out: MCAP files (the rosbag2 default) with CDR-encoded messages of
//! `sensor_msgs/msg/JointState`, `nav_msgs/msg/Odometry`, `geometry_msgs/msg/WrenchStamped`,
//! `tf2_msgs/msg/TFMessage` and `std_msgs/msg/String`, decoded by hand (docs/dataset.md,
//! "ROS 2 logs (MCAP)").

mod cdr;
mod export;
mod import;
mod mapping;
mod msgs;

pub use export::{export_mcap, McapExportReport};
pub use import::{import_mcap, McapImport};
pub use mapping::{MappingEntry, McapMapping};
