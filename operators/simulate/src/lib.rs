//! `psi-simulate`: PSI's Simulate step (paper §3.3, §4.1). Each demonstrated object trajectory
//! is paired with K anchor grasps ([`anchors`]); every pair runs on a simulated arm
//! ([`pair`]: IK to the pre-grasp, straight in, rigid attachment, the waypoint controller
//! along the trajectory) with collisions checked by parry ([`collision`]) and the task's
//! criterion ([`criteria`]) at the end; each pair gets a label (success, or the first failure
//! and its reason). A trajectory whose K pairs all fail is discarded.

pub mod anchors;
pub mod collision;
pub mod criteria;
pub mod pair;
pub mod physics;

pub use anchors::{AnchorGrasp, AnchorGrid};
pub use criteria::TaskCriterion;
pub use pair::{Failure, HeldObject, PairLabel, PairSettings, Trajectory, execute};
pub mod operator;
pub mod rollout;
