//! The paper's experiments (§4) on synthetic demonstrations: from what a graph streamed in
//! (training samples per dataset node, trajectories per tracker, the held-out episodes' first
//! frames and their ground truth) to the tables' rows.
//!
//! Per task, the last `holdout` episodes (by episode number) are held out; every policy
//! trains on the others. Rows (each also counts the training trajectories Simulate
//! discarded):
//! * **ablation**, per tracker: no trajectory filtering (trained on every trajectory), naive
//!   grasp (the full policy, a random candidate grasp), full PSI;
//! * **data scaling**: full PSI on the first n kept demonstrations;
//! * **embodiments**: full PSI with each robot's own labels, executed on that robot;
//! * **pretraining**: from scratch vs from the PSI-pretrained checkpoint (the default start of
//!   every other row when a pretraining set is given).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;
use psi_geometry::FirstFrame;
use psi_imitate::dataset::{Dataset, TrainingSample};
use psi_imitate::infer::Predictor;
use psi_imitate::train::Schedule;
use psi_imitate::trainer::{Start, TrainConfig, train};
use psi_msgs::{ObjectTrajectory, PolicyPrediction};
use psi_robot::Robot;
use psi_simulate::operator::Mode;
use psi_simulate::{AnchorGrid, TaskCriterion};
use serde::{Deserialize, Serialize};

use crate::backend::SimulatedRobot;
use crate::evaluate::{Observation, TrialRecord, TrialSettings, run_trial};
use crate::plan::{camera_to_base, object_cloud};
use crate::select::Selection;

/// Which dataset node (of the `samples` input) and tracker node (of `trajectories`) a row uses.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// The `imitate.dataset` node whose samples train the policy.
    pub samples: String,
    /// The tracker node whose trajectories gave u (and the training trajectories).
    pub tracker: String,
}

#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scaling {
    #[serde(flatten)]
    pub source: Source,
    /// Training demonstrations per row (kept ones; the paper: 15, 25, 35).
    pub demos: Vec<usize>,
}

#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Embodiment {
    /// `xarm7`, `panda`, `gen3`, `ur5e` or a robot folder; the samples' labels must be its own.
    pub robot: String,
    #[serde(flatten)]
    pub source: Source,
}

#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pretraining {
    /// The `imitate.dataset` node of the pretraining clips (all of them train; none held out).
    pub samples: String,
    /// Scales the pretraining schedule's epochs (800 + 200 at 1).
    pub epochs_scale: f64,
    /// The pretraining schedule's learning rate (unset: the paper's 1e-4).
    #[serde(default)]
    pub lr: Option<f64>,
    /// The row that is trained twice, from scratch and from the pretrained checkpoint.
    pub compare: Source,
}

/// How the policies train.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Training {
    pub width: usize,
    pub height: usize,
    /// The ResNet18s' base width (64 is the standard network).
    pub channels: usize,
    /// Scales the task schedule's epochs (1000 + 500 at 1).
    pub epochs_scale: f64,
    /// The task schedule's learning rate (unset: the paper's 1e-4; pretraining has its own).
    pub lr: Option<f64>,
    pub seed: u64,
    /// A linear path from the goal features to the waypoints, fitted by least squares before
    /// training (`psi_imitate::net::PolicyConfig::goal_skip`; not the paper's network).
    pub goal_skip: bool,
}

impl Default for Training {
    fn default() -> Self {
        Training {
            width: 64,
            height: 48,
            channels: 64,
            epochs_scale: 1.0,
            lr: None,
            seed: 0,
            goal_skip: false,
        }
    }
}

