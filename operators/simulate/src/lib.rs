//! `psi-simulate`: PSI's Simulate step (paper §3.3, §4.1). Each demonstrated object trajectory
//! is paired with K anchor grasps; every pair runs on the simulated arm of [`psi_sim`] (IK to
//! the pre-grasp, straight in, rigid attachment, the waypoint controller along the
//! trajectory, collisions checked by parry, the task's criterion at the end); each pair gets a
//! label (success, or the first failure and its reason). A trajectory whose K pairs all fail
//! is discarded. [`operator`] holds `simulate.label` and `perceive.oracle`.
//!
//! The simulator itself is `psi-sim`, re-exported here: Execute runs on the same arm without
//! depending on this stage.

pub use psi_sim::{
    AnchorGrasp, AnchorGrid, Failure, HeldObject, PairLabel, PairSettings, TaskCriterion,
    Trajectory, anchors, collision, criteria, execute, hull, pair, physics, rollout,
};
pub mod operator;
