//! The evaluation's trials as a stream: a [`TrialSpec`] says what to run (which held-out
//! episode, which prediction, which arm, how to choose the grasp), `execute.trials` runs it
//! when its prediction and its first frame are there, and sends a [`TrialOutcome`].
//!
//! The prediction comes either with the spec (a replayed demonstration) or from a policy
//! (`imitate.predict`, matched by policy name and episode). The object's first-frame cloud
//! (for the grasp generators) and the camera come from the episode's first depth frame.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

use nalgebra::{Isometry3, Point3};
use psi_geometry::{FirstFrame, FirstFrames};
use psi_msgs::sensor::RawImage;
use psi_msgs::{EpisodeInfo, ObjectTrajectory, Payload, PolicyPrediction};
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, PortSpec, Shape,
};
use psi_robot::Robot;
use psi_sim::Mode;
use psi_sim::{AnchorGrid, TaskCriterion};
use serde::{Deserialize, Serialize};

use crate::backend::{Execution, Rehearsal, SimulatedRobot};
use crate::evaluate::{Observation, Trial, TrialRecord, TrialSettings, anchored_at, run_trial};
use crate::grasps::GraspCandidate;
use crate::plan::{MotionPlan, camera_to_base, object_cloud};
use crate::select::Selection;

/// One trial to run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrialSpec {
    /// The trial's place in the evaluation (outcomes are reported in this order).
    pub id: usize,
    pub table: String,
    pub method: String,
    pub tracker: String,
    /// The arm: `xarm7`, `panda`, `gen3`, `ur5e` or a robot folder.
    pub robot: String,
    pub episode: String,
    pub task: String,
    pub selection: Selection,
    /// How the simulated arm executes (kinematic or rapier), on a table at `table_z_m`.
    pub mode: Mode,
    pub table_z_m: f64,
    /// The anchor grasps the prediction's grasp scores refer to (Simulate's).
    pub anchors: AnchorGrid,
    /// Seeds the naive baseline's choice (mixed with the episode number).
    pub seed: u64,
    /// The executed motion's duration.
    pub duration_s: f64,
    /// The policy whose prediction to run (from `imitate.predict`); none: `prediction`.
    pub policy: Option<String>,
    /// The prediction itself (a replayed demonstration).
    pub prediction: Option<PolicyPrediction>,
    /// u, the object's centre at frame 0 as the row's tracker saw it (base frame), and its
    /// size.
    pub centre: [f64; 3],
    pub object_radius_m: f64,
    pub object_height_m: f64,
    /// The held-out demonstration the criterion compares with (its obstacles are the
    /// scene's).
    pub demo: ObjectTrajectory,
    /// Send the trial's candidates, plan and execution with its outcome (for pictures).
    pub keep_detail: bool,
}

psi_msgs::json_payload!(TrialSpec, "psi.execute.TrialSpec");

/// One trial's result, as `results.json` lists it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRow {
    pub table: String,
    pub method: String,
    pub tracker: String,
    pub robot: String,
    pub episode: String,
    pub task: String,
    pub success: bool,
    pub failure: Option<String>,
    pub reason: Option<String>,
    pub chosen_anchor: Option<usize>,
    pub candidates: usize,
    pub generator: String,
    /// Held-out error of the predicted final position against the demonstration's, metres
    /// (none without a policy).
    pub final_position_error_m: Option<f64>,
    /// Candidates simulated before the run (test-time simulation; 0 otherwise).
    #[serde(default)]
    pub rehearsals: usize,
    /// The policy's K grasp probabilities for this episode (the grasp head's output; none
    /// for a replayed demonstration).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grasp_probabilities: Vec<f32>,
}

/// Everything a trial made, for the report's pictures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrialDetail {
    pub trial: Trial,
    pub prediction: PolicyPrediction,
    pub candidates: Vec<GraspCandidate>,
    pub plan: Option<MotionPlan>,
    pub execution: Option<Execution>,
    /// The execution's object poses and joint positions (not in [`Execution`]'s JSON).
    pub executed_object: Vec<Isometry3<f64>>,
    pub joints: Vec<(f64, Vec<f64>)>,
}

impl TrialDetail {
    fn of(record: TrialRecord, prediction: PolicyPrediction) -> TrialDetail {
        let (executed_object, joints) = match &record.execution {
            Some(e) => (e.executed_object.clone(), e.joints.clone()),
            None => Default::default(),
        };
        TrialDetail {
            trial: record.trial,
            prediction,
            candidates: record.candidates,
            plan: record.plan,
            execution: record.execution,
            executed_object,
            joints,
        }
    }

    /// The trial record again, with the execution's poses and joints.
    pub fn into_record(self) -> (TrialRecord, PolicyPrediction) {
        let execution = self.execution.map(|mut e| {
            e.executed_object = self.executed_object;
            e.joints = self.joints;
            e
        });
        (
            TrialRecord {
                trial: self.trial,
                candidates: self.candidates,
                plan: self.plan,
                execution,
            },
            self.prediction,
        )
    }
}

