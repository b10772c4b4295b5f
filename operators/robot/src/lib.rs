//! `psi-robot`: the robot arms PSI simulates, and their kinematics.
//!
//! * [`model`] — a robot from `robots/<name>/robot.urdf` (read with `urdf-rs`) and
//!   `robot.yaml`: the chain from base to TCP, joint limits, collision primitives;
//!   malformed descriptions are errors naming the file and the element.
//! * [`kinematics`] — forward kinematics (joint, link, flange and TCP poses) and the
//!   geometric Jacobian.
//! * [`ik`] — the waypoint controller (damped least squares, a clarabel QP only when joint
//!   position or velocity limits bind) and inverse kinematics built on it.
//!
//! All math is nalgebra `f64`; conversion to parry/rapier's glam types happens at one
//! boundary in the simulator.
//!
//! ```
//! let robot = psi_robot::Robot::load("panda").unwrap();
//! let tcp = robot.tcp_pose(robot.home());
//! let q = psi_robot::ik::solve(&robot, &tcp, None, &mut Default::default()).unwrap();
//! assert!((robot.tcp_pose(&q).translation.vector - tcp.translation.vector).norm() < 1e-4);
//! ```

pub mod ik;
pub mod kinematics;
pub mod model;
mod shipped_meshes;

pub use model::{ROBOTS, Robot, RobotConfig, RobotError, Shape};
