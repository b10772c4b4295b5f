//! The paper's experiments (§4) on synthetic demonstrations: from what a graph streamed in
//! (training samples per dataset node, trajectories per tracker, the held-out episodes' first
//! frames and their ground truth) to a [`Plan`] — the training jobs of every row's policies,
//! the prediction requests, the trials — and, once the trials' outcomes are back, to the
//! tables' rows ([`tabulate`]).
//!
//! Per task, the last `validation + test` episodes (by episode number) are held out; every
//! policy trains on the others. The first `validation` of the held-out episodes are the
//! *validation* split, which tuning may look at; the last `test` are the *test* split, which
//! the tables report and nobody tunes on. The synthetic episodes' seeds are consecutive
//! (`capture.synthetic`'s `seed` + index), so the three splits come from disjoint seed
//! ranges. Every cell gives both splits, the test rate's 95 % Wilson interval and, on the
//! test split, the row paired with full PSI of the same tracker ([`crate::stats`]). Rows (each also counts the training trajectories Simulate
//! discarded):
//! * **ablation**, per tracker: no trajectory filtering (trained on every trajectory), naive
//!   grasp (the full policy, a random candidate grasp), full PSI;
//! * **data scaling**: full PSI on the first n kept demonstrations;
//! * **embodiments**: full PSI with each robot's own labels, executed on that robot;
//! * **pretraining**: from scratch vs from the PSI-pretrained checkpoint (the default start of
//!   every other row when a pretraining set is given).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Point3;
use psi_execute::evaluate::TrialRecord;
use psi_execute::select::Selection;
pub use psi_execute::trials::TrialRow;
use psi_execute::trials::{TrialOutcome, TrialSpec};
use psi_geometry::FirstFrame;
use psi_imitate::dataset::{Dataset, TrainingSample};
use psi_imitate::job::{PredictionRequest, StartWeights, TrainedPolicy, TrainingJob};
use psi_imitate::train::Schedule;
use psi_imitate::trainer::TrainConfig;
use psi_msgs::{ObjectTrajectory, PolicyPrediction};
use psi_sim::{AnchorGrid, Mode};
use serde::{Deserialize, Serialize};

use crate::grasp_head::{GraspHeadScore, GraspLabels, score};
use crate::stats::{Paired, Rate, wilson};

/// Which dataset node (of the `samples` input) and tracker node (of `trajectories`) a row uses.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// The `imitate.dataset` node whose samples train the policy.
    pub samples: String,
    /// The tracker node whose trajectories gave u (and the training trajectories).
    pub tracker: String,
}

/// One generalisation row: `source`'s full PSI policy on the episodes whose
/// `EpisodeInfo::variant` is `variant`, their first pose from `source.tracker`.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Generalisation {
    /// The row's name in the table (`held-out objects`).
    pub method: String,
    /// The capture variant (`capture.synthetic`'s `variant`).
    pub variant: String,
    #[serde(flatten)]
    pub source: Source,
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
    /// The pretrained policy's name on the `pretrained` input (an `imitate.job` node's `key`,
    /// trained by an `imitate.train` node).
    #[serde(default = "pretrain_key")]
    pub policy: String,
    /// The row that is trained twice, from scratch and from the pretrained checkpoint.
    pub compare: Source,
}

fn pretrain_key() -> String {
    "pretrain".into()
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
    /// The task schedule's learning rate (unset: the paper's 1e-4).
    pub lr: Option<f64>,
    pub seed: u64,
    /// A linear path from the goal features to the waypoints, fitted by least squares before
    /// training (`psi_imitate::net::PolicyConfig::goal_skip`; not the paper's network).
    pub goal_skip: bool,
    /// The grasp-head stage's epochs, replacing the task schedule's 500 × `epochs_scale`: the
    /// head trains alone on cached features, so its epochs cost little.
    pub grasp_epochs: Option<usize>,
    /// The grasp-head stage's learning rate as a multiple of `lr` (unset: the paper's 0.1).
    pub grasp_lr_scale: Option<f64>,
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
            grasp_epochs: None,
            grasp_lr_scale: None,
        }
    }
}

/// `eval.plan`'s config: the experiments to run.
#[derive(Clone, Debug, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Validation episodes per task: the first of the held-out episodes, which tuning may
    /// look at.
    pub validation: usize,
    /// Test episodes per task: the last ones, after the validation split; the tables report
    /// them and nothing is tuned on them (the paper ran 20 real trials).
    pub test: usize,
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
    /// Generalisation rows: a full PSI policy run on the episodes of a capture variant
    /// (held-out objects, a moved camera), which nothing trains or tunes on.
    #[serde(default)]
    pub generalisation: Vec<Generalisation>,
    /// Seeds the naive baseline's grasp choice.
    #[serde(default)]
    pub seed: u64,
}

