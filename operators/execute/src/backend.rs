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
use psi_sim::Mode;
use psi_sim::collision::{CollisionWorld, Obstacle, upright_cylinder};
use psi_sim::pair::execute_recorded;
use psi_sim::physics::{PhysicsSettings, execute_physics};
use psi_sim::{AnchorGrasp, HeldObject, PairSettings, Trajectory};
use serde::{Deserialize, Serialize};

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
    MoveJoints {
        t_s: f64,
        joints: Vec<f64>,
    },
    /// Reach this TCP pose (base frame) at `t_s`.
    MoveCartesian {
        t_s: f64,
        pose: Pose,
    },
    Gripper {
        t_s: f64,
        close: bool,
    },
}

/// What executing a plan did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Execution {
    /// The arm ran the whole plan.
    pub completed: bool,
    /// The first failure's kind (`unreachable`, `joint-limit`, `collision`) and details.
    pub failure: Option<String>,
    pub reason: Option<String>,
    /// The object's executed poses (base frame) from the grasp on, where the backend knows
    /// them (the simulator does).
    #[serde(skip, default)]
    pub executed_object: Vec<Isometry3<f64>>,
    /// The joint positions over time, where known (for pictures of the rollout).
    #[serde(skip, default)]
    pub joints: Vec<(f64, Vec<f64>)>,
    pub commands: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("robot `{robot}`: {reason}")]
    Robot { robot: String, reason: String },
    #[error("command log `{path}`: {source}")]
    Log {
        path: PathBuf,
        source: std::io::Error,
    },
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
    /// Whether the arm can reach a grasp (its pre-grasp and grasp poses have IK solutions):
    /// candidates it cannot reach are dropped before selection. Unknown: true.
    fn reachable(&self, _grasp: &crate::grasps::GraspCandidate) -> bool {
        true
    }
}

/// IK reachability of a candidate's pre-grasp and grasp.
pub fn ik_reachable(robot: &Robot, g: &crate::grasps::GraspCandidate) -> bool {
    let mut stats = StepStats::default();
    match ik::solve(robot, &g.pregrasp, None, &mut stats) {
        Ok(q) => ik::solve(robot, &g.grasp, Some(&q), &mut stats).is_ok(),
        Err(_) => false,
    }
}

fn as_anchor(plan: &MotionPlan) -> AnchorGrasp {
    AnchorGrasp {
        index: 0,
        azimuth_rad: 0.0,
        elevation_rad: 0.0,
        grasp: plan.grasp.grasp,
        pregrasp: plan.grasp.pregrasp,
    }
}

/// Test-time simulation: a plan run in Simulate's own pair simulation before the robot runs
/// it — the labels' settings (the kinematic controller at the plan's pace, finishing late
/// where it falls behind, every tick collision-checked), judged by the task criterion against
/// the plan's own object motion. Whatever the backend (a simulated or a real arm), the
/// rehearsal is psi-sim.
#[derive(Clone)]
pub struct Rehearsal {
    robot: Robot,
    world: CollisionWorld,
    settings: PairSettings,
}

impl Rehearsal {
    pub fn new(robot: Robot, table_z_m: f64) -> Rehearsal {
        let mut world = CollisionWorld::new(&robot, Vec::new());
        world.table_z_m = table_z_m;
        Rehearsal {
            robot,
            world,
            settings: PairSettings::default(),
        }
    }

    /// Whether `plan` succeeds in simulation (a malformed plan does not).
    pub fn succeeds(&self, plan: &MotionPlan, criterion: Option<&psi_sim::TaskCriterion>) -> bool {
        if plan.object.len() < 2 || !(plan.fps > 0.0) {
            return false;
        }
        let (world, held) = scene_of(&self.world, plan);
        let traj = Trajectory {
            poses: &plan.object,
            fps: plan.fps,
        };
        let (label, _) = execute_recorded(
            &self.robot,
            &world,
            &traj,
            &held,
            &as_anchor(plan),
            criterion,
            &self.settings,
        );
        label.success
    }
}

