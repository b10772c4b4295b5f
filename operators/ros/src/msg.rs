//! The ROS message types psi reads and writes, field for field as their `.msg` files define
//! them (CDR and ROS 1 serialization are both positional: names do not travel, order does).
//!
//! ROS 1 and ROS 2 differ in `std_msgs/Header` only (ROS 1 has a sequence number and unsigned
//! seconds), so every message that carries a header is generic over it: [`Header2`] for ROS 2
//! (rosbag2, rmw_zenoh), [`Header1`] for ROS 1 (RealSense `.bag` files).

use serde::{Deserialize, Serialize};

/// What psi needs of a header: its stamp and its frame.
pub trait Header {
    /// The stamp in nanoseconds since the epoch (negative before it, as ROS 2 allows).
    fn stamp_ns(&self) -> i64;
    fn frame_id(&self) -> &str;
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_ns(ns: i64) -> Time {
        Time {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn ns(self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// `std_msgs/msg/Header` (ROS 2).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header2 {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header for Header2 {
    fn stamp_ns(&self) -> i64 {
        self.stamp.ns()
    }
    fn frame_id(&self) -> &str {
        &self.frame_id
    }
}

/// ROS 1's `time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time1 {
    pub secs: u32,
    pub nsecs: u32,
}

/// `std_msgs/Header` (ROS 1).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header1 {
    pub seq: u32,
    pub stamp: Time1,
    pub frame_id: String,
}

impl Header for Header1 {
    fn stamp_ns(&self) -> i64 {
        self.stamp.secs as i64 * 1_000_000_000 + self.stamp.nsecs as i64
    }
    fn frame_id(&self) -> &str {
        &self.frame_id
    }
}

/// A message's header alone: every message below starts with one, so a reader can learn a
/// message's stamp without decoding its pixels.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeaderOnly<H> {
    pub header: H,
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Image<H> {
    pub header: H,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/Image` up to its pixels: what [`crate::wire::Wire::decode_image`] has the
/// serde format decode before it copies the pixel bytes in one piece.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageMeta<H> {
    pub header: H,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
}

/// `sensor_msgs/msg/CompressedImage`: `format` is `jpeg`, `png`, or image_transport's longer
/// forms (`rgb8; jpeg compressed bgr8`, `16UC1; compressedDepth png`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressedImage<H> {
    pub header: H,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`. `k` is the row-major 3×3 intrinsic matrix of the raw image,
/// in OpenCV's convention (pixel centres at integers).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo<H> {
    pub header: H,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Transform`: maps points of the child frame into the parent frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

impl Transform {
    /// The rigid transform, with the quaternion normalised; `None` for a zero or non-finite
    /// quaternion.
    pub fn isometry(&self) -> Option<nalgebra::Isometry3<f64>> {
        let q = self.rotation;
        let t = self.translation;
        let quat = nalgebra::Quaternion::new(q.w, q.x, q.y, q.z);
        let n = quat.norm();
        if !(n > 1e-9) || !n.is_finite() || ![t.x, t.y, t.z].iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(t.x, t.y, t.z),
            nalgebra::UnitQuaternion::from_quaternion(quat),
        ))
    }

    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Transform {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Transform {
            translation: Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        }
    }
}

/// `geometry_msgs/msg/TransformStamped`: `header.frame_id` is the parent, `child_frame_id`
/// the child.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped<H> {
    pub header: H,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` (`tf/tfMessage` in ROS 1, same layout).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage<H> {
    pub transforms: Vec<TransformStamped<H>>,
}

/// `std_msgs/msg/Float32` (RealSense bags keep sensor options, such as the depth unit, in
/// these).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float32 {
    pub data: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

impl Duration {
    /// From seconds (rounded to the nanosecond; negative durations are clamped to 0).
    pub fn from_secs(s: f64) -> Duration {
        let ns = (s.max(0.0) * 1e9).round() as i64;
        Duration {
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    pub fn secs(self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/JointTrajectory`: what a ros2_control `JointTrajectoryController`
/// takes on `~/joint_trajectory` (a zero stamp: start now).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory<H> {
    pub header: H,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}

/// `sensor_msgs/msg/JointState`: the arm's measured joints (the driver's feedback).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState<H> {
    pub header: H,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl JointTrajectory<Header2> {
    /// psi's commanded trajectory as the ROS message (stamp 0: the controller starts it on
    /// arrival; the gripper's events travel separately). Positions and times only: a
    /// `JointTrajectoryController` then interpolates linearly, so the speeds the safety check
    /// bounded per segment are the speeds the arm moves at (with velocities it would fit cubic
    /// splines, whose peaks reach 1.5–2× a segment's mean speed).
    pub fn from_psi(t: &psi_msgs::JointTrajectory) -> JointTrajectory<Header2> {
        JointTrajectory {
            header: Header2::default(),
            joint_names: t.joint_names.clone(),
            points: t
                .points
                .iter()
                .map(|p| JointTrajectoryPoint {
                    positions: p.positions.clone(),
                    velocities: Vec::new(),
                    accelerations: Vec::new(),
                    effort: Vec::new(),
                    time_from_start: Duration::from_secs(p.time_from_start_s),
                })
                .collect(),
        }
    }
}

impl<H> JointState<H> {
    /// The positions in `joints`' order; an error names a joint the message lacks.
    pub fn positions_of(&self, joints: &[String]) -> Result<Vec<f64>, String> {
        joints
            .iter()
            .map(|j| {
                let i = self
                    .name
                    .iter()
                    .position(|n| n == j)
                    .ok_or_else(|| format!("the joint state has no joint `{j}`"))?;
                self.position
                    .get(i)
                    .copied()
                    .ok_or_else(|| format!("the joint state has no position for `{j}`"))
            })
            .collect()
    }
}

/// The message types this crate understands, by their ROS 2 name (`pkg/msg/Type`).
pub mod types {
    pub const IMAGE: &str = "sensor_msgs/msg/Image";
    pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
    pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
    pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
    pub const TRANSFORM: &str = "geometry_msgs/msg/Transform";
    pub const FLOAT32: &str = "std_msgs/msg/Float32";
    pub const JOINT_TRAJECTORY: &str = "trajectory_msgs/msg/JointTrajectory";
    pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

    /// A type's ROS 2 name from either spelling: ROS 1's `sensor_msgs/Image` (and its
    /// `tf/tfMessage`) become `sensor_msgs/msg/Image` (`tf2_msgs/msg/TFMessage`).
    pub fn normalize(name: &str) -> String {
        if name == "tf/tfMessage" {
            return TF_MESSAGE.into();
        }
        match name.split_once('/') {
            Some((pkg, rest)) if !rest.contains('/') => format!("{pkg}/msg/{rest}"),
            _ => name.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_spellings_of_a_type_name_are_one_type() {
        assert_eq!(types::normalize("sensor_msgs/Image"), types::IMAGE);
        assert_eq!(types::normalize("sensor_msgs/msg/Image"), types::IMAGE);
        assert_eq!(types::normalize("tf/tfMessage"), types::TF_MESSAGE);
        assert_eq!(types::normalize("tf2_msgs/TFMessage"), types::TF_MESSAGE);
    }

    #[test]
    fn a_time_round_trips_through_nanoseconds_before_and_after_the_epoch() {
        for ns in [0, 1, 1_700_000_000_123_456_789, -1, -1_500_000_000] {
            let t = Time::from_ns(ns);
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.ns(), ns);
        }
    }

    #[test]
    fn a_zero_quaternion_is_no_transform() {
        let mut t = Transform::default();
        assert!(t.isometry().is_some());
        t.rotation.w = 0.0;
        assert!(t.isometry().is_none());
    }
}