/// A trial's outcome.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrialOutcome {
    pub id: usize,
    pub row: TrialRow,
    pub detail: Option<TrialDetail>,
    /// Seconds its test-time simulation took (a cost, kept out of the row: the row is the
    /// result, the same in every run).
    #[serde(default)]
    pub rehearsal_s: f64,
}

psi_msgs::json_payload!(TrialOutcome, "psi.execute.TrialOutcome", no_schema);

/// `execute.trials`' config: the task criteria (the arm's settings come with each trial).
#[derive(Clone, Debug, Default, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrialsConfig {
    /// A folder of `<task>.yaml` criteria (default: the shipped ones).
    #[serde(deserialize_with = "psi_operator::paths::resolve_opt")]
    pub criteria: Option<PathBuf>,
}

/// `execute.trials`.
pub struct TrialsOp;

impl OperatorDef for TrialsOp {
    const NAME: &'static str = "execute.trials";
    const SUMMARY: &'static str = "runs evaluation trials on the simulated arm: a prediction → candidate grasps → nearest-anchor choice → the motion → the task criterion";
    const SHAPE: Shape = Shape::Operator;
    type Config = TrialsConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<TrialSpec>("trials", "the trials to run (eval.plan)"),
            PortSpec::of::<PolicyPrediction>(
                "predictions",
                "policies' predictions, naming their policy (imitate.predict)",
            )
            .optional(),
            PortSpec::of::<EpisodeInfo>("episode", "episode metadata (camera)"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (frame 0)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
            PortSpec::of::<RawImage>("depth", "16UC1 depth (frame 0: the object's cloud)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<TrialOutcome>(
            "outcomes",
            "each trial's outcome (and, when asked, its detail)",
        )]
    }
    fn check(c: &TrialsConfig) -> Result<(), String> {
        if let Some(dir) = &c.criteria
            && !dir.is_dir()
        {
            return Err(format!("`criteria`: {} is not a folder", dir.display()));
        }
        Ok(())
    }
    fn build(c: &TrialsConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        if b.workers > 1 {
            return Err(format!(
                "`{}` cannot be a work pool: it joins trials, predictions and frames",
                b.node
            )
            .into());
        }
        Ok(Instance::Operator(Box::new(Trials {
            c: c.clone(),
            frames: FirstFrames::with_depth(),
            scenes: HashMap::new(),
            predictions: HashMap::new(),
            waiting: BTreeMap::new(),
            robots: HashMap::new(),
            rehearsals: HashMap::new(),
            criteria: HashMap::new(),
        })))
    }
}

/// What a trial needs of its episode's first frame.
struct Scene {
    cloud: Vec<Point3<f64>>,
    camera: Point3<f64>,
    object: Option<String>,
}

struct Trials {
    c: TrialsConfig,
    frames: FirstFrames,
    scenes: HashMap<String, Scene>,
    /// By (policy, episode).
    predictions: HashMap<(String, String), PolicyPrediction>,
    /// Trials whose prediction or first frame has not arrived, by id.
    waiting: BTreeMap<usize, TrialSpec>,
    /// By (robot, mode, table height's bits).
    robots: HashMap<(String, Mode, u64), SimulatedRobot>,
    /// Test-time simulation per (robot, table height).
    rehearsals: HashMap<(String, u64), Rehearsal>,
    criteria: HashMap<String, TaskCriterion>,
}

impl Trials {
    fn scene(f: &FirstFrame) -> Result<Scene, BoxError> {
        let info = &f.info;
        let cloud = match &f.depth {
            Some(d) => object_cloud(info, &d.data, &f.mask.data, d.width, d.height)?,
            None => Vec::new(),
        };
        let camera = camera_to_base(info)
            .map(|c| Point3::from(c.translation.vector))
            .unwrap_or_else(|| Point3::new(0.0, 0.0, 1.0));
        Ok(Scene {
            cloud,
            camera,
            object: info.object.clone(),
        })
    }

    fn criterion(&mut self, task: &str) -> Result<TaskCriterion, BoxError> {
        if let Some(c) = self.criteria.get(task) {
            return Ok(c.clone());
        }
        let c = match &self.c.criteria {
            Some(dir) => TaskCriterion::load(&dir.join(format!("{task}.yaml")))?,
            None => TaskCriterion::shipped(task)?,
        };
        self.criteria.insert(task.into(), c.clone());
        Ok(c)
    }

    /// The spec's prediction, if it is there yet.
    fn prediction(&self, s: &TrialSpec) -> Option<PolicyPrediction> {
        match &s.policy {
            Some(p) => self
                .predictions
                .get(&(p.clone(), s.episode.clone()))
                .cloned(),
            None => s.prediction.clone(),
        }
    }

    /// Run every waiting trial that can run now, in id order.
    fn run_ready(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let ready: Vec<usize> = self
            .waiting
            .values()
            .filter(|s| self.scenes.contains_key(&s.episode) && self.prediction(s).is_some())
            .map(|s| s.id)
            .collect();
        for id in ready {
            let Some(spec) = self.waiting.remove(&id) else {
                continue;
            };
            let outcome = self.run(&spec).map_err(|e| {
                format!(
                    "trial {id} ({} · {}, `{}`): {e}",
                    spec.table, spec.method, spec.episode
                )
            })?;
            ctx.send("outcomes", &outcome)?;
        }
        Ok(())
    }