/// The plan's scene in `world` (its obstacles added) and the held object's collision shape.
fn scene_of(world: &CollisionWorld, plan: &MotionPlan) -> (CollisionWorld, HeldObject) {
    let world = if plan.obstacles.is_empty() {
        world.clone()
    } else {
        world.with_obstacles(plan.obstacles.iter().map(Obstacle::from_scene).collect())
    };
    let (shape, offset) = upright_cylinder(
        plan.object_radius_m.max(0.005),
        (plan.object_height_m / 2.0).max(0.005),
    );
    (world, HeldObject { shape, offset })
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
        // Simulate's settings (a waypoint controller that falls behind finishes late, up to
        // half the motion's duration again), and a lost target's report says whether any
        // posture reaches it.
        let settings = PairSettings {
            explain_unreachable: true,
            ..PairSettings::default()
        };
        SimulatedRobot {
            robot,
            world,
            mode,
            settings,
            status: RobotStatus::Idle,
        }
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
            return Err(BackendError::Robot {
                robot: self.robot.name.clone(),
                reason: format!(
                    "plan `{}` has {} object poses at {} fps",
                    plan.name,
                    plan.object.len(),
                    plan.fps
                ),
            });
        }
        self.status = RobotStatus::Moving {
            plan: plan.name.clone(),
        };
        let (world, held) = scene_of(&self.world, plan);
        let traj = Trajectory {
            poses: &plan.object,
            fps: plan.fps,
        };
        let anchor = as_anchor(plan);
        let (label, executed, joints) = match self.mode {
            Mode::Kinematic => {
                let (l, r) = execute_recorded(
                    &self.robot,
                    &world,
                    &traj,
                    &held,
                    &anchor,
                    None,
                    &self.settings,
                );
                let joints = r.times.iter().copied().zip(r.joints).collect();
                (l, r.executed, joints)
            }
            Mode::Rapier => {
                let (l, e) = execute_physics(
                    &self.robot,
                    &world,
                    &traj,
                    plan.object_radius_m.max(0.005),
                    plan.object_height_m.max(0.01),
                    &held,
                    &anchor,
                    None,
                    &self.settings,
                    &PhysicsSettings::default(),
                );
                (l, e, Vec::new())
            }
        };
        self.status = RobotStatus::Idle;
        let commands = joints.len();
        Ok(Execution {
            completed: label.success,
            failure: label.failure.as_ref().map(|f| f.kind().to_string()),
            reason: label.failure.as_ref().map(|f| f.to_string()),
            executed_object: executed,
            joints,
            commands,
        })
    }

    fn status(&self) -> RobotStatus {
        self.status.clone()
    }

    fn stop(&mut self) {
        self.status = RobotStatus::Stopped;
    }

    fn reachable(&self, g: &crate::grasps::GraspCandidate) -> bool {
        ik_reachable(&self.robot, g)
    }
}

