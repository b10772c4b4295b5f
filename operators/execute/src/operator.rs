//! The Execute operators.
//!
//! | operator | inputs | outputs |
//! |---|---|---|
//! | `execute.robot` | `predictions` (imitate.policy), `trajectories` (u, size and obstacles of each episode), `episode` + `color` + `mask` + `depth` (the first frame, for the grasp generator) | `executions`: what the arm did, per episode |
//! | `execute.trials` | `trials` (eval.plan), `predictions` (imitate.predict), `episode` + `color` + `mask` + `depth` (first frames) | `outcomes`: each trial's result |

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::Point3;
use psi_geometry::{FirstFrame, FirstFrames};
use psi_msgs::sensor::RawImage;
use psi_msgs::{
    EpisodeInfo, GripperCommand, JointTrajectory, JointTrajectoryPoint, ObjectTrajectory,
    PolicyPrediction,
};
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, Payload, PortSpec,
    Shape,
};
use psi_robot::Robot;
use psi_sim::AnchorGrid;
use psi_sim::Mode;
use serde::{Deserialize, Serialize};

use crate::backend::{Command, DryRun, Rehearsal, RobotBackend, SimulatedRobot, joint_commands};
use crate::evaluate::{Observation, TrialSettings, run_trial};
use crate::plan::{camera_to_base, object_cloud};
use crate::safety::{self, SafetyConfig};
use crate::select::Selection;

/// What `execute.robot` did for one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ExecutionReport {
    pub episode: u32,
    pub name: String,
    pub task: Option<String>,
    pub backend: String,
    pub generator: String,
    pub candidates: usize,
    /// The chosen candidate's nearest anchor and its predicted success probability.
    pub anchor: Option<usize>,
    pub score: Option<f32>,
    pub completed: bool,
    pub failure: Option<String>,
    pub reason: Option<String>,
    pub commands: usize,
    /// The executed object poses (base frame), where the backend knows them.
    pub executed: Vec<psi_msgs::Pose>,
    /// Why no joint trajectory went out on `commands` (a limit the safety check refused, or
    /// a pose IK could not reach); `None` when one did.
    #[serde(default)]
    pub not_commanded: Option<String>,
}

psi_msgs::json_payload!(ExecutionReport, "psi.execute.ExecutionReport");

/// Which backend `execute.robot` drives.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// The simulated arm (Simulate's executor).
    #[default]
    Simulated,
    /// Record the commands a real arm would get (IK joint and Cartesian waypoints).
    DryRun,
}

/// `execute.robot`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    pub robot: String,
    pub backend: BackendKind,
    /// `kinematic` or `rapier` (the simulated backend).
    pub mode: Mode,
    pub table_z_m: f64,
    pub selection: Selection,
    pub anchors: AnchorGrid,
    pub duration_s: f64,
    /// The dry run's command log (JSON lines).
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub log: Option<PathBuf>,
    pub seed: u64,
    /// Whether the joint trajectories on `commands` may move a real arm: a driver given an
    /// unarmed one only logs it (a dry run).
    pub armed: bool,
    /// The limits every commanded trajectory is checked against ([`crate::safety`]).
    pub safety: SafetyConfig,
    /// Seconds from the arm's home posture to the pre-grasp, before the safety check slows it.
    pub approach_s: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            robot: "xarm7".into(),
            backend: BackendKind::Simulated,
            mode: Mode::Kinematic,
            table_z_m: 0.0,
            selection: Selection::Policy,
            anchors: AnchorGrid::default(),
            duration_s: 4.0,
            log: None,
            seed: 0,
            armed: false,
            safety: SafetyConfig::default(),
            approach_s: 3.0,
        }
    }
}

/// `execute.robot`.
pub struct RobotOp;