impl ExperimentConfig {
    /// Every (dataset node, tracker node) pair a row reads, in the config's order.
    pub fn sources(&self) -> Vec<&Source> {
        let mut all: Vec<&Source> = self.ablation.iter().collect();
        all.extend(self.scaling.as_ref().map(|s| &s.source));
        all.extend(self.embodiments.iter().map(|e| &e.source));
        all.extend(self.pretraining.as_ref().map(|p| &p.compare));
        all.extend(&self.reference);
        all.extend(self.generalisation.iter().map(|g| &g.source));
        all
    }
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
    /// Successes on the test split.
    pub successes: usize,
    /// Trials on the test split.
    pub trials: usize,
    /// The test rate's 95 % Wilson interval.
    pub interval: [f64; 2],
    /// The validation split.
    pub validation: Rate,
    /// This row against full PSI with the same tracker, paired over the test episodes (none
    /// for full PSI itself and for trackers without a full PSI row).
    pub vs_full_psi: Option<Paired>,
    /// Test-time simulation rows: against the same row's policy selecting by its grasp head
    /// alone (full PSI for the ablation's), paired over the test episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vs_grasp_head: Option<Paired>,
    /// Embodiment rows: the test episodes whose trajectory the ablation's robot (the xArm7)
    /// can perform, as the paper filters them before comparing embodiments.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefiltered: Option<Rate>,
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

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub config: ExperimentConfig,
    pub tasks: Vec<String>,
    /// Every held-out episode per task, validation and test.
    pub held_out: BTreeMap<String, Vec<String>>,
    /// The test split per task (the rest of `held_out` is validation).
    pub test: BTreeMap<String, Vec<String>>,
    pub rows: Vec<Row>,
    /// Full PSI's grasp head on the test split, per tracker and task, against its baselines.
    pub grasp_head: Vec<GraspHeadScore>,
    /// Per capture variant (generalisation rows), its episodes per task.
    #[serde(default)]
    pub variants: BTreeMap<String, BTreeMap<String, Vec<String>>>,
    /// Per test-time simulation row, what its rehearsals cost.
    #[serde(default)]
    pub test_time_simulation: Vec<RehearsalCost>,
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

/// The method of the ablation's test-time simulation row, and how the other tables' rows
/// with it end.
pub const TTS: &str = "test-time simulation";
const TTS_SUFFIX: &str = ", test-time simulation";

/// What test-time simulation cost in one row: its trials, the candidates they rehearsed and
/// the seconds that took.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RehearsalCost {
    pub table: String,
    pub method: String,
    pub tracker: String,
    pub trials: usize,
    pub rehearsals: usize,
    pub seconds: f64,
}

/// The held-out episodes of each task: the last `n` by episode number among those with a
/// first frame and ground truth and no variant (a variant's episodes are held out whole).
pub fn held_out_split(data: &Collected, n: usize) -> BTreeMap<String, Vec<String>> {
    episodes_by_task(data, None)
        .into_iter()
        .map(|(t, mut v)| {
            let keep = v.len().saturating_sub(n);
            (t, v.split_off(keep))
        })
        .collect()
}

/// The episodes of capture variant `variant` per task (those with a first frame and ground
/// truth), by episode number.
pub fn variant_episodes(data: &Collected, variant: &str) -> BTreeMap<String, Vec<String>> {
    episodes_by_task(data, Some(variant))
}

/// Per task, by episode number, the episodes with a first frame and ground truth whose
/// variant is `variant` (`None`: the training-like ones).
fn episodes_by_task(data: &Collected, variant: Option<&str>) -> BTreeMap<String, Vec<String>> {
    let mut by_task: BTreeMap<String, Vec<(u32, String)>> = BTreeMap::new();
    for (name, f) in &data.frames {
        if let (Some(task), true) = (&f.info.task, data.demos.contains_key(name))
            && f.info.variant.as_deref() == variant
        {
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
            (t, v.into_iter().map(|(_, n)| n).collect())
        })
        .collect()
}

/// The test split of each task: the last `test` of its held-out episodes (which
/// [`held_out_split`] lists by episode number).
pub fn test_split(
    held_out: &BTreeMap<String, Vec<String>>,
    test: usize,
) -> BTreeMap<String, Vec<String>> {
    held_out
        .iter()
        .map(|(t, v)| (t.clone(), v[v.len().saturating_sub(test)..].to_vec()))
        .collect()
}

/// A row's cell as planned: which trials count in it, and its training set's size.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PlannedCell {
    pub trials: Vec<usize>,
    pub discarded: usize,
    pub training_demos: usize,
}

/// A row as planned.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PlannedRow {
    pub table: String,
    pub method: String,
    pub tracker: String,
    pub robot: String,
    pub tasks: BTreeMap<String, PlannedCell>,
}