/// The joint commands of a plan, by IK (seeded by the previous waypoint): pre-grasp, grasp,
/// close the gripper, then one waypoint per control tick (`tick_s`) along the TCP targets.
/// Stops at the first unreachable pose, returning the commands so far and why.
pub fn joint_commands(
    robot: &Robot,
    plan: &MotionPlan,
    tick_s: f64,
) -> (Vec<Command>, Option<String>) {
    let mut stats = StepStats::default();
    let mut out = Vec::new();
    let mut seed: Option<Vec<f64>> = None;
    let mut t = 0.0;
    let mut reach = |pose: &Isometry3<f64>,
                     t: f64,
                     out: &mut Vec<Command>,
                     seed: &mut Option<Vec<f64>>|
     -> Result<(), String> {
        let q = ik::solve(robot, pose, seed.as_deref(), &mut stats).map_err(|u| {
            format!(
                "unreachable at {t:.2} s ({:.3} m, {:.3} rad off)",
                u.position_m, u.rotation_rad
            )
        })?;
        out.push(Command::MoveCartesian {
            t_s: t,
            pose: Pose::from_isometry(pose),
        });
        out.push(Command::MoveJoints {
            t_s: t,
            joints: q.clone(),
        });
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
    out.push(Command::Gripper {
        t_s: t,
        close: true,
    });
    let g = plan.grasp_transform();
    let traj = Trajectory {
        poses: &plan.object,
        fps: plan.fps,
    };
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
        DryRun {
            robot,
            log,
            commands: Vec::new(),
            status: RobotStatus::Idle,
            tick_s: 0.05,
        }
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
            let err = |source| BackendError::Log {
                path: path.clone(),
                source,
            };
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(err)?;
            let head = serde_json::json!({"plan": plan.name, "task": plan.task, "robot": self.robot.name, "grasp_source": plan.grasp.source, "failure": failure});
            writeln!(f, "{head}").map_err(err)?;
            for c in &commands {
                writeln!(f, "{}", serde_json::to_string(c).unwrap_or_default()).map_err(err)?;
            }
        }
        let n = commands.len();
        self.commands.extend(commands);
        Ok(Execution {
            completed: failure.is_none(),
            failure: failure.as_ref().map(|_| "unreachable".to_string()),
            reason: failure,
            executed_object: Vec::new(),
            joints: Vec::new(),
            commands: n,
        })
    }

    fn status(&self) -> RobotStatus {
        self.status.clone()
    }

    fn stop(&mut self) {
        self.status = RobotStatus::Stopped;
    }

    fn reachable(&self, g: &crate::grasps::GraspCandidate) -> bool {
        ik_reachable(&self.robot, g)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};
    use psi_sim::AnchorGrid;

    use super::*;
    use crate::grasps::GraspCandidate;

    /// Lift an object at u by 10 cm over 2 s, with anchor grasp `k`.
    fn lift(k: usize) -> MotionPlan {
        let u = Point3::new(0.45, 0.0, 0.06);
        let a = AnchorGrid::default().grasps(&u)[k];
        let object = (0..=20)
            .map(|i| Isometry3::translation(u.x, u.y, u.z + 0.005 * i as f64))
            .collect();
        MotionPlan {
            name: format!("lift-{k}"),
            task: None,
            object,
            fps: 10.0,
            grasp: GraspCandidate {
                grasp: a.grasp,
                pregrasp: a.pregrasp,
                source: "test".into(),
            },
            object_radius_m: 0.03,
            object_height_m: 0.12,
            obstacles: Vec::new(),
        }
    }

    #[test]
    fn the_simulated_arm_lifts_an_object_and_reports_what_it_did() {
        let mut arm = SimulatedRobot::new(Robot::load("xarm7").unwrap(), Mode::Kinematic, 0.0);
        let runs: Vec<Execution> = (0..8).map(|k| arm.execute(&lift(k)).unwrap()).collect();
        let done: Vec<&Execution> = runs.iter().filter(|e| e.completed).collect();
        assert!(
            !done.is_empty(),
            "no anchor lifts: {:?}",
            runs.iter().map(|e| e.reason.clone()).collect::<Vec<_>>()
        );
        for e in &done {
            let (first, last) = (
                e.executed_object.first().unwrap(),
                e.executed_object.last().unwrap(),
            );
            let rise = last.translation.vector - first.translation.vector;
            assert!(
                (rise - Vector3::new(0.0, 0.0, 0.1)).norm() < 0.02,
                "the held object rose by {rise}"
            );
            assert!(!e.joints.is_empty() && e.failure.is_none());
        }
        // A failed run names its failure.
        for e in runs.iter().filter(|e| !e.completed) {
            assert!(e.failure.is_some() && e.reason.is_some());
        }
        assert_eq!(arm.status(), RobotStatus::Idle);
        arm.stop();
        assert_eq!(arm.status(), RobotStatus::Stopped);
        assert!(matches!(arm.execute(&lift(0)), Err(BackendError::Stopped)));
    }

    #[test]
    fn the_dry_run_logs_the_joint_and_cartesian_commands_it_would_send() {
        let d = tempfile::tempdir().unwrap();
        let log = d.path().join("commands.jsonl");
        let robot = Robot::load("xarm7").unwrap();
        let mut sim = SimulatedRobot::new(robot.clone(), Mode::Kinematic, 0.0);
        let k = (0..8)
            .find(|&k| sim.execute(&lift(k)).unwrap().completed)
            .unwrap();
        let mut dry = DryRun::new(robot.clone(), Some(log.clone()));
        let e = dry.execute(&lift(k)).unwrap();
        assert!(e.completed, "{:?}", e.reason);
        // Pre-grasp, grasp, then one waypoint per 50 ms tick over 2 s; each as joints + pose.
        let joints: Vec<&Vec<f64>> = dry
            .commands
            .iter()
            .filter_map(|c| match c {
                Command::MoveJoints { joints, .. } => Some(joints),
                _ => None,
            })
            .collect();
        assert_eq!(joints.len(), 2 + 40);
        assert!(
            dry.commands
                .iter()
                .any(|c| matches!(c, Command::Gripper { close: true, .. }))
        );
        // The joint waypoints put the TCP on the plan's targets.
        let target = lift(k).tcp_targets()[20];
        let tcp = robot.tcp_pose(joints.last().unwrap());
        assert!((tcp.translation.vector - target.translation.vector).norm() < 5e-3);
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 1 + dry.commands.len());
        assert_eq!(lines[0]["plan"], format!("lift-{k}"));
        assert_eq!(lines[1]["command"], "move-cartesian");
        assert_eq!(lines[2]["command"], "move-joints");
    }
}