/// `execute.evaluate`'s config: the experiments to run and where the report goes.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The report folder (`results.json`, `report.md`, pictures, policies).
    #[serde(deserialize_with = "psi_operator::paths::resolve")]
    pub out: PathBuf,
    /// Held-out episodes per task (the paper's validation split: 15).
    pub holdout: usize,
    /// The robot of the ablation, scaling and pretraining rows.
    #[serde(default = "xarm7")]
    pub robot: String,
    #[serde(default)]
    pub mode: Mode,
    #[serde(default)]
    pub table_z_m: f64,
    #[serde(default)]
    pub anchors: AnchorGrid,
    /// The executed motion's duration (the policy predicts shape, not timing). Unset: the
    /// median length of the task's demonstrations outside the held-out split, so the arm
    /// moves at the pace the humans showed and Simulate labelled at (a replayed
    /// demonstration runs at its own length).
    #[serde(default)]
    pub duration_s: Option<f64>,
    #[serde(default)]
    pub training: Training,
    /// One block of three rows per tracker.
    pub ablation: Vec<Source>,
    #[serde(default)]
    pub scaling: Option<Scaling>,
    #[serde(default)]
    pub embodiments: Vec<Embodiment>,
    #[serde(default)]
    pub pretraining: Option<Pretraining>,
    /// Diagnostics: full PSI trained on these samples too (e.g. from ground-truth
    /// trajectories, to tell perception's share of the failures from learning's).
    #[serde(default)]
    pub reference: Vec<Source>,
    /// A folder of `<task>.yaml` criteria (default: the shipped `configs/tasks`).
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub criteria: Option<PathBuf>,
    /// Seeds the naive baseline's grasp choice.
    #[serde(default)]
    pub seed: u64,
}

fn xarm7() -> String {
    "xarm7".into()
}

/// The median length of `task`'s demonstrations outside `held_out` (4 s when there are none).
fn demonstrated_duration_s(
    demos: &BTreeMap<String, ObjectTrajectory>,
    task: &str,
    held_out: &[String],
) -> f64 {
    let mut d: Vec<f64> = demos
        .iter()
        .filter(|(name, t)| t.task.as_deref() == Some(task) && !held_out.contains(name))
        .filter_map(|(_, t)| duration_of(t))
        .collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(4.0)
}

/// A demonstration's length in seconds, if it has one.
fn duration_of(t: &ObjectTrajectory) -> Option<f64> {
    (t.fps > 0.0 && t.poses.len() > 1).then(|| (t.poses.len() - 1) as f64 / t.fps)
}

/// Everything the graph streamed in.
#[derive(Default)]
pub struct Collected {
    /// Per dataset node.
    pub samples: BTreeMap<String, Dataset>,
    /// u and the object's radius and height per (tracker node, episode name).
    pub centres: BTreeMap<(String, String), (Point3<f64>, f64, f64)>,
    /// The ground-truth trajectories, by episode name.
    pub demos: BTreeMap<String, ObjectTrajectory>,
    /// First frames (color, mask, depth), by episode name.
    pub frames: BTreeMap<String, FirstFrame>,
}

/// Successes over trials for one task, and the trajectories Simulate discarded from its
/// training set.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Cell {
    pub successes: usize,
    pub trials: usize,
    pub discarded: usize,
    pub training_demos: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Row {
    pub table: String,
    pub method: String,
    pub tracker: String,
    pub robot: String,
    /// Per task.
    pub tasks: BTreeMap<String, Cell>,
}

/// One trained policy.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyRun {
    pub key: String,
    pub checkpoint: String,
    pub samples: usize,
    pub seconds: f64,
    pub final_trajectory_loss: Option<f64>,
    pub final_grasp_loss: Option<f64>,
}

/// One trial, as `results.json` lists it.
#[derive(Clone, Debug, Serialize, Deserialize)]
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
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub config: ExperimentConfig,
    pub tasks: Vec<String>,
    pub held_out: BTreeMap<String, Vec<String>>,
    pub rows: Vec<Row>,
    pub trials: Vec<TrialRow>,
    pub policies: Vec<PolicyRun>,
    pub seconds: f64,
}

/// A trial kept for the report's pictures.
pub struct Kept {
    pub row: String,
    pub record: TrialRecord,
    pub prediction: PolicyPrediction,
}

/// What one experiment run produced.
pub struct Outcome {
    pub results: Results,
    /// The first successful and the first failed trial of full PSI per task.
    pub examples: Vec<Kept>,
}

const TASKS: [&str; 4] = ["pick-place", "pour", "stir", "draw"];

