//! `psi-execute`: PSI's Execute step (paper §3.5) and the simulated evaluation (§4).
//!
//! At test time the policy has predicted, for one observation, the object's 16-waypoint
//! trajectory and K anchor-grasp success probabilities. Execute then
//! 1. takes stable candidate grasps from a grasp generator ([`grasps`]: the paper's
//!    heuristics per object, an antipodal sampler for any other, or an external generator);
//! 2. gives each candidate the score of its nearest anchor in rotation and picks the best
//!    ([`select`]; the naive baseline picks at random);
//! 3. turns the predicted object trajectory into end-effector targets (object pose × grasp
//!    transform, [`plan`]) and runs them on a robot ([`backend`]: the simulated arm, a dry run
//!    that records commands, or a real arm's driver behind the same trait).
//!
//! [`evaluate`] is one trial of the paper's proxy evaluation: execution in simulation, judged
//! by the task criterion against the held-out demonstration; [`trials`] runs a stream of them
//! (`execute.trials`, fed by `psi-eval`'s plan).
//!
//! ```no_run
//! use psi_execute::backend::{RobotBackend, SimulatedRobot};
//! use psi_execute::evaluate::{run_trial, Observation, TrialSettings};
//! # fn demo(prediction: &psi_msgs::PolicyPrediction, demo: &psi_msgs::ObjectTrajectory) -> Result<(), Box<dyn std::error::Error>> {
//! let robot = psi_robot::Robot::load("xarm7")?;
//! let mut arm = SimulatedRobot::new(robot, Default::default(), 0.0);
//! let obs = Observation { prediction, centre: nalgebra::Point3::new(0.45, 0.0, 0.06), object_radius_m: 0.033, object_height_m: 0.22, cloud: &[], camera: nalgebra::Point3::new(0.0, 0.0, 0.8), object: Some("bottle") };
//! let criterion = psi_sim::TaskCriterion::shipped("pick-place")?;
//! let r = run_trial(&mut arm, &obs, demo, Some(&criterion), &TrialSettings::default(), None)?;
//! println!("{}: {}", r.trial.name, if r.trial.success { "success" } else { "failure" });
//! # Ok(()) }
//! ```

pub mod backend;
pub mod evaluate;
pub mod grasps;
pub mod operator;
pub mod plan;
pub mod safety;
pub mod select;
pub mod trials;
