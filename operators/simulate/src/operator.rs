//! The Simulate step as dataflow operators.
//!
//! * `simulate.label` — one job = one trajectory × K anchor grasps: runs every pair on the
//!   configured robot and emits the K labels and whether the trajectory is kept. Stateless
//!   per message, so it runs as a work pool (`workers: N`, more on other machines).
//! * `perceive.oracle` — stands in for Perceive where ground truth exists (synthetic
//!   episodes): the ground-truth object poses, moved to the robot base frame and centred on
//!   the object, as trajectories. It lets Simulate run before the tracker does, and measures
//!   Simulate apart from tracking errors.

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{Isometry3, Point3};
use psi_msgs::{EpisodeInfo, GroundTruth, ObjectTrajectory, PairLabel, PairLabels, Pose};
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, Payload, PortSpec,
    Shape,
};
use psi_robot::Robot;
use serde::Deserialize;

use psi_sim::collision::{CollisionWorld, Obstacle};
use psi_sim::pair::{Rollout, execute_recorded};
use psi_sim::{AnchorGrid, HeldObject, PairSettings, TaskCriterion, Trajectory};

/// The longest trajectory labelled, seconds (a demonstration is seconds long; an hour is a
/// file that is not one).
pub const MAX_DURATION_S: f64 = 3600.0;

pub use psi_sim::Mode;

/// `simulate.label`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LabelConfig {
    /// `xarm7`, `panda`, `gen3`, `ur5e`, or a folder with robot.urdf + robot.yaml.
    pub robot: String,
    /// `kinematic` (default) or `rapier`.
    pub mode: Mode,
    pub anchors: AnchorGrid,
    /// Where the robot stands: the table top's height in the robot base frame (0 when the
    /// base is mounted on the table; −0.1 for a base on a 10 cm plate).
    pub table_z_m: f64,
    /// A folder of `<task>.yaml` criteria (default: the shipped `configs/tasks`).
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub criteria: Option<PathBuf>,
}

impl Default for LabelConfig {
    fn default() -> Self {
        LabelConfig {
            robot: "xarm7".into(),
            mode: Mode::Kinematic,
            anchors: AnchorGrid::default(),
            table_z_m: 0.0,
            criteria: None,
        }
    }
}

/// `simulate.label`: pair labels for each trajectory.
pub struct Label;

impl OperatorDef for Label {
    const NAME: &'static str = "simulate.label";
    const SUMMARY: &'static str = "runs each trajectory with K anchor grasps on a simulated arm; labels every pair, keeps or discards the trajectory";
    const SHAPE: Shape = Shape::Operator;
    type Config = LabelConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<ObjectTrajectory>(
            "trajectories",
            "object trajectories in the robot base frame",
        )]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PairLabels>(
            "labels",
            "the K pair labels of each trajectory, and whether it is kept",
        )]
    }
    fn check(c: &LabelConfig) -> Result<(), String> {
        if c.anchors.is_empty() {
            return Err("`anchors`: the grid has no grasps".into());
        }
        if !(-1.0..=1.0).contains(&c.table_z_m) {
            return Err(format!(
                "`table_z_m` must be within [-1, 1] m, not {}",
                c.table_z_m
            ));
        }
        Robot::load(&c.robot)
            .map(drop)
            .map_err(|e| format!("`robot`: {e}"))
    }
    fn build(c: &LabelConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(LabelOp(Labeler::new(c)?))))
    }
}

/// Labels trajectories: the robot, its collision world, the anchor grid and the criteria.
pub struct Labeler {
    name: String,
    mode: Mode,
    pub robot: Robot,
    world: CollisionWorld,
    pub grid: AnchorGrid,
    criteria: BTreeMap<String, TaskCriterion>,
    /// Where `criteria` came from (`None`: the shipped ones), for errors.
    criteria_dir: Option<std::path::PathBuf>,
    settings: PairSettings,
    /// The held object's shape for every trajectory (`None`: the upright cylinder each
    /// trajectory's size gives).
    object: Option<HeldObject>,
}

impl Labeler {
    pub fn new(c: &LabelConfig) -> Result<Labeler, BoxError> {
        let robot = Robot::load(&c.robot)?;
        let mut world = CollisionWorld::new(&robot, Vec::new());
        world.table_z_m = c.table_z_m;
        // A folder of the user's: the criteria it holds (a task without one is refused when a
        // trajectory of it comes). Otherwise the shipped ones, built into the binary.
        let mut criteria = BTreeMap::new();
        for task in ["pick-place", "pour", "stir", "draw"] {
            let criterion = match &c.criteria {
                Some(dir) => {
                    let path = dir.join(format!("{task}.yaml"));
                    if !path.exists() {
                        continue;
                    }
                    TaskCriterion::load(&path)?
                }
                None => TaskCriterion::shipped(task)?,
            };
            criteria.insert(task.to_string(), criterion);
        }
        Ok(Labeler {
            name: c.robot.clone(),
            mode: c.mode,
            robot,
            world,
            grid: c.anchors.clone(),
            criteria,
            criteria_dir: c.criteria.clone(),
            settings: PairSettings::default(),
            object: None,
        })
    }