/// What the evaluation will run, for the report: the rows, the trials that fail without
/// running (a row without training data), the policies in training order.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Plan {
    pub config: ExperimentConfig,
    pub tasks: Vec<String>,
    /// Every held-out episode per task, validation and test.
    pub held_out: BTreeMap<String, Vec<String>>,
    /// The test split per task (the rest of `held_out` is validation).
    pub test: BTreeMap<String, Vec<String>>,
    pub rows: Vec<PlannedRow>,
    /// The labels full PSI's grasp head is scored on, per ablation tracker and task.
    pub grasp_labels: Vec<GraspLabels>,
    /// Per tracker and task, the test episodes whose trajectory Simulate keeps on the
    /// ablation's robot (the embodiment table's filter).
    #[serde(default)]
    pub feasible_on_robot: BTreeMap<String, BTreeMap<String, Vec<String>>>,
    /// Per capture variant (generalisation rows), its episodes per task: test episodes all.
    #[serde(default)]
    pub variants: BTreeMap<String, BTreeMap<String, Vec<String>>>,
    /// Trials that need no run (no policy), by id.
    pub settled: BTreeMap<usize, TrialRow>,
    /// How many trials `execute.trials` runs.
    pub trials: usize,
    /// Every policy, in plan order (the pretrained one first, when there is one).
    pub policies: Vec<String>,
}

psi_msgs::json_payload!(Plan, "psi.eval.Plan", no_schema);

/// Everything the plan sends.
pub struct Planned {
    pub jobs: Vec<TrainingJob>,
    pub requests: Vec<PredictionRequest>,
    pub trials: Vec<TrialSpec>,
    pub plan: Plan,
}

struct Planner<'a> {
    cfg: &'a ExperimentConfig,
    data: &'a Collected,
    pretrained: Option<&'a TrainedPolicy>,
    held_out: BTreeMap<String, Vec<String>>,
    jobs: Vec<TrainingJob>,
    requests: Vec<PredictionRequest>,
    trials: Vec<TrialSpec>,
    settled: BTreeMap<usize, TrialRow>,
    rows: Vec<PlannedRow>,
    next_id: usize,
    /// The dataset node whose held-out labels score the replayed demonstrations.
    labels_from: String,
    /// Where the rows being planned run, per task, when not on the held-out episodes (a
    /// generalisation row's variant episodes).
    runs_on: Option<BTreeMap<String, Vec<String>>>,
}

