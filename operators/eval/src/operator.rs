//! The evaluation's operators.
//!
//! | operator | inputs | outputs |
//! |---|---|---|
//! | `eval.plan` | `samples` (`imitate.dataset` nodes), `trajectories` (trackers, for u), `demos` (ground truth), `episode` + `color` + `mask` (first frames), `pretrained` (optional: the pretrained policy) | `jobs` (one per policy, for `imitate.train`), `requests` (for `imitate.predict`), `trials` (for `execute.trials`), `plan` (for `eval.report`) |
//! | `eval.report` | `plan`, `outcomes` (`execute.trials`), `policies` (every `imitate.train`), `episode` + `color` + `mask` + `depth` and `demos` (for the pictures) | none: writes the report folder |

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Point3;
use psi_execute::trials::{TrialOutcome, TrialSpec};
use psi_geometry::FirstFrames;
use psi_imitate::job::{PredictionRequest, TrainedPolicy, TrainingJob};
use psi_imitate::operator::Samples;
use psi_msgs::sensor::RawImage;
use psi_msgs::{EpisodeInfo, ObjectTrajectory};
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, Payload, PortSpec,
    Shape,
};
use psi_robot::Robot;
use serde::Deserialize;

use crate::experiment::{Collected, ExperimentConfig, Plan, PolicyRun, plan, tabulate};

/// `eval.plan`: the paper's experiments as jobs, requests and trials.
pub struct PlanOp;