struct Runner<'a> {
    cfg: &'a ExperimentConfig,
    data: &'a Collected,
    held_out: BTreeMap<String, Vec<String>>,
    policies: BTreeMap<String, Predictor>,
    runs: Vec<PolicyRun>,
    robots: BTreeMap<String, SimulatedRobot>,
    criteria: BTreeMap<String, TaskCriterion>,
    pretrained: Option<PathBuf>,
    rows: Vec<Row>,
    trials: Vec<TrialRow>,
    examples: Vec<Kept>,
    /// The dataset node whose held-out labels score the replayed demonstrations.
    labels_from: String,
    progress: &'a mut dyn FnMut(&str),
}

/// The held-out episodes of each task: the last `n` by episode number among those with a
/// first frame and ground truth.
pub fn held_out_split(data: &Collected, n: usize) -> BTreeMap<String, Vec<String>> {
    let mut by_task: BTreeMap<String, Vec<(u32, String)>> = BTreeMap::new();
    for (name, f) in &data.frames {
        if let (Some(task), true) = (&f.info.task, data.demos.contains_key(name)) {
            by_task
                .entry(task.clone())
                .or_default()
                .push((f.info.episode, name.clone()));
        }
    }
    by_task
        .into_iter()
        .map(|(t, mut v)| {
            v.sort();
            let keep = v.len().saturating_sub(n);
            (t, v.split_off(keep).into_iter().map(|(_, n)| n).collect())
        })
        .collect()
}

