//! `psi-sim`: the simulated arm that both Simulate and Execute run on. One implementation of
//! "run this grasp and this object motion on this arm, and say what happened":
//!
//! * [`anchors`] — the K anchor grasps around the object's centre u (paper §3.3), whose
//!   success the pair labels record and the policy learns to predict;
//! * [`pair`] — one pair on the kinematic arm: IK to the pre-grasp, straight in, rigid
//!   attachment, the waypoint controller along the trajectory, collisions checked with parry
//!   ([`collision`]: the arm's link primitives, the held object, table and obstacles);
//! * [`physics`] — the same pair on a rapier multibody with joint motors and gravity;
//! * [`criteria`] — each task's success criterion, comparing the executed object motion with
//!   the demonstration (the shipped `configs/tasks/*.yaml` are built into the binary);
//! * [`rollout`] — a pair's rollout as Foxglove scene and transform messages.
//!
//! Simulate (`psi-simulate`) labels every (trajectory, anchor) pair with it; Execute
//! (`psi-execute`) runs a chosen grasp with a predicted motion on it. Neither stage imports the
//! other: both stand on this crate and on `psi-robot`.

pub mod anchors;
pub mod collision;
pub mod criteria;
pub mod hull;
pub mod pair;
pub mod physics;
pub mod rollout;

pub use anchors::{AnchorGrasp, AnchorGrid};
pub use criteria::TaskCriterion;
pub use pair::{Failure, HeldObject, PairLabel, PairSettings, Trajectory, execute};

use serde::Deserialize;

/// How a pair is executed.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    Deserialize,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The arm follows the controller exactly; collisions checked with parry (milliseconds).
    #[default]
    Kinematic,
    /// The arm is a rapier multibody driven by joint motors, with gravity; contacts with the
    /// table are failures (tens of milliseconds).
    Rapier,
}
