//! The Perceive step's output: the object's tracked pose through an episode.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::Pose;

/// What happened to one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FrameStatus {
    /// Registered to the previous tracked frame.
    Tracked,
    /// Too few object points (occlusion, blur): the pose is held from the previous frame.
    Skipped,
    /// The registration moved the centre or turned the object more than a hand can between
    /// two frames: the previous step was repeated instead.
    RejectedJump,
}

/// One frame of a tracked trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrackedFrame {
    pub frame: u32,
    /// Seconds since frame 0 (frame / fps).
    pub time_s: f64,
    pub status: FrameStatus,
    /// The object frame in the camera frame: origin at u at frame 0, orientation equal to the
    /// camera's at frame 0, moved with the object since.
    pub pose_camera: Pose,
    /// The same object frame expressed in the robot base frame (orientation equal to the
    /// base's at frame 0), where the camera-to-base transform is known.
    pub pose_base: Option<Pose>,
    /// The registration's inlier share (0 where not registered).
    pub fitness: f64,
    /// The registration's inlier RMS distance, metres (0 where not registered).
    pub inlier_rmse_m: f64,
    /// Object points used (after erosion and outlier removal).
    pub points: u32,
}

/// The object's trajectory through one episode, as the tracker saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectTrack {
    pub episode: u32,
    pub name: String,
    pub task: Option<String>,
    /// `icp` (model-free) or `model` (model-based).
    pub method: String,
    pub fps: f64,
    /// The object centre u in the camera frame (frame 0), metres.
    pub center_camera_m: [f64; 3],
    /// u in the robot base frame, where known.
    pub center_base_m: Option<[f64; 3]>,
    pub frames: Vec<TrackedFrame>,
    /// Registration edges the pose graph used, and how many it dropped as outliers.
    pub loop_edges: u32,
    pub pruned_edges: u32,
    /// Quality warnings (`few-tracked-frames`, `many-rejected-jumps`, `no-base-frame`, …).
    pub flags: Vec<String>,
}

crate::json_payload!(ObjectTrack, "psi.msgs.ObjectTrack");

impl ObjectTrack {
    /// The number of frames with `status`.
    pub fn count(&self, status: FrameStatus) -> usize {
        self.frames.iter().filter(|f| f.status == status).count()
    }
}
