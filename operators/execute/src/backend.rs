//! Robot backends behind one interface ([`RobotBackend`]): the simulated arm of the Simulate
//! step for evaluation, a dry run that records the commands it would send, and — behind the
//! same trait — drivers for real arms.
//!
//! # Writing a driver for a real arm
//! A driver implements [`RobotBackend`]:
//! * [`RobotBackend::execute`] receives a [`MotionPlan`]: the pre-grasp and grasp TCP poses
//!   and the TCP targets at `plan.fps` ([`MotionPlan::tcp_targets`]). An arm with a Cartesian
//!   interface streams those; one with a joint interface takes the [`Command::MoveJoints`]
//!   that [`joint_commands`] solves (IK seeded by the previous waypoint). It blocks until the
//!   motion ends or fails, and returns what happened ([`Execution`]).
//! * [`RobotBackend::status`] says whether the arm is idle, moving, stopped or at fault.
//! * [`RobotBackend::stop`] halts the arm (called on Ctrl-C and when a run is torn down);
//!   it must be safe to call at any time, from any state.

use std::io::Write;
use std::path::PathBuf;

use nalgebra::Isometry3;
use psi_msgs::Pose;
use psi_robot::Robot;
use psi_robot::ik::{self, StepStats};
use psi_simulate::collision::{upright_cylinder, CollisionWorld, Obstacle};
use psi_simulate::operator::Mode;
use psi_simulate::pair::execute_recorded;
use psi_simulate::physics::{execute_physics, PhysicsSettings};
use psi_simulate::{AnchorGrasp, HeldObject, PairSettings, Trajectory};
use serde::Serialize;

use crate::plan::MotionPlan;

/// What the arm is doing.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "kebab-case")]
pub enum RobotStatus {
    Idle,
    Moving { plan: String },
    Stopped,
    Fault { reason: String },
}

/// One command a backend sends (or would send) to the arm.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "command", rename_all = "kebab-case")]
pub enum Command {
    /// Reach these joint positions at `t_s` from the start of the plan.
    MoveJoints { t_s: f64, joints: Vec<f64> },
    /// Reach this TCP pose (base frame) at `t_s`.
    MoveCartesian { t_s: f64, pose: Pose },
    Gripper { t_s: f64, close: bool },
}

/// What executing a plan did.
#[derive(Clone, Debug, Serialize)]
pub struct Execution {
    /// The arm ran the whole plan.
    pub completed: bool,
    /// The first failure's kind (`unreachable`, `joint-limit`, `collision`) and details.
    pub failure: Option<String>,
    pub reason: Option<String>,
    /// The object's executed poses (base frame) from the grasp on, where the backend knows
    /// them (the simulator does).
    #[serde(skip)]
    pub executed_object: Vec<Isometry3<f64>>,
    /// The joint positions over time, where known (for pictures of the rollout).
    #[serde(skip)]
    pub joints: Vec<(f64, Vec<f64>)>,
    pub commands: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("robot `{robot}`: {reason}")]
    Robot { robot: String, reason: String },
    #[error("command log `{path}`: {source}")]
    Log { path: PathBuf, source: std::io::Error },
    #[error("the arm is stopped: call `stop` was made; start a new backend")]
    Stopped,
}

/// A robot the Execute step drives.
pub trait RobotBackend: Send {
    fn name(&self) -> &str;
    /// Run `plan` to the end or to its first failure.
    fn execute(&mut self, plan: &MotionPlan) -> Result<Execution, BackendError>;
    fn status(&self) -> RobotStatus;
    /// Halt now.
    fn stop(&mut self);
}

fn as_anchor(plan: &MotionPlan) -> AnchorGrasp {
    AnchorGrasp { index: 0, azimuth_rad: 0.0, elevation_rad: 0.0, grasp: plan.grasp.grasp, pregrasp: plan.grasp.pregrasp }
}

/// The simulated arm: the Simulate step's executor (kinematic controller with parry
/// collision checks, or rapier multibody dynamics), the same that labelled the pairs.
pub struct SimulatedRobot {
    robot: Robot,
    world: CollisionWorld,
    mode: Mode,
    settings: PairSettings,
    status: RobotStatus,
}

impl SimulatedRobot {
    pub fn new(robot: Robot, mode: Mode, table_z_m: f64) -> SimulatedRobot {
        let mut world = CollisionWorld::new(&robot, Vec::new());
        world.table_z_m = table_z_m;
        SimulatedRobot { robot, world, mode, settings: PairSettings::default(), status: RobotStatus::Idle }
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }
}

impl RobotBackend for SimulatedRobot {
    fn name(&self) -> &str {
        &self.robot.name
    }

