//! `psi-ros`: ROS recordings in, as psi episodes.
//!
//! A lab that records its demonstrations the usual way — the RealSense ROS 2 wrapper into a
//! rosbag2, or RealSense Viewer / `rs-record` into a `.bag` — brings them to psi here:
//!
//! * [`bag`]: bag files front to back — rosbag2 with MCAP storage and ROS 1 bags (bz2/lz4
//!   chunks), the format told by the first bytes, a file cut short read up to the damage —
//!   or, for an MCAP file with a complete index, only the messages a reader asks for.
//! * [`msg`] and [`wire`]: the ROS messages psi reads (`sensor_msgs` Image, CompressedImage,
//!   CameraInfo; `tf2_msgs/TFMessage`; RealSense's extrinsics and depth unit), in both wire
//!   formats: CDR (ROS 2) and ROS 1's.
//! * [`import`]: color and depth paired by stamp, depth in millimetres (registered into the
//!   color camera when it comes from another one), intrinsics from camera info, the camera's
//!   pose from config or tf, cut into episodes — written as episode folders
//!   ([`import::import_folders`], `psi demo import`) or streamed by the `capture.rosbag` source
//!   ([`operator`]).
//!
//! ```no_run
//! use psi_ros::import::{ImportConfig, Survey, import_folders};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let config: ImportConfig = serde_json::from_value(serde_json::json!({
//!     "path": "demo.mcap", "task": "pour", "base_frame": "base_link"
//! }))?;
//! let survey = Survey::of(&config)?; // every problem is found here, before any writing
//! for (info, _) in &survey.episodes {
//!     println!("{}: {} frames at {:.1} fps", info.name, info.frames, info.fps);
//! }
//! import_folders(&survey, "episodes".as_ref(), &mut |_, _| {})?;
//! # Ok(()) }
//! ```
//!
//! Why these crates: `cdr-encoding` (RustDDS's) and `serde_rosmsg` (rosrust's) are serde
//! formats, so each message is one `#[derive]`d struct read by both; `rosbag` reads ROS 1
//! bags with their compressed chunks; `mcap` is the format's reference implementation.

pub mod bag;
pub mod convert;
pub mod import;
mod mcap_index;
pub mod msg;
pub mod operator;
pub mod wire;

pub use bag::{Bag, BagError, Format};
pub use import::{ImportConfig, ImportError, Survey};
pub use operator::register;