    fn run(&mut self, s: &TrialSpec) -> Result<TrialOutcome, BoxError> {
        let prediction = self
            .prediction(s)
            .ok_or_else(|| format!("no prediction for episode `{}`", s.episode))?;
        let criterion = self.criterion(&s.task)?;
        let arm_key = (s.robot.clone(), s.mode, s.table_z_m.to_bits());
        if !self.robots.contains_key(&arm_key) {
            let r = Robot::load(&s.robot).map_err(|e| format!("robot `{}`: {e}", s.robot))?;
            self.robots
                .insert(arm_key.clone(), SimulatedRobot::new(r, s.mode, s.table_z_m));
        }
        let scene = self
            .scenes
            .get(&s.episode)
            .ok_or_else(|| format!("no first frame of `{}`", s.episode))?;
        let centre = Point3::from(s.centre);
        let obs = Observation {
            prediction: &prediction,
            centre,
            object_radius_m: s.object_radius_m,
            object_height_m: s.object_height_m,
            cloud: &scene.cloud,
            camera: scene.camera,
            object: scene.object.as_deref(),
        };
        let settings = TrialSettings {
            selection: s.selection,
            grid: s.anchors.clone(),
            duration_s: s.duration_s,
            seed: s.seed,
        };
        let rehearsal = match s.selection {
            Selection::Simulated => {
                let key = (s.robot.clone(), s.table_z_m.to_bits());
                if !self.rehearsals.contains_key(&key) {
                    let r =
                        Robot::load(&s.robot).map_err(|e| format!("robot `{}`: {e}", s.robot))?;
                    self.rehearsals
                        .insert(key.clone(), Rehearsal::new(r, s.table_z_m));
                }
                self.rehearsals.get(&key)
            }
            _ => None,
        };
        let arm = self
            .robots
            .get_mut(&arm_key)
            .ok_or_else(|| format!("robot `{}` was never loaded", s.robot))?;
        let record = run_trial(arm, &obs, &s.demo, Some(&criterion), &settings, rehearsal)?;
        let t = &record.trial;
        let start = Isometry3::translation(centre.x, centre.y, centre.z);
        let end_err = match (
            prediction.object_poses(&start).last(),
            anchored_at(&s.demo, &centre).last(),
        ) {
            (Some(p), Some(d)) => (p.translation.vector - d.translation.vector).norm(),
            _ => f64::NAN,
        };
        let row = TrialRow {
            table: s.table.clone(),
            method: s.method.clone(),
            tracker: s.tracker.clone(),
            robot: s.robot.clone(),
            episode: s.episode.clone(),
            task: s.task.clone(),
            success: t.success,
            failure: t.failure.clone(),
            reason: t.reason.clone(),
            chosen_anchor: t.chosen.as_ref().map(|c| c.anchor),
            candidates: t.candidates,
            generator: t.generator.clone(),
            final_position_error_m: Some(end_err),
            rehearsals: t.rehearsals,
            grasp_probabilities: match s.policy {
                Some(_) => prediction.grasp_probabilities.clone(),
                None => Vec::new(),
            },
        };
        let rehearsal_s = t.rehearsal_s;
        let detail = s.keep_detail.then(|| TrialDetail::of(record, prediction));
        Ok(TrialOutcome {
            id: s.id,
            row,
            detail,
            rehearsal_s,
        })
    }
}

impl Operator for Trials {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        match input {
            "trials" => {
                let s = TrialSpec::decode(&msg.body)?;
                if self.waiting.insert(s.id, s).is_some() {
                    return Err("two trials with one id".into());
                }
            }
            "predictions" => {
                let p = PolicyPrediction::decode(&msg.body)?;
                let Some(policy) = p.policy.clone() else {
                    return Err(format!(
                        "a prediction for `{}` names no policy (expected imitate.predict's)",
                        p.name
                    )
                    .into());
                };
                self.predictions.insert((policy, p.name.clone()), p);
            }
            _ => {
                for f in self.frames.push(input, msg)? {
                    let scene = Self::scene(&f)?;
                    self.scenes.insert(f.info.name.clone(), scene);
                }
            }
        }
        self.run_ready(ctx)
    }

    fn on_finish(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        self.run_ready(ctx)?;
        if let Some(s) = self.waiting.values().next() {
            let why = if !self.scenes.contains_key(&s.episode) {
                format!("no first frame of episode `{}` arrived", s.episode)
            } else {
                format!(
                    "no prediction of policy `{}` for `{}` arrived on `predictions`",
                    s.policy.as_deref().unwrap_or("?"),
                    s.episode
                )
            };
            return Err(format!(
                "{} trial(s) never ran, the first ({} · {}): {why}",
                self.waiting.len(),
                s.table,
                s.method
            )
            .into());
        }
        Ok(())
    }
}