impl OperatorDef for RobotOp {
    const NAME: &'static str = "execute.robot";
    const SUMMARY: &'static str = "scores candidate grasps by their nearest anchor, runs the best with the predicted motion on a robot backend";
    const SHAPE: Shape = Shape::Operator;
    type Config = RobotConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<PolicyPrediction>(
                "predictions",
                "the policy's trajectory and grasp probabilities per episode",
            ),
            PortSpec::of::<ObjectTrajectory>(
                "trajectories",
                "each episode's perceived trajectory: u (its first position), the object's size, known obstacles",
            ),
            PortSpec::of::<EpisodeInfo>("episode", "episode metadata (camera, camera-to-base)"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (frame 0 is used)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
            PortSpec::of::<RawImage>(
                "depth",
                "16UC1 depth (frame 0: the object's points for the grasp generator)",
            ),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<ExecutionReport>("executions", "what the arm did, per episode"),
            PortSpec::of::<JointTrajectory>(
                "commands",
                "per episode, what a real arm is commanded: from home to the pre-grasp, the \
                 grasp and the motion as joint positions over time (IK of the planned targets), \
                 within the arm's limits; the gripper's events; `armed`",
            ),
        ]
    }
    fn check(c: &RobotConfig) -> Result<(), String> {
        c.safety.validate()?;
        if !(c.approach_s > 0.0 && c.approach_s.is_finite()) {
            return Err(format!(
                "`approach_s` must be positive, not {}",
                c.approach_s
            ));
        }
        if !(c.duration_s > 0.0) {
            return Err(format!(
                "`duration_s` must be positive, not {}",
                c.duration_s
            ));
        }
        Robot::load(&c.robot)
            .map(drop)
            .map_err(|e| format!("`robot`: {e}"))
    }
    fn build(c: &RobotConfig, _b: &BuildInfo) -> Result<Instance, BoxError> {
        let robot = Robot::load(&c.robot)?;
        // Test-time simulation rehearses in psi-sim whatever the backend.
        let rehearsal = (c.selection == Selection::Simulated)
            .then(|| Rehearsal::new(robot.clone(), c.table_z_m));
        let backend: Box<dyn RobotBackend> = match c.backend {
            BackendKind::Simulated => {
                Box::new(SimulatedRobot::new(robot.clone(), c.mode, c.table_z_m))
            }
            BackendKind::DryRun => Box::new(DryRun::new(robot.clone(), c.log.clone())),
        };
        Ok(Instance::Operator(Box::new(RobotRunner {
            robot,
            c: c.clone(),
            backend,
            rehearsal,
            frames: FirstFrames::with_depth(),
            pending: BTreeMap::new(),
        })))
    }
}

#[derive(Default)]
struct Pending {
    prediction: Option<PolicyPrediction>,
    trajectory: Option<ObjectTrajectory>,
    frame: Option<FirstFrame>,
}

struct RobotRunner {
    robot: Robot,
    c: RobotConfig,
    backend: Box<dyn RobotBackend>,
    rehearsal: Option<Rehearsal>,
    frames: FirstFrames,
    pending: BTreeMap<String, Pending>,
}

impl RobotRunner {
    fn run(&mut self, name: &str, ctx: &mut Context) -> Result<(), BoxError> {
        let ready = self
            .pending
            .get(name)
            .is_some_and(|p| p.prediction.is_some() && p.trajectory.is_some() && p.frame.is_some());
        if !ready {
            return Ok(());
        }
        let Some(Pending {
            prediction: Some(pred),
            trajectory: Some(traj),
            frame: Some(frame),
        }) = self.pending.remove(name)
        else {
            return Ok(());
        };
        let centre = traj
            .poses
            .first()
            .map(|p| Point3::from(p.translation))
            .ok_or_else(|| format!("trajectory `{name}` is empty"))?;
        let cloud = match &frame.depth {
            Some(d) => object_cloud(&frame.info, &d.data, &frame.mask.data, d.width, d.height)?,
            None => Vec::new(),
        };
        let camera = camera_to_base(&frame.info)
            .map(|c| Point3::from(c.translation.vector))
            .unwrap_or_else(|| Point3::new(0.0, 0.0, 1.0));
        let obs = Observation {
            prediction: &pred,
            centre,
            object_radius_m: traj.object_radius_m,
            object_height_m: traj.object_height_m,
            cloud: &cloud,
            camera,
            object: frame.info.object.as_deref(),
        };
        let settings = TrialSettings {
            selection: self.c.selection,
            grid: self.c.anchors.clone(),
            duration_s: self.c.duration_s,
            seed: self.c.seed,
        };
        // No criterion: on the robot PC nobody knows the outcome but the arm (a rehearsal
        // then checks reach, limits and collisions only).
        let r = run_trial(
            self.backend.as_mut(),
            &obs,
            &traj,
            None,
            &settings,
            self.rehearsal.as_ref(),
        )?;
        // Only what the backend ran through is commanded (a collision or a limit in the
        // simulated run sends nothing).
        let ran = r.execution.as_ref().is_some_and(|e| e.completed);
        let commanded = match (&r.plan, ran) {
            (Some(plan), true) => commanded_trajectory(&self.robot, plan, pred.episode, &self.c),
            (Some(_), false) => Err(format!(
                "the {} run failed: {}",
                self.backend.name(),
                r.trial.reason.as_deref().unwrap_or("no reason given")
            )),
            (None, _) => Err("no grasp was chosen".to_string()),
        };
        let (t, e) = (&r.trial, r.execution.as_ref());
        let report = ExecutionReport {
            episode: pred.episode,
            name: name.into(),
            task: pred.task.clone(),
            backend: self.backend.name().into(),
            generator: t.generator.clone(),
            candidates: t.candidates,
            anchor: t.chosen.as_ref().map(|c| c.anchor),
            score: t.chosen.as_ref().map(|c| c.score),
            completed: e.is_some_and(|e| e.completed),
            failure: t.failure.clone(),
            reason: t.reason.clone(),
            commands: e.map_or(0, |e| e.commands),
            executed: e
                .map(|e| {
                    e.executed_object
                        .iter()
                        .map(psi_msgs::Pose::from_isometry)
                        .collect()
                })
                .unwrap_or_default(),
            not_commanded: commanded.as_ref().err().cloned(),
        };
        if let Ok(traj) = &commanded {
            ctx.send("commands", traj)?;
        }
        ctx.send("executions", &report)?;
        Ok(())
    }
}