impl Planner<'_> {
    fn is_variant(&self, episode: &str) -> bool {
        self.data
            .frames
            .get(episode)
            .is_some_and(|f| f.info.variant.is_some())
    }

    /// The episodes a row's trials run on for `task`.
    fn trial_episodes(&self, task: &str) -> Vec<String> {
        self.runs_on
            .as_ref()
            .unwrap_or(&self.held_out)
            .get(task)
            .cloned()
            .unwrap_or_default()
    }

    /// What the grasp head of `source`'s full PSI row on `task` is scored against: the
    /// anchors' feasible rates over the kept training trajectories, and the validation and
    /// test episodes' labels.
    fn grasp_labels(
        &self,
        source: &Source,
        task: &str,
        test: &[String],
    ) -> Result<GraspLabels, String> {
        let (train, _) = self.training_set(&source.samples, task, false, None)?;
        let ds = self.dataset(&source.samples)?;
        let n = train.samples.len().max(1) as f64;
        let prior = (0..ds.anchors)
            .map(|k| {
                let ok = train
                    .samples
                    .iter()
                    .filter(|s| s.grasp.get(k) >= Some(&0.5));
                ok.count() as f64 / n
            })
            .collect();
        let held = self.held_out.get(task).cloned().unwrap_or_default();
        let labels_of = |keep: &dyn Fn(&str) -> bool| -> BTreeMap<String, Vec<bool>> {
            ds.samples
                .iter()
                .filter(|s| keep(&s.episode))
                .map(|s| {
                    (
                        s.episode.clone(),
                        s.grasp.iter().map(|&g| g >= 0.5).collect(),
                    )
                })
                .collect()
        };
        Ok(GraspLabels {
            samples: source.samples.clone(),
            tracker: source.tracker.clone(),
            task: task.into(),
            prior,
            test: labels_of(&|e| test.iter().any(|t| t == e)),
            validation: labels_of(&|e| held.iter().any(|h| h == e) && !test.iter().any(|t| t == e)),
        })
    }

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
            .filter(|s| {
                s.task.as_deref() == Some(task)
                    && !held.contains(&s.episode)
                    && !self.is_variant(&s.episode)
            })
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

    fn train_config(&self, anchors: usize) -> TrainConfig {
        let t = &self.cfg.training;
        let mut schedule = Schedule::task().scaled(t.epochs_scale);
        if let Some(head) = schedule.stages.iter_mut().find(|s| s.grasp_head_only) {
            head.epochs = t.grasp_epochs.unwrap_or(head.epochs).max(1);
            head.lr_scale = t.grasp_lr_scale.unwrap_or(head.lr_scale);
        }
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
        c.optim.lr = t.lr.unwrap_or(c.optim.lr);
        c
    }

    /// A training job for policy `key` (once: rows sharing a policy share its job).
    fn job(&mut self, key: &str, ds: Dataset, pretrained: bool) -> Result<(), String> {
        if self.jobs.iter().any(|j| j.key == key) {
            return Ok(());
        }
        let init = match (pretrained, self.pretrained) {
            (false, _) => None,
            (true, Some(p)) => Some(StartWeights {
                name: p.key.clone(),
                safetensors: p.safetensors.clone(),
            }),
            (true, None) => {
                return Err(format!(
                    "policy `{key}` starts from the pretrained policy, and none arrived on `pretrained`"
                ));
            }
        };
        let config = self.train_config(ds.anchors);
        self.jobs.push(TrainingJob {
            key: key.into(),
            config,
            dataset: ds,
            init,
        });
        Ok(())
    }

    /// The replayed demonstration as a prediction: its anchored waypoints, with the
    /// tracker's pair labels as grasp scores (the upper bound of what a perfect policy could
    /// do).
    fn replayed(
        &self,
        frame: &FirstFrame,
        demo: &ObjectTrajectory,
        centre: &Point3<f64>,
    ) -> Result<PolicyPrediction, String> {
        let info = &frame.info;
        let name = &info.name;
        let anchored: Vec<psi_msgs::Pose> = psi_execute::evaluate::anchored_at(demo, centre)
            .iter()
            .map(psi_msgs::Pose::from_isometry)
            .collect();
        let w = psi_imitate::dataset::waypoints(&anchored)
            .ok_or_else(|| format!("demonstration `{name}` is empty"))?;
        let labels = self
            .dataset(&self.labels_from)?
            .samples
            .iter()
            .find(|s| &s.episode == name)
            .map(|s| s.grasp.clone())
            .unwrap_or_default();
        Ok(PolicyPrediction {
            episode: info.episode,
            name: name.clone(),
            task: info.task.clone(),
            waypoints: w.to_vec(),
            grasp_probabilities: labels,
            policy: None,
        })
    }

    /// Plan a row's trials on every held-out episode of `task`; their ids.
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
    ) -> Result<Vec<usize>, String> {
        let names = self.trial_episodes(task);
        // The pace of the training demonstrations: neither the held-out nor a variant's.
        let mut unseen = self.held_out.get(task).cloned().unwrap_or_default();
        unseen.extend(
            self.data
                .frames
                .keys()
                .filter(|e| self.is_variant(e))
                .cloned(),
        );
        let task_pace = self
            .cfg
            .duration_s
            .unwrap_or_else(|| demonstrated_duration_s(&self.data.demos, task, &unseen));
        let mut ids = Vec::new();
        for name in &names {
            let (Some(frame), Some(demo)) = (self.data.frames.get(name), self.data.demos.get(name))
            else {
                continue;
            };
            let duration_s = match (key, self.cfg.duration_s) {
                (None, None) => duration_of(demo).unwrap_or(task_pace),
                _ => task_pace,
            };
            // Only what the row's tracker produced: never the ground truth in its place.
            let (centre, radius, height) = self
                .data
                .centres
                .get(&(tracker.to_string(), name.clone()))
                .copied()
                .ok_or_else(|| {
                    format!(
                        "tracker `{tracker}` sent no trajectory for held-out episode `{name}` \
                         (the `{table}` row `{method}` needs its first pose)"
                    )
                })?;
            let prediction = match key {
                Some(key) => {
                    frame
                        .info
                        .goal_point_px
                        .ok_or_else(|| format!("episode `{name}` has no goal point"))?;
                    self.requests.push(PredictionRequest {
                        policy: key.into(),
                        episode: name.clone(),
                    });
                    None
                }
                None => Some(self.replayed(frame, demo, &centre)?),
            };
            let id = self.next_id;
            self.next_id += 1;
            self.trials.push(TrialSpec {
                id,
                table: table.into(),
                method: method.into(),
                tracker: tracker.into(),
                robot: robot.into(),
                episode: name.clone(),
                task: task.into(),
                selection,
                mode: self.cfg.mode,
                table_z_m: self.cfg.table_z_m,
                anchors: self.cfg.anchors.clone(),
                seed: self.cfg.seed,
                duration_s,
                policy: key.map(String::from),
                prediction,
                centre: [centre.x, centre.y, centre.z],
                object_radius_m: radius,
                object_height_m: height,
                demo: demo.clone(),
                keep_detail: table == "ablation" && method == "full PSI",
            });
            ids.push(id);
        }
        Ok(ids)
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
        pretrained: bool,
        tag: &str,
    ) -> Result<(), String> {
        let mut row = PlannedRow {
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
            let training_demos = ds.samples.len();
            let ids = if ds.samples.is_empty() {
                // No policy without training data: every held-out trial of the row fails.
                let names = self.trial_episodes(&task);
                let mut ids = Vec::new();
                for name in &names {
                    let id = self.next_id;
                    self.next_id += 1;
                    self.settled.insert(
                        id,
                        TrialRow {
                            table: table.into(),
                            method: method.into(),
                            tracker: source.tracker.clone(),
                            robot: robot.into(),
                            episode: name.clone(),
                            task: task.clone(),
                            success: false,
                            failure: Some("no-policy".into()),
                            reason: Some(format!(
                                "no training data: Simulate discarded all {discarded} training trajectories"
                            )),
                            chosen_anchor: None,
                            candidates: 0,
                            generator: String::new(),
                            final_position_error_m: None,
                            rehearsals: 0,
                            grasp_probabilities: Vec::new(),
                        },
                    );
                    ids.push(id);
                }
                ids
            } else {
                self.job(&key, ds, pretrained)?;
                self.trials_of(
                    table,
                    method,
                    Some(&key),
                    &source.tracker,
                    robot,
                    &task,
                    selection,
                )?
            };
            row.tasks.insert(
                task,
                PlannedCell {
                    trials: ids,
                    discarded,
                    training_demos,
                },
            );
        }
        self.rows.push(row);
        Ok(())
    }
}