impl OperatorDef for PlanOp {
    const NAME: &'static str = "eval.plan";
    const SUMMARY: &'static str = "plans the paper's tables on held-out episodes: a training job per row's policy, prediction requests, trials on the simulated arm";
    const SHAPE: Shape = Shape::Operator;
    type Config = ExperimentConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<Samples>(
                "samples",
                "training samples from one or more imitate.dataset nodes (the rows name them)",
            ),
            PortSpec::of::<ObjectTrajectory>(
                "trajectories",
                "perceived trajectories from one or more trackers (u of the held-out episodes; the rows name them)",
            ),
            PortSpec::of::<ObjectTrajectory>(
                "demos",
                "ground-truth trajectories (perceive.oracle): the held-out demonstrations the criteria compare with",
            ),
            PortSpec::of::<EpisodeInfo>("episode", "episode metadata"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (frame 0)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
            PortSpec::of::<TrainedPolicy>(
                "pretrained",
                "the pretrained policy every row but `from scratch` starts from (with `pretraining`)",
            )
            .optional(),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<TrainingJob>("jobs", "one training job per policy (imitate.train)"),
            PortSpec::of::<PredictionRequest>(
                "requests",
                "which policy predicts which held-out episode (imitate.predict)",
            ),
            PortSpec::of::<TrialSpec>("trials", "the trials to run (execute.trials)"),
            PortSpec::of::<Plan>("plan", "the rows and what counts in them (eval.report)"),
        ]
    }
    fn check(c: &ExperimentConfig) -> Result<(), String> {
        if c.test == 0 {
            return Err("`test` must be at least 1: the tables report the test split".into());
        }
        if c.ablation.is_empty()
            && c.scaling.is_none()
            && c.embodiments.is_empty()
            && c.pretraining.is_none()
        {
            return Err(
                "no experiment: give `ablation`, `scaling`, `embodiments` or `pretraining`".into(),
            );
        }
        if !(c.training.epochs_scale > 0.0)
            || c.training.width < 8
            || c.training.height < 8
            || c.training.channels == 0
        {
            return Err(format!(
                "`training`: {}×{} input, {} channels, epochs × {} (need ≥ 8×8, > 0)",
                c.training.width, c.training.height, c.training.channels, c.training.epochs_scale
            ));
        }
        if let Some(lr) = c.training.lr.filter(|lr| !(*lr > 0.0)) {
            return Err(format!("`training.lr` must be > 0, found {lr}"));
        }
        if let Some(d) = c.duration_s.filter(|d| !(*d > 0.0)) {
            return Err(format!(
                "`duration_s` must be > 0 (or left out: the demonstrations' median length), found {d}"
            ));
        }
        for r in
            std::iter::once(c.robot.as_str()).chain(c.embodiments.iter().map(|e| e.robot.as_str()))
        {
            Robot::load(r).map_err(|e| format!("robot `{r}`: {e}"))?;
        }
        Ok(())
    }
    fn build(c: &ExperimentConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        if b.workers > 1 {
            return Err(format!(
                "`{}` cannot be a work pool: one plan sees everything",
                b.node
            )
            .into());
        }
        // Every row's tracker and dataset must feed this node: a misspelt name would
        // otherwise plan rows with nothing to read.
        let feeding = |input: &str| -> Vec<String> {
            b.inputs
                .iter()
                .filter(|(name, _)| name == input)
                .flat_map(|(_, streams)| streams.iter())
                .map(|s| s.stream.split('/').next().unwrap_or_default().to_string())
                .collect()
        };
        let (trackers, datasets) = (feeding("trajectories"), feeding("samples"));
        for src in c.sources() {
            for (name, input, nodes) in [
                (&src.tracker, "trajectories", &trackers),
                (&src.samples, "samples", &datasets),
            ] {
                if !nodes.contains(name) {
                    return Err(format!(
                        "no node `{name}` feeds `{input}` (it reads {})",
                        if nodes.is_empty() {
                            "none".to_string()
                        } else {
                            nodes
                                .iter()
                                .map(|n| format!("`{n}`"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        }
                    )
                    .into());
                }
            }
        }
        Ok(Instance::Operator(Box::new(Planner {
            c: c.clone(),
            frames: FirstFrames::default(),
            data: Collected::default(),
            pretrained: None,
        })))
    }
}

struct Planner {
    c: ExperimentConfig,
    frames: FirstFrames,
    data: Collected,
    pretrained: Option<TrainedPolicy>,
}

fn node_of(msg: &Message) -> String {
    msg.header
        .stream
        .split('/')
        .next()
        .unwrap_or_default()
        .to_string()
}

impl Operator for Planner {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        _ctx: &mut Context,
    ) -> Result<(), BoxError> {
        match input {
            "samples" => {
                let Samples(one) = Samples::decode(&msg.body)?;
                let node = node_of(msg);
                let ds = self.data.samples.entry(node).or_insert_with(|| {
                    psi_imitate::dataset::Dataset::new(
                        one.width,
                        one.height,
                        one.anchors,
                        one.robot.clone(),
                    )
                });
                for s in one.samples {
                    ds.push(s)?;
                }
            }
            "trajectories" => {
                let t = ObjectTrajectory::decode(&msg.body)?;
                if let Some(p) = t.poses.first() {
                    self.data.centres.insert(
                        (node_of(msg), t.name.clone()),
                        (
                            Point3::from(p.translation),
                            t.object_radius_m,
                            t.object_height_m,
                        ),
                    );
                }
            }
            "demos" => {
                let t = ObjectTrajectory::decode(&msg.body)?;
                self.data.demos.insert(t.name.clone(), t);
            }
            "pretrained" => {
                let p = TrainedPolicy::decode(&msg.body)?;
                if let Some(old) = &self.pretrained {
                    return Err(format!(
                        "a second pretrained policy (`{}` after `{}`)",
                        p.key, old.key
                    )
                    .into());
                }
                self.pretrained = Some(p);
            }
            _ => {
                for f in self.frames.push(input, msg)? {
                    self.data.frames.insert(f.info.name.clone(), f);
                }
            }
        }
        Ok(())
    }

    fn on_finish(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let planned = plan(&self.c, &self.data, self.pretrained.as_ref())?;
        tracing::info!(
            node = %ctx.node(),
            jobs = planned.jobs.len(),
            trials = planned.trials.len(),
            "evaluation planned: {} policies to train, {} trials",
            planned.jobs.len(),
            planned.trials.len()
        );
        // The plan first (the report needs it for everything else), then the trials (they
        // wait for their predictions), the requests, and the jobs last: training is the long
        // part, and everything it unblocks is already in place.
        ctx.send("plan", &planned.plan)?;
        for t in &planned.trials {
            ctx.send("trials", t)?;
        }
        for r in &planned.requests {
            ctx.send("requests", r)?;
        }
        for j in &planned.jobs {
            ctx.send("jobs", j)?;
        }
        Ok(())
    }
}

/// `eval.report`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportConfig {
    /// The report folder (`results.json`, `report.md`, pictures).
    #[serde(deserialize_with = "psi_operator::paths::resolve")]
    pub out: PathBuf,
}

/// `eval.report`: the tables, written once every outcome is in.
pub struct ReportOp;

