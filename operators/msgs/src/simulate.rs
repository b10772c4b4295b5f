//! The Simulate step's messages: object trajectories in, pair labels out.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::{Pose, SceneObstacle};

/// The manipulated object's trajectory through one demonstration, in the robot base frame.
/// The object frame is centred on u: its origin at frame 0 is the object centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectTrajectory {
    pub episode: u32,
    pub name: String,
    pub task: Option<String>,
    pub fps: f64,
    /// One pose per frame (base frame).
    pub poses: Vec<Pose>,
    /// The object's collision size: an upright cylinder in the object frame, centred.
    pub object_radius_m: f64,
    pub object_height_m: f64,
    /// What produced it (`ground-truth`, `icp`, `model`).
    pub source: String,
    /// The scene's other objects (robot base frame), where known: obstacles for the arm.
    #[serde(default)]
    pub obstacles: Vec<SceneObstacle>,
}

crate::json_payload!(ObjectTrajectory, "psi.msgs.ObjectTrajectory");

/// The label of one (trajectory, anchor grasp) pair.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairLabel {
    pub anchor: u32,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub success: bool,
    /// The first failure's kind: `unreachable`, `joint-limit`, `collision`, `criterion`.
    pub failure: Option<String>,
    /// What exactly failed (phase, time, link and obstacle, criterion's numbers).
    pub reason: Option<String>,
}

/// All K labels of one trajectory, and whether it is kept (some grasp performs it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairLabels {
    pub episode: u32,
    pub name: String,
    pub task: Option<String>,
    pub robot: String,
    pub labels: Vec<PairLabel>,
    pub kept: bool,
}

crate::json_payload!(PairLabels, "psi.msgs.PairLabels");