    fn execute(&mut self, plan: &MotionPlan) -> Result<Execution, BackendError> {
        if self.status == RobotStatus::Stopped {
            return Err(BackendError::Stopped);
        }
        if plan.object.len() < 2 || !(plan.fps > 0.0) {
            return Err(BackendError::Robot { robot: self.robot.name.clone(), reason: format!("plan `{}` has {} object poses at {} fps", plan.name, plan.object.len(), plan.fps) });
        }
        self.status = RobotStatus::Moving { plan: plan.name.clone() };
        let world = if plan.obstacles.is_empty() { self.world.clone() } else { self.world.with_obstacles(plan.obstacles.iter().map(Obstacle::from_scene).collect()) };
        let traj = Trajectory { poses: &plan.object, fps: plan.fps };
        let (shape, offset) = upright_cylinder(plan.object_radius_m.max(0.005), (plan.object_height_m / 2.0).max(0.005));
        let held = HeldObject { shape, offset };
        let anchor = as_anchor(plan);
        let (label, executed, joints) = match self.mode {
            Mode::Kinematic => {
                let (l, r) = execute_recorded(&self.robot, &world, &traj, &held, &anchor, None, &self.settings);
                let joints = r.times.iter().copied().zip(r.joints).collect();
                (l, r.executed, joints)
            }
            Mode::Rapier => {
                let (l, e) = execute_physics(&self.robot, &world, &traj, plan.object_radius_m.max(0.005), plan.object_height_m.max(0.01), &held, &anchor, None, &self.settings, &PhysicsSettings::default());
                (l, e, Vec::new())
            }
        };
        self.status = RobotStatus::Idle;
        let commands = joints.len();
        Ok(Execution { completed: label.success, failure: label.failure.as_ref().map(|f| f.kind().to_string()), reason: label.failure.as_ref().map(|f| f.to_string()), executed_object: executed, joints, commands })
    }

    fn status(&self) -> RobotStatus {
        self.status.clone()
    }

    fn stop(&mut self) {
        self.status = RobotStatus::Stopped;
    }
}

/// The joint commands of a plan, by IK (seeded by the previous waypoint): pre-grasp, grasp,
/// close the gripper, then one waypoint per control tick (`tick_s`) along the TCP targets.
/// Stops at the first unreachable pose, returning the commands so far and why.
pub fn joint_commands(robot: &Robot, plan: &MotionPlan, tick_s: f64) -> (Vec<Command>, Option<String>) {
    let mut stats = StepStats::default();
    let mut out = Vec::new();
    let mut seed: Option<Vec<f64>> = None;
    let mut t = 0.0;
    let mut reach = |pose: &Isometry3<f64>, t: f64, out: &mut Vec<Command>, seed: &mut Option<Vec<f64>>| -> Result<(), String> {
        let q = ik::solve(robot, pose, seed.as_deref(), &mut stats).map_err(|u| format!("unreachable at {t:.2} s ({:.3} m, {:.3} rad off)", u.position_m, u.rotation_rad))?;
        out.push(Command::MoveCartesian { t_s: t, pose: Pose::from_isometry(pose) });
        out.push(Command::MoveJoints { t_s: t, joints: q.clone() });
        *seed = Some(q);
        Ok(())
    };
    if let Err(e) = reach(&plan.grasp.pregrasp, t, &mut out, &mut seed) {
        return (out, Some(format!("pre-grasp {e}")));
    }
    t += 1.0;
    if let Err(e) = reach(&plan.grasp.grasp, t, &mut out, &mut seed) {
        return (out, Some(format!("grasp {e}")));
    }
    out.push(Command::Gripper { t_s: t, close: true });
    let g = plan.grasp_transform();
    let traj = Trajectory { poses: &plan.object, fps: plan.fps };
    let ticks = (traj.duration_s() / tick_s).ceil() as usize;
    for k in 1..=ticks {
        let s = (k as f64 * tick_s).min(traj.duration_s());
        if let Err(e) = reach(&(traj.at(s) * g), t + s, &mut out, &mut seed) {
            return (out, Some(format!("trajectory {e}")));
        }
    }
    (out, None)
}

/// Records the commands it would send (IK joint waypoints and Cartesian targets), to memory
/// and, if given a path, as JSON lines (one object per command, after a `plan` line).
pub struct DryRun {
    robot: Robot,
    log: Option<PathBuf>,
    pub commands: Vec<Command>,
    status: RobotStatus,
    pub tick_s: f64,
}

impl DryRun {
    pub fn new(robot: Robot, log: Option<PathBuf>) -> DryRun {
        DryRun { robot, log, commands: Vec::new(), status: RobotStatus::Idle, tick_s: 0.05 }
    }
}

impl RobotBackend for DryRun {
    fn name(&self) -> &str {
        "dry-run"
    }

    fn execute(&mut self, plan: &MotionPlan) -> Result<Execution, BackendError> {
        if self.status == RobotStatus::Stopped {
            return Err(BackendError::Stopped);
        }
        let (commands, failure) = joint_commands(&self.robot, plan, self.tick_s);
        if let Some(path) = &self.log {
            let err = |source| BackendError::Log { path: path.clone(), source };
            let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(err)?;
            let head = serde_json::json!({"plan": plan.name, "task": plan.task, "robot": self.robot.name, "grasp_source": plan.grasp.source, "failure": failure});
            writeln!(f, "{head}").map_err(err)?;
            for c in &commands {
                writeln!(f, "{}", serde_json::to_string(c).unwrap_or_default()).map_err(err)?;
            }
        }
        let n = commands.len();
        self.commands.extend(commands);
        Ok(Execution { completed: failure.is_none(), failure: failure.as_ref().map(|_| "unreachable".to_string()), reason: failure, executed_object: Vec::new(), joints: Vec::new(), commands: n })
    }

    fn status(&self) -> RobotStatus {
        self.status.clone()
    }

    fn stop(&mut self) {
        self.status = RobotStatus::Stopped;
    }
}