/// Plan every configured experiment from what the graph streamed in (`pretrained`: the
/// pretrained policy, when the config has `pretraining`).
pub fn plan(
    cfg: &ExperimentConfig,
    data: &Collected,
    pretrained: Option<&TrainedPolicy>,
) -> Result<Planned, String> {
    let held_out = held_out_split(data, cfg.validation + cfg.test);
    let test = test_split(&held_out, cfg.test);
    if test.values().all(Vec::is_empty) {
        return Err(format!(
            "no test episodes: {} first frames and {} ground-truth trajectories arrived (need both per episode, and `test` > 0)",
            data.frames.len(),
            data.demos.len()
        ));
    }
    if let (Some(p), Some(got)) = (&cfg.pretraining, pretrained)
        && got.key != p.policy
    {
        return Err(format!(
            "`pretraining.policy` is `{}`, the policy on `pretrained` is `{}`",
            p.policy, got.key
        ));
    }
    if let Some(p) = pretrained {
        // Fine-tuning needs the same network: say so now, naming both ends, rather than
        // in the middle of training.
        let info = psi_imitate::trainer::checkpoint_info_of(&p.safetensors, Path::new(&p.key))
            .map_err(|e| format!("the pretrained policy: {e}"))?;
        let t = &cfg.training;
        let n = &info.config.policy;
        if (n.width, n.height, n.base_channels, n.goal_skip)
            != (t.width, t.height, t.channels, t.goal_skip)
        {
            return Err(format!(
                "the pretrained policy `{}` is a {}×{} network of base width {} (goal skip {}), `training` asks for {}×{}, width {} (goal skip {}): give the pretraining job the same `width`, `height`, `channels` and `goal_skip`",
                p.key,
                n.width,
                n.height,
                n.base_channels,
                n.goal_skip,
                t.width,
                t.height,
                t.channels,
                t.goal_skip
            ));
        }
    }
    let mut r = Planner {
        cfg,
        data,
        pretrained,
        held_out: held_out.clone(),
        jobs: Vec::new(),
        requests: Vec::new(),
        trials: Vec::new(),
        settled: BTreeMap::new(),
        rows: Vec::new(),
        next_id: 0,
        labels_from: String::new(),
        runs_on: None,
    };
    // Every other row starts from the pretrained policy, when there is one.
    let init = cfg.pretraining.is_some();
    let robot = cfg.robot.clone();
    // Diagnostics: the held-out demonstrations replayed (the prediction a perfect policy
    // would make), with the best-labelled and a random grasp: what execution allows.
    for s in &cfg.ablation {
        r.labels_from = s.samples.clone();
        for (method, sel) in [
            ("replayed demonstration", Selection::Policy),
            ("replayed demonstration, naive grasp", Selection::Random),
        ] {
            let mut row = PlannedRow {
                table: "diagnostics".into(),
                method: method.into(),
                tracker: s.tracker.clone(),
                robot: robot.clone(),
                tasks: BTreeMap::new(),
            };
            for task in r.held_out.keys().cloned().collect::<Vec<_>>() {
                let ids =
                    r.trials_of("diagnostics", method, None, &s.tracker, &robot, &task, sel)?;
                row.tasks.insert(
                    task,
                    PlannedCell {
                        trials: ids,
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
            init,
            "",
        )?;
    }
    for s in &cfg.ablation {
        for (method, unfiltered, sel) in [
            ("no trajectory filtering", true, Selection::Policy),
            ("naive grasp", false, Selection::Random),
            ("full PSI", false, Selection::Policy),
            // Beyond the paper: full PSI's policy, its candidates rehearsed in simulation.
            (TTS, false, Selection::Simulated),
        ] {
            r.row(
                "ablation", method, s, &robot, unfiltered, None, sel, init, "",
            )?;
        }
    }
    // Generalisation: full PSI's policy (the same job) on each variant's episodes.
    let mut variants = BTreeMap::new();
    for g in &cfg.generalisation {
        let episodes = variant_episodes(data, &g.variant);
        if episodes.values().all(Vec::is_empty) {
            return Err(format!(
                "generalisation row `{}`: no episode of variant `{}` arrived (a capture with `variant: {}` must feed `episode` and `demos`)",
                g.method, g.variant, g.variant
            ));
        }
        r.runs_on = Some(episodes.clone());
        r.row(
            "generalisation",
            &g.method,
            &g.source,
            &robot,
            false,
            None,
            Selection::Policy,
            init,
            "",
        )?;
        r.runs_on = None;
        variants.insert(g.variant.clone(), episodes);
    }
    // Every table's rows twice: by the grasp head, and with test-time simulation (the same
    // policy, its candidates rehearsed), the row's name then ending in TTS.
    let both = [(Selection::Policy, ""), (Selection::Simulated, TTS_SUFFIX)];
    if let Some(sc) = &cfg.scaling {
        for &d in &sc.demos {
            for (sel, suffix) in both {
                r.row(
                    "data scaling",
                    &format!("{d} demos{suffix}"),
                    &sc.source,
                    &robot,
                    false,
                    Some(d),
                    sel,
                    init,
                    "",
                )?;
            }
        }
    }
    for e in &cfg.embodiments {
        for (sel, suffix) in both {
            r.row(
                "embodiments",
                &format!("{}{suffix}", e.robot),
                &e.source,
                &e.robot,
                false,
                None,
                sel,
                init,
                "",
            )?;
        }
    }
    if let Some(p) = &cfg.pretraining {
        for (sel, suffix) in both {
            r.row(
                "pretraining",
                &format!("from scratch{suffix}"),
                &p.compare,
                &robot,
                false,
                None,
                sel,
                false,
                "-scratch",
            )?;
            r.row(
                "pretraining",
                &format!("PSI pretraining{suffix}"),
                &p.compare,
                &robot,
                false,
                None,
                sel,
                true,
                "",
            )?;
        }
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
    let mut grasp_labels = Vec::new();
    let mut feasible_on_robot: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for s in &cfg.ablation {
        for (task, names) in &test {
            grasp_labels.push(r.grasp_labels(s, task, names)?);
            let kept = r
                .dataset(&s.samples)?
                .samples
                .iter()
                .filter(|x| x.kept && names.contains(&x.episode))
                .map(|x| x.episode.clone())
                .collect();
            feasible_on_robot
                .entry(s.tracker.clone())
                .or_default()
                .insert(task.clone(), kept);
        }
    }
    let policies = pretrained
        .map(|p| p.key.clone())
        .into_iter()
        .chain(r.jobs.iter().map(|j| j.key.clone()))
        .collect();
    let plan = Plan {
        config: cfg.clone(),
        tasks,
        held_out,
        test,
        rows: r.rows,
        grasp_labels,
        feasible_on_robot,
        variants,
        settled: r.settled,
        trials: r.trials.len(),
        policies,
    };
    Ok(Planned {
        jobs: r.jobs,
        requests: r.requests,
        trials: r.trials,
        plan,
    })
}

/// The tables from the plan and every trial's outcome: the report's [`Outcome`].
/// `policies` are the trained policies' summaries (in any order).
pub fn tabulate(
    plan: &Plan,
    outcomes: &BTreeMap<usize, TrialOutcome>,
    policies: &BTreeMap<String, PolicyRun>,
    seconds: f64,
) -> Result<Outcome, String> {
    let missing: Vec<usize> = (0..plan.trials + plan.settled.len())
        .filter(|id| !outcomes.contains_key(id) && !plan.settled.contains_key(id))
        .collect();
    if let Some(first) = missing.first() {
        return Err(format!(
            "{} of the plan's trials have no outcome (the first: trial {first})",
            missing.len()
        ));
    }
    let row_of = |id: &usize| -> Option<&TrialRow> {
        plan.settled
            .get(id)
            .or_else(|| outcomes.get(id).map(|o| &o.row))
    };
    // A variant's episodes are test episodes: nothing trains or tunes on them.
    let variant_of = |t: &TrialRow| {
        plan.variants.iter().find_map(|(v, by_task)| {
            by_task
                .get(&t.task)
                .is_some_and(|e| e.contains(&t.episode))
                .then_some(v.as_str())
        })
    };
    let is_test = |t: &TrialRow| {
        plan.test
            .get(&t.task)
            .is_some_and(|v| v.contains(&t.episode))
            || variant_of(t).is_some()
    };
    // Each planned cell's test trials as (episode, success), for the paired tests; a
    // variant's episode pairs with the training-like episode of its seed (its name without
    // the `-<variant>` ending: the same scene and motion).
    let test_outcomes = |pr: &PlannedRow, task: &str| -> Vec<(String, bool)> {
        pr.tasks
            .get(task)
            .map(|c| {
                c.trials
                    .iter()
                    .filter_map(row_of)
                    .filter(|t| is_test(t))
                    .map(|t| {
                        let seed_of = variant_of(t)
                            .and_then(|v| t.episode.strip_suffix(&format!("-{v}")))
                            .unwrap_or(&t.episode);
                        (seed_of.to_string(), t.success)
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    let mut rows = Vec::new();
    let mut trials = Vec::new();
    for pr in &plan.rows {
        // A generalisation row is paired with full PSI of the same policy (the ablation
        // source with its dataset), on the training-like episodes of the same seeds.
        let tracker = match pr.table.as_str() {
            "generalisation" => plan
                .config
                .generalisation
                .iter()
                .find(|g| g.method == pr.method)
                .and_then(|g| {
                    plan.config
                        .ablation
                        .iter()
                        .find(|a| a.samples == g.source.samples)
                })
                .map_or(pr.tracker.as_str(), |a| a.tracker.as_str()),
            _ => pr.tracker.as_str(),
        };
        let full_psi = plan.rows.iter().find(|f| {
            (f.table.as_str(), f.method.as_str()) == ("ablation", "full PSI")
                && f.tracker == tracker
                && f.robot == plan.config.robot
        });
        // A test-time simulation row's counterpart: the same policy by its grasp head.
        let base = match pr.method.strip_suffix(TTS_SUFFIX) {
            Some(base) => Some(base),
            None => (pr.method == TTS).then_some("full PSI"),
        };
        let by_grasp_head = base.and_then(|base| {
            plan.rows.iter().find(|b| {
                b.table == pr.table
                    && b.method == base
                    && b.tracker == pr.tracker
                    && b.robot == pr.robot
            })
        });
        let mut tasks = BTreeMap::new();
        for (task, c) in &pr.tasks {
            let (mut test, mut validation) = ((0, 0), (0, 0));
            for t in c.trials.iter().filter_map(row_of) {
                let tally = if is_test(t) {
                    &mut test
                } else {
                    &mut validation
                };
                tally.0 += t.success as usize;
                tally.1 += 1;
                trials.push(t.clone());
            }
            let vs_full_psi = full_psi
                .filter(|f| !std::ptr::eq(*f, pr))
                .map(|f| Paired::of(&test_outcomes(pr, task), &test_outcomes(f, task)));
            let vs_grasp_head = by_grasp_head
                .map(|b| Paired::of(&test_outcomes(pr, task), &test_outcomes(b, task)));
            let prefiltered = (pr.table == "embodiments")
                .then(|| plan.feasible_on_robot.get(&pr.tracker)?.get(task))
                .flatten()
                .map(|keep| {
                    let t = test_outcomes(pr, task);
                    let kept: Vec<&(String, bool)> =
                        t.iter().filter(|(e, _)| keep.contains(e)).collect();
                    Rate::new(kept.iter().filter(|(_, s)| *s).count(), kept.len())
                });
            tracing::info!(
                "{} · {} ({}, {}) · {task}: test {}/{}, validation {}/{}",
                pr.table,
                pr.method,
                pr.tracker,
                pr.robot,
                test.0,
                test.1,
                validation.0,
                validation.1
            );
            tasks.insert(
                task.clone(),
                Cell {
                    successes: test.0,
                    trials: test.1,
                    interval: wilson(test.0, test.1),
                    validation: Rate::new(validation.0, validation.1),
                    vs_full_psi,
                    vs_grasp_head,
                    prefiltered,
                    discarded: c.discarded,
                    training_demos: c.training_demos,
                },
            );
        }
        rows.push(Row {
            table: pr.table.clone(),
            method: pr.method.clone(),
            tracker: pr.tracker.clone(),
            robot: pr.robot.clone(),
            tasks,
        });
    }
    let test_time_simulation = plan
        .rows
        .iter()
        .filter(|pr| pr.method == TTS || pr.method.ends_with(TTS_SUFFIX))
        .map(|pr| {
            let ids: Vec<usize> = pr.tasks.values().flat_map(|c| c.trials.clone()).collect();
            let ran: Vec<&TrialOutcome> = ids.iter().filter_map(|i| outcomes.get(i)).collect();
            RehearsalCost {
                table: pr.table.clone(),
                method: pr.method.clone(),
                tracker: pr.tracker.clone(),
                trials: ran.len(),
                rehearsals: ran.iter().map(|o| o.row.rehearsals).sum(),
                seconds: ran.iter().map(|o| o.rehearsal_s).sum(),
            }
        })
        .collect();
    // Full PSI's grasp head per tracker, task and split, on its trials' predictions.
    let grasp_head = ["test", "validation"]
        .iter()
        .flat_map(|split| plan.grasp_labels.iter().map(move |gl| (*split, gl)))
        .map(|(split, gl)| {
            let head: BTreeMap<String, Vec<f32>> = trials
                .iter()
                .filter(|t| {
                    (t.table.as_str(), t.method.as_str()) == ("ablation", "full PSI")
                        && t.tracker == gl.tracker
                        && t.task == gl.task
                        && !t.grasp_probabilities.is_empty()
                })
                .map(|t| (t.episode.clone(), t.grasp_probabilities.clone()))
                .collect();
            score(gl, split, &head)
        })
        .collect();
    // The first successful and the first failed trial of full PSI per task, in plan order.
    let mut examples: Vec<Kept> = Vec::new();
    for o in outcomes.values() {
        let Some(d) = &o.detail else { continue };
        // Per task its first success and first failure, and a picture of every failure kind.
        let seen_task = examples.iter().any(|k| {
            k.prediction.task == d.prediction.task && k.record.trial.success == d.trial.success
        });
        let seen_kind = d.trial.success
            || examples
                .iter()
                .any(|k| k.record.trial.failure == d.trial.failure);
        if seen_task && seen_kind {
            continue;
        }
        let (record, prediction) = d.clone().into_record();
        examples.push(Kept {
            row: format!("{} ({})", o.row.method, o.row.tracker),
            record,
            prediction,
        });
    }
    let policies = plan
        .policies
        .iter()
        .map(|k| {
            policies
                .get(k)
                .cloned()
                .ok_or_else(|| format!("policy `{k}` of the plan was never reported trained"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Outcome {
        results: Results {
            config: plan.config.clone(),
            tasks: plan.tasks.clone(),
            held_out: plan.held_out.clone(),
            test: plan.test.clone(),
            variants: plan.variants.clone(),
            rows,
            grasp_head,
            test_time_simulation,
            trials,
            policies,
            seconds,
        },
        examples,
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

    /// A first frame of episode `n` of pour, of `variant` if any.
    fn frame(n: u32, variant: Option<&str>) -> (String, FirstFrame) {
        let name = match variant {
            Some(v) => format!("pour-{n}-{v}"),
            None => format!("pour-{n}"),
        };
        let info = psi_msgs::EpisodeInfo {
            episode: n,
            name: name.clone(),
            task: Some("pour".into()),
            object: None,
            mesh: None,
            fps: 30.0,
            frames: 1,
            first_stamp_ns: 0,
            camera: psi_msgs::CameraModel {
                width: 4,
                height: 3,
                fx: 4.0,
                fy: 4.0,
                cx: 2.0,
                cy: 1.5,
            },
            goal_point_px: None,
            camera_to_base: None,
            mask_frames: vec![0],
            hard_case: None,
            variant: variant.map(String::from),
        };
        let image = psi_geometry::Image::default();
        let f = FirstFrame {
            info,
            color: image.clone(),
            mask: image,
            depth: None,
        };
        (name, f)
    }

    #[test]
    fn a_variants_episodes_stay_out_of_the_splits_and_are_listed_apart() {
        let mut data = Collected::default();
        for (n, v) in [
            (0, None),
            (1, None),
            (2, None),
            (1, Some("objects")),
            (2, Some("objects")),
        ] {
            let (name, f) = frame(n, v);
            data.demos
                .insert(name.clone(), demo(&name, "pour", 30, 30.0).1);
            data.frames.insert(name, f);
        }
        // Without ground truth an episode is in neither.
        data.frames
            .insert(frame(3, Some("objects")).0, frame(3, Some("objects")).1);
        let held = held_out_split(&data, 2);
        assert_eq!(held["pour"], ["pour-1", "pour-2"]);
        let v = variant_episodes(&data, "objects");
        assert_eq!(v["pour"], ["pour-1-objects", "pour-2-objects"]);
        assert!(variant_episodes(&data, "camera").is_empty());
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