    /// Label every trajectory with this object shape (a box, a mesh's convex hull) in place of
    /// the cylinder its size describes.
    pub fn with_object(mut self, object: HeldObject) -> Labeler {
        self.object = Some(object);
        self
    }

    /// The K labels of `t`.
    ///
    /// Trajectories longer than [`MAX_DURATION_S`] or with non-finite numbers are errors.
    pub fn label(&self, t: &ObjectTrajectory) -> Result<PairLabels, BoxError> {
        self.label_recorded(t).map(|(l, _)| l)
    }

    /// The K labels of `t` and each pair's rollout.
    pub fn label_recorded(
        &self,
        t: &ObjectTrajectory,
    ) -> Result<(PairLabels, Vec<Rollout>), BoxError> {
        // The numbers may come from any peer or file: a non-finite pose, or a frame rate that
        // makes the trajectory last for ages, would keep the controller running for ever.
        let duration_s = t.poses.len().saturating_sub(1) as f64 / t.fps;
        if t.poses.is_empty()
            || !(t.fps > 0.0 && t.fps <= 1000.0)
            || !(duration_s <= MAX_DURATION_S)
        {
            return Err(format!(
                "trajectory `{}` has {} poses at {} fps (expected (0, 1000] fps, at most {MAX_DURATION_S} s)",
                t.name,
                t.poses.len(),
                t.fps
            )
            .into());
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if let Some(i) = t
            .poses
            .iter()
            .position(|p| !(finite(&p.translation) && finite(&p.rotation)))
        {
            return Err(format!("trajectory `{}`: pose {i} is not finite", t.name).into());
        }
        if !(t.object_radius_m.is_finite() && t.object_height_m.is_finite()) {
            return Err(format!("trajectory `{}`: a non-finite object size", t.name).into());
        }
        let poses: Vec<Isometry3<f64>> = t.poses.iter().map(Pose::to_isometry).collect();
        let traj = Trajectory {
            poses: &poses,
            fps: t.fps,
        };
        let object = self.object.clone().unwrap_or_else(|| {
            HeldObject::cylinder(t.object_radius_m.max(0.005), t.object_height_m.max(0.01))
        });
        let criterion = match &t.task {
            Some(task) => Some(self.criteria.get(task).ok_or_else(|| match &self.criteria_dir {
                Some(dir) => format!(
                    "trajectory `{}` is a `{task}` demonstration, but `{}` has no criterion for it",
                    t.name,
                    dir.join(format!("{task}.yaml")).display()
                ),
                None => format!(
                    "trajectory `{}`: no criterion for task `{task}` (pick-place, pour, stir, draw)",
                    t.name
                ),
            })?),
            None => None,
        };
        let u = Point3::from(poses[0].translation.vector);
        let obstacles: Vec<Obstacle> = t.obstacles.iter().map(Obstacle::from_scene).collect();
        let scene_world;
        let world = if obstacles.is_empty() {
            &self.world
        } else {
            scene_world = self.world.with_obstacles(obstacles);
            &scene_world
        };
        let mut rollouts = Vec::new();
        let labels: Vec<PairLabel> = self
            .grid
            .grasps(&u)
            .iter()
            .map(|a| {
                let (l, rollout) = match self.mode {
                    Mode::Kinematic => execute_recorded(
                        &self.robot,
                        world,
                        &traj,
                        &object,
                        a,
                        criterion,
                        &self.settings,
                    ),
                    Mode::Rapier => {
                        let (l, _) = psi_sim::physics::execute_physics(
                            &self.robot,
                            world,
                            &traj,
                            t.object_radius_m.max(0.005),
                            t.object_height_m.max(0.01),
                            &object,
                            a,
                            criterion,
                            &self.settings,
                            &psi_sim::physics::PhysicsSettings::default(),
                        );
                        (l, Rollout::default())
                    }
                };
                rollouts.push(rollout);
                PairLabel {
                    anchor: a.index as u32,
                    azimuth_deg: a.azimuth_rad.to_degrees(),
                    elevation_deg: a.elevation_rad.to_degrees(),
                    success: l.success,
                    failure: l.failure.as_ref().map(|f| f.kind().to_string()),
                    reason: l.failure.as_ref().map(|f| f.to_string()),
                }
            })
            .collect();
        let kept = labels.iter().any(|l| l.success);
        Ok((
            PairLabels {
                episode: t.episode,
                name: t.name.clone(),
                task: t.task.clone(),
                robot: self.name.clone(),
                labels,
                kept,
            },
            rollouts,
        ))
    }
}

struct LabelOp(Labeler);

impl Operator for LabelOp {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let t = ObjectTrajectory::decode(&msg.body)?;
        let labels = self.0.label(&t)?;
        let ok = labels.labels.iter().filter(|l| l.success).count();
        tracing::debug!(target: "psi::simulate", "{} ({}, {}): {} with {ok} of {} grasps", labels.name, t.source, labels.robot, if labels.kept { "kept" } else { "discarded" }, labels.labels.len());
        if !labels.kept {
            // Why no grasp performs it, pair by pair (`PSI_LOG=info,psi::simulate=debug`).
            let why: Vec<String> = labels
                .labels
                .iter()
                .map(|l| {
                    format!(
                        "anchor {}: {}",
                        l.anchor,
                        l.reason.as_deref().unwrap_or("?")
                    )
                })
                .collect();
            tracing::debug!(target: "psi::simulate", "{} ({}): {}", labels.name, t.source, why.join("; "));
        }
        ctx.send("labels", &labels)?;
        ctx.progress_add(1, 0);
        Ok(())
    }
}