impl OperatorDef for ReportOp {
    const NAME: &'static str = "eval.report";
    const SUMMARY: &'static str = "builds the paper's tables from the plan and the trials' outcomes; writes report/ (results.json, report.md, pictures)";
    const SHAPE: Shape = Shape::Operator;
    type Config = ReportConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<Plan>("plan", "the evaluation's plan (eval.plan)"),
            PortSpec::of::<TrialOutcome>("outcomes", "every trial's outcome (execute.trials)"),
            PortSpec::of::<TrainedPolicy>(
                "policies",
                "the trained policies (imitate.train), for the policy table",
            ),
            PortSpec::of::<ObjectTrajectory>("demos", "ground truth (for the pictures)"),
            PortSpec::of::<EpisodeInfo>("episode", "episode metadata (for the pictures)"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (frame 0)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
            PortSpec::of::<RawImage>("depth", "16UC1 depth (frame 0)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn build(c: &ReportConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        if b.workers > 1 {
            return Err(format!("`{}` cannot be a work pool: one report", b.node).into());
        }
        Ok(Instance::Operator(Box::new(Reporter {
            c: c.clone(),
            started: Instant::now(),
            plan: None,
            outcomes: BTreeMap::new(),
            policies: BTreeMap::new(),
            frames: FirstFrames::with_depth(),
            first_frames: BTreeMap::new(),
            demos: BTreeMap::new(),
        })))
    }
}

struct Reporter {
    c: ReportConfig,
    started: Instant,
    plan: Option<Plan>,
    outcomes: BTreeMap<usize, TrialOutcome>,
    policies: BTreeMap<String, PolicyRun>,
    frames: FirstFrames,
    first_frames: BTreeMap<String, psi_geometry::FirstFrame>,
    demos: BTreeMap<String, ObjectTrajectory>,
}

impl Operator for Reporter {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        _ctx: &mut Context,
    ) -> Result<(), BoxError> {
        match input {
            "plan" => {
                if self.plan.is_some() {
                    return Err("a second plan arrived".into());
                }
                self.plan = Some(Plan::decode(&msg.body)?);
            }
            "outcomes" => {
                let o = TrialOutcome::decode(&msg.body)?;
                if self.outcomes.contains_key(&o.id) {
                    return Err(format!("trial {} reported twice", o.id).into());
                }
                self.outcomes.insert(o.id, o);
            }
            "policies" => {
                let p = TrainedPolicy::decode(&msg.body)?;
                let s = &p.summary;
                self.policies.insert(
                    p.key.clone(),
                    PolicyRun {
                        key: p.key.clone(),
                        checkpoint: s.checkpoint.clone().unwrap_or_default(),
                        samples: s.samples,
                        seconds: s.seconds,
                        final_trajectory_loss: s.final_trajectory_loss,
                        final_grasp_loss: s.final_grasp_loss,
                    },
                );
            }
            "demos" => {
                let t = ObjectTrajectory::decode(&msg.body)?;
                self.demos.insert(t.name.clone(), t);
            }
            _ => {
                for f in self.frames.push(input, msg)? {
                    self.first_frames.insert(f.info.name.clone(), f);
                }
            }
        }
        Ok(())
    }

    fn on_finish(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let plan = self
            .plan
            .as_ref()
            .ok_or("no plan arrived on `plan`: nothing to report")?;
        let outcome = tabulate(
            plan,
            &self.outcomes,
            &self.policies,
            self.started.elapsed().as_secs_f64(),
        )?;
        crate::report::write(&outcome, &self.first_frames, &self.demos, &self.c.out)?;
        let r = &outcome.results;
        for row in &r.rows {
            let cells: Vec<String> = r
                .tasks
                .iter()
                .map(|t| {
                    row.tasks
                        .get(t)
                        .map(|c| format!("{t} {}/{}", c.successes, c.trials))
                        .unwrap_or_default()
                })
                .collect();
            tracing::info!(
                node = %ctx.node(),
                "{} · {} ({}, {}): {}",
                row.table,
                row.method,
                row.tracker,
                row.robot,
                cells.join(", ")
            );
        }
        tracing::info!(report = %self.c.out.join("report.md").display(), seconds = r.seconds, "evaluation written");
        Ok(())
    }
}

/// Register the evaluation's operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<PlanOp>().register::<ReportOp>();
}