impl Runner<'_> {
    fn dataset(&self, node: &str) -> Result<&Dataset, String> {
        self.data.samples.get(node).ok_or_else(|| {
            format!(
                "no samples arrived from dataset node `{node}` (the `samples` input has: {:?})",
                self.data.samples.keys().collect::<Vec<_>>()
            )
        })
    }

    /// The training set of `task` from `node`: held-out episodes removed, Simulate's filter
    /// applied unless `unfiltered`, at most `demos`.
    fn training_set(
        &self,
        node: &str,
        task: &str,
        unfiltered: bool,
        demos: Option<usize>,
    ) -> Result<(Dataset, usize), String> {
        let ds = self.dataset(node)?;
        let held = self.held_out.get(task).cloned().unwrap_or_default();
        let mut all: Vec<&TrainingSample> = ds
            .samples
            .iter()
            .filter(|s| s.task.as_deref() == Some(task) && !held.contains(&s.episode))
            .collect();
        all.sort_by(|a, b| a.episode.cmp(&b.episode));
        let discarded = all.iter().filter(|s| !s.kept).count();
        let mut samples: Vec<TrainingSample> = all
            .into_iter()
            .filter(|s| unfiltered || s.kept)
            .cloned()
            .collect();
        if let Some(d) = demos {
            samples.truncate(d);
        }
        Ok((
            Dataset {
                width: ds.width,
                height: ds.height,
                anchors: ds.anchors,
                robot: ds.robot.clone(),
                samples,
            },
            discarded,
        ))
    }

    fn train_config(&self, schedule: Schedule, anchors: usize) -> TrainConfig {
        let t = &self.cfg.training;
        let mut c = TrainConfig {
            schedule,
            ..TrainConfig::default()
        };
        c.policy.width = t.width;
        c.policy.height = t.height;
        c.policy.base_channels = t.channels;
        c.policy.goal_skip = t.goal_skip;
        c.policy.anchors = anchors;
        c.optim.seed = t.seed;
        let lr = if c.schedule.name == Schedule::task().name {
            t.lr
        } else {
            self.cfg.pretraining.as_ref().and_then(|p| p.lr)
        };
        c.optim.lr = lr.unwrap_or(c.optim.lr);
        c
    }

    fn train(
        &mut self,
        key: &str,
        ds: &Dataset,
        schedule: Schedule,
        init: Option<PathBuf>,
    ) -> Result<(), String> {
        if self.policies.contains_key(key) {
            return Ok(());
        }
        if ds.samples.is_empty() {
            return Err(format!("policy `{key}`: no training samples"));
        }
        (self.progress)(&format!("training `{key}` on {} samples", ds.samples.len()));
        let cfg = self.train_config(schedule, ds.anchors);
        let dir = self.cfg.out.join("policies").join(key.replace('/', "_"));
        let t0 = Instant::now();
        let start = init.map(Start::From).unwrap_or(Start::Fresh);
        let trained = train(&cfg, ds, start, Some(&dir), &psi_imitate::device(), |_| {
            std::ops::ControlFlow::Continue(())
        })
        .map_err(|e| format!("policy `{key}`: {e}"))?;
        let last = |f: fn(&psi_imitate::train::EpochLoss) -> Option<f64>| {
            trained.info.history.iter().rev().find_map(f)
        };
        let _ = psi_imitate::plot::loss_curve(&trained.info.history, &dir.join("loss.png"));
        self.runs.push(PolicyRun {
            key: key.into(),
            checkpoint: dir.display().to_string(),
            samples: ds.samples.len(),
            seconds: t0.elapsed().as_secs_f64(),
            final_trajectory_loss: last(|l| l.trajectory),
            final_grasp_loss: last(|l| l.grasp),
        });
        self.policies
            .insert(key.into(), Predictor::new(trained.policy, trained.info));
        Ok(())
    }

    fn criterion(&mut self, task: &str) -> Result<TaskCriterion, String> {
        if let Some(c) = self.criteria.get(task) {
            return Ok(c.clone());
        }
        let c = match &self.cfg.criteria {
            Some(dir) => TaskCriterion::load(&dir.join(format!("{task}.yaml"))),
            None => TaskCriterion::shipped(task),
        }
        .map_err(|e| e.to_string())?;
        self.criteria.insert(task.into(), c.clone());
        Ok(c)
    }

    /// Run a row's trials on every held-out episode of `task`.
    #[allow(clippy::too_many_arguments)]
    fn trials(
        &mut self,
        table: &str,
        method: &str,
        key: &str,
        tracker: &str,
        robot: &str,
        task: &str,
        selection: Selection,
    ) -> Result<(usize, usize), String> {
        self.trials_of(table, method, Some(key), tracker, robot, task, selection)
    }

    /// The prediction for a held-out episode: the policy `key`'s, or (`None`) the replayed
    /// demonstration with the tracker's pair labels as grasp scores (the upper bound of what
    /// a perfect policy could do).
    fn predict(
        &self,
        key: Option<&str>,
        frame: &FirstFrame,
        demo: &ObjectTrajectory,
        centre: &Point3<f64>,
        labels_from: &str,
    ) -> Result<PolicyPrediction, String> {
        let info = &frame.info;
        let name = &info.name;
        let (waypoints, grasp_probabilities) = match key {
            Some(key) => {
                let goal = info
                    .goal_point_px
                    .ok_or_else(|| format!("episode `{name}` has no goal point"))?;
                let predictor = self
                    .policies
                    .get(key)
                    .ok_or_else(|| format!("policy `{key}` was not trained"))?;
                let p = predictor
                    .predict(
                        &frame.color.data,
                        &frame.mask.data,
                        frame.color.width,
                        frame.color.height,
                        [goal[0] as f32, goal[1] as f32],
                    )
                    .map_err(|e| e.to_string())?;
                (p.waypoints.to_vec(), p.grasp_probabilities)
            }
            None => {
                let anchored: Vec<psi_msgs::Pose> = crate::evaluate::anchored_at(demo, centre)
                    .iter()
                    .map(psi_msgs::Pose::from_isometry)
                    .collect();
                let w = psi_imitate::dataset::waypoints(&anchored)
                    .ok_or_else(|| format!("demonstration `{name}` is empty"))?;
                let labels = self
                    .dataset(labels_from)?
                    .samples
                    .iter()
                    .find(|s| &s.episode == name)
                    .map(|s| s.grasp.clone())
                    .unwrap_or_default();
                (w.to_vec(), labels)
            }
        };
        Ok(PolicyPrediction {
            episode: info.episode,
            name: name.clone(),
            task: info.task.clone(),
            waypoints,
            grasp_probabilities,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn trials_of(
        &mut self,
        table: &str,
        method: &str,
        key: Option<&str>,
        tracker: &str,
        robot: &str,
        task: &str,
        selection: Selection,
    ) -> Result<(usize, usize), String> {
        let names = self.held_out.get(task).cloned().unwrap_or_default();
        let criterion = self.criterion(task)?;
        if !self.robots.contains_key(robot) {
            let r = Robot::load(robot).map_err(|e| format!("robot `{robot}`: {e}"))?;
            self.robots.insert(
                robot.into(),
                SimulatedRobot::new(r, self.cfg.mode, self.cfg.table_z_m),
            );
        }
        let task_pace = self
            .cfg
            .duration_s
            .unwrap_or_else(|| demonstrated_duration_s(&self.data.demos, task, &names));
        let (mut ok, mut n) = (0, 0);
        for name in &names {
            let (Some(frame), Some(demo)) = (self.data.frames.get(name), self.data.demos.get(name))
            else {
                continue;
            };
            let duration_s = match (key, self.cfg.duration_s) {
                (None, None) => duration_of(demo).unwrap_or(task_pace),
                _ => task_pace,
            };
            let settings = TrialSettings {
                selection,
                grid: self.cfg.anchors.clone(),
                duration_s,
                seed: self.cfg.seed,
            };
            let info = &frame.info;
            let demo_u = demo
                .poses
                .first()
                .map(|p| Point3::from(p.translation))
                .unwrap_or_else(Point3::origin);
            let (centre, radius, height) = self
                .data
                .centres
                .get(&(tracker.to_string(), name.clone()))
                .copied()
                .unwrap_or((demo_u, demo.object_radius_m, demo.object_height_m));
            let prediction = self.predict(key, frame, demo, &centre, &self.labels_from.clone())?;
            let cloud = match &frame.depth {
                Some(d) => object_cloud(info, &d.data, &frame.mask.data, d.width, d.height)?,
                None => Vec::new(),
            };
            let camera = camera_to_base(info)
                .map(|c| Point3::from(c.translation.vector))
                .unwrap_or_else(|| Point3::new(0.0, 0.0, 1.0));
            let obs = Observation {
                prediction: &prediction,
                centre,
                object_radius_m: radius,
                object_height_m: height,
                cloud: &cloud,
                camera,
                object: info.object.as_deref(),
            };
            let arm = self.robots.get_mut(robot).ok_or_else(|| {
                format!("`{table}` row `{method}`: robot `{robot}` was never loaded")
            })?;
            let record = run_trial(arm, &obs, demo, Some(&criterion), &settings)
                .map_err(|e| e.to_string())?;
            let t = &record.trial;
            let end_err = match (
                prediction
                    .object_poses(&nalgebra::Isometry3::translation(
                        centre.x, centre.y, centre.z,
                    ))
                    .last(),
                crate::evaluate::anchored_at(demo, &centre).last(),
            ) {
                (Some(p), Some(d)) => (p.translation.vector - d.translation.vector).norm(),
                _ => f64::NAN,
            };
            self.trials.push(TrialRow {
                table: table.into(),
                method: method.into(),
                tracker: tracker.into(),
                robot: robot.into(),
                episode: name.clone(),
                task: task.into(),
                success: t.success,
                failure: t.failure.clone(),
                reason: t.reason.clone(),
                chosen_anchor: t.chosen.as_ref().map(|c| c.anchor),
                candidates: t.candidates,
                generator: t.generator.clone(),
                final_position_error_m: Some(end_err),
            });
            n += 1;
            ok += t.success as usize;
            if table == "ablation"
                && method == "full PSI"
                && !self.examples.iter().any(|k| {
                    k.prediction.task == prediction.task && k.record.trial.success == t.success
                })
            {
                self.examples.push(Kept {
                    row: format!("{method} ({tracker})"),
                    record,
                    prediction,
                });
            }
        }
        Ok((ok, n))
    }

    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        table: &str,
        method: &str,
        source: &Source,
        robot: &str,
        unfiltered: bool,
        demos: Option<usize>,
        selection: Selection,
        init: Option<PathBuf>,
        tag: &str,
    ) -> Result<(), String> {
        let mut row = Row {
            table: table.into(),
            method: method.into(),
            tracker: source.tracker.clone(),
            robot: robot.into(),
            tasks: BTreeMap::new(),
        };
        let tasks: Vec<String> = self.held_out.keys().cloned().collect();
        for task in tasks {
            let (ds, discarded) = self.training_set(&source.samples, &task, unfiltered, demos)?;
            // Fewer kept demonstrations than asked for: the same policy as the full set's.
            let (all, _) = self.training_set(&source.samples, &task, unfiltered, None)?;
            let demos = demos.filter(|&d| d < all.samples.len());
            let key = format!(
                "{}/{task}/{}{}{}",
                source.samples,
                if unfiltered { "unfiltered" } else { "filtered" },
                demos.map(|d| format!("-{d}demos")).unwrap_or_default(),
                tag
            );
            let (successes, trials) = if ds.samples.is_empty() {
                // No policy without training data: every held-out trial of the row fails.
                let names = self.held_out.get(&task).cloned().unwrap_or_default();
                for name in &names {
                    self.trials.push(TrialRow { table: table.into(), method: method.into(), tracker: source.tracker.clone(), robot: robot.into(), episode: name.clone(), task: task.clone(), success: false, failure: Some("no-policy".into()), reason: Some(format!("no training data: Simulate discarded all {discarded} training trajectories")), chosen_anchor: None, candidates: 0, generator: String::new(), final_position_error_m: None });
                }
                (0, names.len())
            } else {
                self.train(
                    &key,
                    &ds,
                    Schedule::task().scaled(self.cfg.training.epochs_scale),
                    init.clone(),
                )?;
                self.trials(
                    table,
                    method,
                    &key,
                    &source.tracker,
                    robot,
                    &task,
                    selection,
                )?
            };
            (self.progress)(&format!(
                "{table} · {method} ({}, {robot}) · {task}: {successes}/{trials}",
                source.tracker
            ));
            row.tasks.insert(
                task,
                Cell {
                    successes,
                    trials,
                    discarded,
                    training_demos: ds.samples.len(),
                },
            );
        }
        self.rows.push(row);
        Ok(())
    }
}

/// Run every configured experiment. `progress` gets one line per step.
pub fn run(
    cfg: &ExperimentConfig,
    data: &Collected,
    progress: &mut dyn FnMut(&str),
) -> Result<Outcome, String> {
    let t0 = Instant::now();
    let held_out = held_out_split(data, cfg.holdout);
    if held_out.values().all(Vec::is_empty) {
        return Err(format!(
            "no held-out episodes: {} first frames and {} ground-truth trajectories arrived (need both per episode, and `holdout` > 0)",
            data.frames.len(),
            data.demos.len()
        ));
    }
    let mut r = Runner {
        cfg,
        data,
        held_out: held_out.clone(),
        policies: BTreeMap::new(),
        runs: Vec::new(),
        robots: BTreeMap::new(),
        criteria: BTreeMap::new(),
        pretrained: None,
        rows: Vec::new(),
        trials: Vec::new(),
        examples: Vec::new(),
        labels_from: String::new(),
        progress,
    };
    // Pretraining first: every other row starts from it.
    if let Some(p) = &cfg.pretraining {
        let ds = r.dataset(&p.samples)?.kept();
        r.train(
            "pretrain",
            &ds,
            Schedule::pretrain().scaled(p.epochs_scale),
            None,
        )?;
        r.pretrained = Some(cfg.out.join("policies").join("pretrain"));
    }
    let init = r.pretrained.clone();
    let robot = cfg.robot.clone();
    // Diagnostics: the held-out demonstrations replayed (the prediction a perfect policy
    // would make), with the best-labelled and a random grasp: what execution allows.
    for s in &cfg.ablation {
        r.labels_from = s.samples.clone();
        for (method, sel) in [
            ("replayed demonstration", Selection::Policy),
            ("replayed demonstration, naive grasp", Selection::Random),
        ] {
            let mut row = Row {
                table: "diagnostics".into(),
                method: method.into(),
                tracker: s.tracker.clone(),
                robot: robot.clone(),
                tasks: BTreeMap::new(),
            };
            for task in r.held_out.keys().cloned().collect::<Vec<_>>() {
                let (successes, trials) =
                    r.trials_of("diagnostics", method, None, &s.tracker, &robot, &task, sel)?;
                (r.progress)(&format!(
                    "diagnostics · {method} ({}) · {task}: {successes}/{trials}",
                    s.tracker
                ));
                row.tasks.insert(
                    task,
                    Cell {
                        successes,
                        trials,
                        discarded: 0,
                        training_demos: 0,
                    },
                );
            }
            r.rows.push(row);
        }
    }
    for s in &cfg.reference {
        r.row(
            "diagnostics",
            &format!("full PSI, trained on `{}`", s.samples),
            s,
            &robot,
            false,
            None,
            Selection::Policy,
            init.clone(),
            "",
        )?;
    }
    for s in &cfg.ablation {
        r.row(
            "ablation",
            "no trajectory filtering",
            s,
            &robot,
            true,
            None,
            Selection::Policy,
            init.clone(),
            "",
        )?;
        r.row(
            "ablation",
            "naive grasp",
            s,
            &robot,
            false,
            None,
            Selection::Random,
            init.clone(),
            "",
        )?;
        r.row(
            "ablation",
            "full PSI",
            s,
            &robot,
            false,
            None,
            Selection::Policy,
            init.clone(),
            "",
        )?;
    }
    if let Some(sc) = &cfg.scaling {
        for &d in &sc.demos {
            r.row(
                "data scaling",
                &format!("{d} demos"),
                &sc.source,
                &robot,
                false,
                Some(d),
                Selection::Policy,
                init.clone(),
                "",
            )?;
        }
    }
    for e in &cfg.embodiments {
        r.row(
            "embodiments",
            &e.robot,
            &e.source,
            &e.robot,
            false,
            None,
            Selection::Policy,
            init.clone(),
            "",
        )?;
    }
    if let Some(p) = &cfg.pretraining {
        r.row(
            "pretraining",
            "from scratch",
            &p.compare,
            &robot,
            false,
            None,
            Selection::Policy,
            None,
            "-scratch",
        )?;
        r.row(
            "pretraining",
            "PSI pretraining",
            &p.compare,
            &robot,
            false,
            None,
            Selection::Policy,
            init.clone(),
            "",
        )?;
    }
    let tasks = TASKS
        .iter()
        .filter(|t| held_out.contains_key(**t))
        .map(|t| t.to_string())
        .chain(
            held_out
                .keys()
                .filter(|t| !TASKS.contains(&t.as_str()))
                .cloned(),
        )
        .collect();
    let results = Results {
        config: cfg.clone(),
        tasks,
        held_out,
        rows: r.rows,
        trials: r.trials,
        policies: r.runs,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok(Outcome {
        results,
        examples: r.examples,
    })
}

/// Where the report's files go.
pub fn report_paths(out: &Path) -> (PathBuf, PathBuf) {
    (out.join("results.json"), out.join("report.md"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo(name: &str, task: &str, frames: usize, fps: f64) -> (String, ObjectTrajectory) {
        let t = ObjectTrajectory {
            episode: 0,
            name: name.into(),
            task: Some(task.into()),
            fps,
            poses: vec![psi_msgs::Pose::from_isometry(&nalgebra::Isometry3::identity()); frames],
            object_radius_m: 0.03,
            object_height_m: 0.1,
            source: "ground-truth".into(),
            obstacles: Vec::new(),
        };
        (name.into(), t)
    }

    #[test]
    fn execution_takes_the_median_pace_of_the_training_demonstrations() {
        let demos: BTreeMap<String, ObjectTrajectory> = [
            demo("pour-0", "pour", 121, 30.0),
            demo("pour-1", "pour", 181, 30.0),
            demo("pour-2", "pour", 151, 30.0),
            // Held out: its length must not count.
            demo("pour-3", "pour", 601, 30.0),
            demo("stir-0", "stir", 301, 30.0),
        ]
        .into_iter()
        .collect();
        let d = demonstrated_duration_s(&demos, "pour", &["pour-3".to_string()]);
        assert!((d - 5.0).abs() < 1e-9, "{d}");
        assert!((demonstrated_duration_s(&demos, "stir", &[]) - 10.0).abs() < 1e-9);
        // No demonstrations of a task: the old fixed 4 s.
        assert_eq!(demonstrated_duration_s(&demos, "draw", &[]), 4.0);
        assert_eq!(duration_of(&demo("x", "pour", 1, 30.0).1), None);
    }
}
