//! What the Execute step commands a real arm: a joint trajectory and its gripper events.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One point of a joint trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JointTrajectoryPoint {
    /// Joint positions (rad, m), in `joint_names`' order.
    pub positions: Vec<f64>,
    /// Joint velocities at the point (finite differences of the positions; 0 at the ends).
    pub velocities: Vec<f64>,
    /// Seconds from the start of the trajectory.
    pub time_from_start_s: f64,
}

/// Open or close the gripper at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GripperCommand {
    pub time_from_start_s: f64,
    pub close: bool,
}

/// The motion `execute.robot` commands for one episode: the IK of the planned end-effector
/// targets, checked against the arm's position and velocity limits (and slowed to them when
/// `time_scale` > 1). What a ros2_control `JointTrajectoryController` takes, with the
/// gripper's events beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JointTrajectory {
    pub episode: u32,
    pub name: String,
    pub robot: String,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
    pub gripper: Vec<GripperCommand>,
    /// How much slower than planned the safety check made it (1: as planned).
    pub time_scale: f64,
    /// Whether the graph allows a driver to move the arm with it (`armed: true`); a driver
    /// given an unarmed trajectory only logs it.
    pub armed: bool,
}

crate::json_payload!(JointTrajectory, "psi.msgs.JointTrajectory");