/// The joint trajectory a real arm gets for `plan`: the home posture at 0 s, the plan's IK
/// waypoints ([`joint_commands`]) from `approach_s` on, checked and if need be slowed by
/// [`safety::check`]. An error says why there is none.
pub fn commanded_trajectory(
    robot: &Robot,
    plan: &crate::plan::MotionPlan,
    episode: u32,
    c: &RobotConfig,
) -> Result<JointTrajectory, String> {
    let (commands, failure) = joint_commands(robot, plan, 0.05);
    if let Some(f) = failure {
        return Err(f);
    }
    let mut points = vec![JointTrajectoryPoint {
        positions: robot.config.home.clone(),
        velocities: Vec::new(),
        time_from_start_s: 0.0,
    }];
    let mut gripper = Vec::new();
    for cmd in commands {
        match cmd {
            Command::MoveJoints { t_s, joints } => points.push(JointTrajectoryPoint {
                positions: joints,
                velocities: Vec::new(),
                time_from_start_s: c.approach_s + t_s,
            }),
            Command::Gripper { t_s, close } => gripper.push(GripperCommand {
                time_from_start_s: c.approach_s + t_s,
                close,
            }),
            Command::MoveCartesian { .. } => {}
        }
    }
    let mut traj = JointTrajectory {
        episode,
        name: plan.name.clone(),
        robot: robot.name.clone(),
        joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
        points,
        gripper,
        time_scale: 1.0,
        armed: c.armed,
    };
    safety::check(robot, &mut traj, &c.safety).map_err(|e| format!("safety: {e}"))?;
    Ok(traj)
}

impl Operator for RobotRunner {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        if ctx.stopping() {
            self.backend.stop();
            return Ok(());
        }
        let names: Vec<String> = match input {
            "predictions" => {
                let p = PolicyPrediction::decode(&msg.body)?;
                let n = p.name.clone();
                self.pending.entry(n.clone()).or_default().prediction = Some(p);
                vec![n]
            }
            "trajectories" => {
                let t = ObjectTrajectory::decode(&msg.body)?;
                let n = t.name.clone();
                self.pending.entry(n.clone()).or_default().trajectory = Some(t);
                vec![n]
            }
            _ => self
                .frames
                .push(input, msg)?
                .into_iter()
                .map(|f| {
                    let n = f.info.name.clone();
                    self.pending.entry(n.clone()).or_default().frame = Some(f);
                    n
                })
                .collect(),
        };
        for n in names {
            self.run(&n, ctx)?;
        }
        Ok(())
    }

    fn on_finish(&mut self, _ctx: &mut Context) -> Result<(), BoxError> {
        let waiting: Vec<String> = self.pending.keys().map(|n| format!("`{n}`")).collect();
        if !waiting.is_empty() {
            tracing::warn!(
                "episodes without all of prediction, trajectory and first frame (not executed): {}",
                waiting.join(", ")
            );
        }
        Ok(())
    }
}

/// Register the Execute operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<RobotOp>()
        .register::<crate::trials::TrialsOp>();
}
