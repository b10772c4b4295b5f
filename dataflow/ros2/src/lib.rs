//! `psi-ros2`: ROS 2 over zenoh, as `rmw_zenoh_cpp` does it, without linking ROS.
//!
//! * [`names`]: rmw_zenoh's data keys (`<domain>/<topic>/<type>/<hash>`), liveliness tokens
//!   (`@ros2_lv/…`, so `ros2 node list` and `ros2 topic list` see psi's nodes), type names and
//!   RIHS01 type hashes, QoS strings, entity GIDs.
//! * [`attachment`]: the 33-byte attachment every sample carries (sequence, source timestamp,
//!   GID).
//! * [`node`]: a node on a zenoh session — publishers and subscriptions of CDR messages.
//! * [`arm`] and [`operator`]: the arm driver (`ros2.arm`, `psi robot send`): commanded joint
//!   trajectories to a ros2_control `JointTrajectoryController`, joint states back, stopping on
//!   stale feedback or tracking error.
//! * [`camera`]: `ros2.camera`, episodes from a live camera's color, aligned depth and camera
//!   info topics.
//!
//! It sits beside `psi-zenoh` on the transport side: the operator crates stay zenoh-free, and
//! the messages themselves (CDR, the ROS types) are `psi-ros`'s. Why `xxhash-rust`: rmw_zenoh's
//! GIDs are XXH3-128 hashes of the entity's token, and it is the maintained pure-Rust XXH3.

pub mod arm;
pub mod attachment;
pub mod camera;
pub mod names;
pub mod node;
pub mod operator;

pub use arm::{Arm, ArmConfig, Outcome};
pub use node::{NodeConfig, Ros2Error, Ros2Node};
pub use operator::register;