/// The collision size of the shipped objects (radius, height), for the oracle.
fn object_size(name: &str) -> (f64, f64) {
    match name {
        "bottle" => (0.033, 0.22),
        "can" => (0.033, 0.122),
        "ladle" => (0.04, 0.28),
        "marker" => (0.01, 0.13),
        _ => (0.03, 0.12),
    }
}

/// `perceive.oracle`'s config.
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OracleConfig {
    /// The camera's pose in the robot base frame (4×4, rows), from the deployment's
    /// calibration; replaces the episodes' own `camera_to_base` (needed for recordings that
    /// have none).
    pub camera_to_base: Option<[[f64; 4]; 4]>,
    /// The object's centre in its ground-truth frame (default: mid-height on z, where the
    /// synthetic objects' frames sit at the base).
    pub centre_offset_m: Option<[f64; 3]>,
}

/// `perceive.oracle`: ground-truth trajectories in the robot base frame.
pub struct Oracle;

impl OperatorDef for Oracle {
    const NAME: &'static str = "perceive.oracle";
    const SUMMARY: &'static str = "ground-truth object trajectories (robot base frame, centred on u) standing in for the tracker";
    const SHAPE: Shape = Shape::Operator;
    type Config = OracleConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<EpisodeInfo>("episode", "capture's episode metadata"),
            PortSpec::of::<GroundTruth>("ground_truth", "capture's ground truth"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<ObjectTrajectory>(
            "trajectories",
            "the object's trajectory per episode, robot base frame",
        )]
    }
    fn build(c: &OracleConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(OracleOp {
            config: c.clone(),
            infos: BTreeMap::new(),
            truths: BTreeMap::new(),
        })))
    }
}

struct OracleOp {
    config: OracleConfig,
    infos: BTreeMap<u32, EpisodeInfo>,
    truths: BTreeMap<u32, GroundTruth>,
}

impl OracleOp {
    fn emit(&mut self, episode: u32, ctx: &mut Context) -> Result<(), BoxError> {
        let (Some(info), Some(gt)) = (self.infos.get(&episode), self.truths.get(&episode)) else {
            return Ok(());
        };
        let mut info = info.clone();
        if let Some(c2b) = self.config.camera_to_base {
            info.camera_to_base = Some(c2b);
        }
        let t = ground_truth_trajectory(&info, gt, self.config.centre_offset_m)?;
        self.infos.remove(&episode);
        self.truths.remove(&episode);
        ctx.send("trajectories", &t)?;
        Ok(())
    }
}

/// An episode's ground truth as a trajectory in the robot base frame, centred on the object
/// (`centre_offset_m` in the ground-truth object frame; default mid-height on z).
pub fn ground_truth_trajectory(
    info: &EpisodeInfo,
    gt: &GroundTruth,
    centre_offset_m: Option<[f64; 3]>,
) -> Result<ObjectTrajectory, BoxError> {
    {
        let episode = info.episode;
        let Some(c2b) = info.camera_to_base_isometry() else {
            return Err(format!("episode `{}` has no camera-to-base transform: its trajectory cannot be put in the robot's frame", info.name).into());
        };
        let (radius, height) = object_size(info.object.as_deref().unwrap_or(""));
        let offset = centre_offset_m.unwrap_or([0.0, 0.0, height / 2.0]);
        let centre = Isometry3::translation(offset[0], offset[1], offset[2]);
        let mut last = None;
        let mut poses = Vec::with_capacity(gt.object_to_camera.len());
        for p in &gt.object_to_camera {
            // A frame without ground truth keeps the previous pose.
            if let Some(p) = p {
                last = Some(c2b * p.to_isometry() * centre);
            }
            if let Some(l) = &last {
                poses.push(Pose::from_isometry(l));
            }
        }
        Ok(ObjectTrajectory {
            episode,
            name: info.name.clone(),
            task: info.task.clone(),
            fps: info.fps,
            poses,
            object_radius_m: radius,
            object_height_m: height,
            source: "ground-truth".into(),
            obstacles: gt.obstacles.clone(),
        })
    }
}

impl Operator for OracleOp {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let episode = if input == "episode" {
            let i = EpisodeInfo::decode(&msg.body)?;
            let e = i.episode;
            self.infos.insert(e, i);
            e
        } else {
            let g = GroundTruth::decode(&msg.body)?;
            let e = g.episode;
            self.truths.insert(e, g);
            e
        };
        self.emit(episode, ctx)
    }
}

/// Register the Simulate operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<Label>().register::<Oracle>();
}
