//! The Imitate step as dataflow operators.
//!
//! * `imitate.dataset` — joins, per episode, capture's first frame and mask and goal point,
//!   the trajectory (from Perceive, or the oracle) and Simulate's pair labels into a
//!   [`TrainingSample`]; streams each as a one-sample dataset and writes the whole dataset
//!   file at the end.
//! * `imitate.job` — collects a dataset's samples into one [`TrainingJob`] (schedule,
//!   network, starting weights).
//! * `imitate.train` — trains one policy per job (the paper's schedules); a work pool whose
//!   workers may be on any machine, since a job carries everything it needs. Sends each
//!   [`TrainedPolicy`] (weights included) and writes its checkpoint folder.
//! * `imitate.predict` — runs streamed policies on the first frames of requested episodes.
//! * `imitate.policy` — loads a checkpoint; for each episode's first frame and mask, predicts
//!   the 16-waypoint trajectory and the K grasp probabilities.

use crate::ImitateError;
use std::collections::HashMap;
use std::path::PathBuf;

use psi_msgs::sensor::RawImage;
use psi_msgs::{EpisodeInfo, ObjectTrajectory, PairLabels};
use psi_operator::{
    BoxError, BuildInfo, Bytes, Context, DecodeError, Instance, Message, Operator, OperatorDef,
    Payload, PortSpec, SchemaDef, Shape,
};
use serde::Deserialize;

use crate::dataset::{Dataset, TrainingSample, resize_observation, waypoints};
use crate::infer::Predictor;
use crate::job::{
    PredictionRequest, StartWeights, TrainedPolicy, TrainingJob, TrainingSummary, folder_name,
};
use crate::trainer::{Start, TrainConfig, train};

/// Training samples on a stream: a dataset file's bytes (safetensors), usually one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Samples(pub Dataset);

impl Payload for Samples {
    const SCHEMA: &'static str = "psi.imitate.TrainingSamples";
    const ENCODING: &'static str = "x-safetensors";
    fn schema() -> SchemaDef {
        SchemaDef {
            name: Self::SCHEMA,
            encoding: "",
            data: std::borrow::Cow::Borrowed(b""),
        }
    }
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.0.to_bytes());
    }
    fn decode(body: &Bytes) -> Result<Self, DecodeError> {
        Dataset::from_bytes(body)
            .map(Samples)
            .map_err(|e| DecodeError::Malformed {
                schema: Self::SCHEMA,
                reason: e.to_string(),
            })
    }
}

/// The policy's output (a shared message type: Execute reads it).
pub use psi_msgs::PolicyPrediction;

pub use psi_geometry::Image;
pub use psi_geometry::assemble::{FirstFrame, FirstFrames};

/// `imitate.dataset`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Where to write the dataset file (safetensors); none: only stream the samples.
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub path: Option<PathBuf>,
    /// The stored image size (training resizes to the network's input when it differs).
    pub width: usize,
    pub height: usize,
    /// Anchor grasps per trajectory (K).
    pub anchors: usize,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            path: None,
            width: 128,
            height: 96,
            anchors: 8,
        }
    }
}

/// One training sample from its pieces.
pub fn training_sample(
    info: &EpisodeInfo,
    color: &Image,
    mask: &Image,
    trajectory: &ObjectTrajectory,
    labels: &PairLabels,
    width: usize,
    height: usize,
) -> Result<TrainingSample, String> {
    let name = &info.name;
    // Pick-and-place without a given goal: the tracked final centre (the paper's definition).
    let goal = info.goal_or_final_centre(trajectory.poses.last().map(|p| p.translation))?;
    if (color.width, color.height) != (mask.width, mask.height) {
        return Err(format!(
            "episode `{name}`: color is {}×{}, mask {}×{}",
            color.width, color.height, mask.width, mask.height
        ));
    }
    let (image, m) = resize_observation(
        &color.data,
        &mask.data,
        color.width,
        color.height,
        width,
        height,
    )
    .ok_or_else(|| format!("episode `{name}`: image size mismatch"))?;
    let trajectory_w = waypoints(&trajectory.poses)
        .ok_or_else(|| format!("episode `{name}`: an empty trajectory"))?;
    let mut grasp = vec![0.0; labels.labels.len()];
    for l in &labels.labels {
        let k = l.anchor as usize;
        if k >= grasp.len() {
            return Err(format!(
                "episode `{name}`: anchor {k} of {} labels",
                grasp.len()
            ));
        }
        grasp[k] = l.success as u8 as f32;
    }
    Ok(TrainingSample {
        episode: name.clone(),
        task: info.task.clone().or_else(|| trajectory.task.clone()),
        source: trajectory.source.clone(),
        image,
        mask: m,
        goal: crate::net::image_fraction(goal, color.width, color.height),
        trajectory: trajectory_w,
        grasp,
        kept: labels.kept,
    })
}

/// `imitate.dataset`.
pub struct DatasetOp;

impl OperatorDef for DatasetOp {
    const NAME: &'static str = "imitate.dataset";
    const SUMMARY: &'static str = "joins first frame, mask, goal, trajectory and pair labels into training samples; writes the dataset file";
    const SHAPE: Shape = Shape::Operator;
    type Config = DatasetConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<EpisodeInfo>("episode", "capture's episode metadata (goal point)"),
            PortSpec::of::<RawImage>("color", "capture's rgb8 frames (frame 0 is used)"),
            PortSpec::of::<RawImage>("mask", "capture's object masks (frame 0 is used)"),
            PortSpec::of::<ObjectTrajectory>(
                "trajectories",
                "each episode's object trajectory (base frame)",
            ),
            PortSpec::of::<PairLabels>("labels", "Simulate's K pair labels per trajectory"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<Samples>(
            "samples",
            "one training sample per episode (a one-sample dataset, safetensors)",
        )]
    }
    fn build(c: &DatasetConfig, _b: &BuildInfo) -> Result<Instance, BoxError> {
        if c.width < 8 || c.height < 8 || c.anchors == 0 {
            return Err(format!(
                "image size {}×{} and K = {} (need at least 8×8 and K ≥ 1)",
                c.width, c.height, c.anchors
            )
            .into());
        }
        Ok(Instance::Operator(Box::new(DatasetBuilder {
            config: c.clone(),
            frames: FirstFrames::default(),
            observations: HashMap::new(),
            trajectories: HashMap::new(),
            labels: HashMap::new(),
            dataset: Dataset::new(c.width, c.height, c.anchors, None),
        })))
    }
}

struct DatasetBuilder {
    config: DatasetConfig,
    frames: FirstFrames,
    observations: HashMap<String, FirstFrame>,
    trajectories: HashMap<String, ObjectTrajectory>,
    labels: HashMap<String, PairLabels>,
    dataset: Dataset,
}

impl DatasetBuilder {
    fn try_emit(&mut self, name: &str, ctx: &mut Context) -> Result<(), BoxError> {
        if !(self.observations.contains_key(name)
            && self.trajectories.contains_key(name)
            && self.labels.contains_key(name))
        {
            return Ok(());
        }
        let (Some(obs), Some(traj), Some(labels)) = (
            self.observations.remove(name),
            self.trajectories.remove(name),
            self.labels.remove(name),
        ) else {
            return Ok(());
        };
        let sample = match training_sample(
            &obs.info,
            &obs.color,
            &obs.mask,
            &traj,
            &labels,
            self.config.width,
            self.config.height,
        ) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("{e}: not a training sample");
                return Ok(());
            }
        };
        if self.dataset.robot.is_none() {
            self.dataset.robot = Some(labels.robot.clone());
        }
        let mut one = Dataset::new(
            self.config.width,
            self.config.height,
            self.config.anchors,
            Some(labels.robot.clone()),
        );
        one.push(sample.clone())?;
        self.dataset.push(sample)?;
        ctx.send("samples", &Samples(one))?;
        Ok(())
    }
}

impl Operator for DatasetBuilder {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let name = match input {
            "trajectories" => {
                let t = ObjectTrajectory::decode(&msg.body)?;
                let n = t.name.clone();
                self.trajectories.insert(n.clone(), t);
                n
            }
            "labels" => {
                let l = PairLabels::decode(&msg.body)?;
                if l.labels.len() != self.config.anchors {
                    return Err(format!(
                        "episode `{}` has {} pair labels, the dataset K = {}",
                        l.name,
                        l.labels.len(),
                        self.config.anchors
                    )
                    .into());
                }
                let n = l.name.clone();
                self.labels.insert(n.clone(), l);
                n
            }
            _ => {
                let mut last = None;
                for obs in self.frames.push(input, msg)? {
                    let n = obs.info.name.clone();
                    self.observations.insert(n.clone(), obs);
                    last = Some(n);
                }
                match last {
                    Some(n) => n,
                    None => return Ok(()),
                }
            }
        };
        self.try_emit(&name, ctx)
    }

    fn on_finish(&mut self, _ctx: &mut Context) -> Result<(), BoxError> {
        let mut unmatched: Vec<&String> = self
            .observations
            .keys()
            .chain(self.trajectories.keys())
            .chain(self.labels.keys())
            .collect();
        unmatched.sort();
        unmatched.dedup();
        if !unmatched.is_empty() {
            let list: Vec<String> = unmatched.iter().map(|n| format!("`{n}`")).collect();
            tracing::warn!(
                "episodes without all of frame, trajectory and labels (not in the dataset): {}",
                list.join(", ")
            );
        }
        self.dataset
            .samples
            .sort_by(|a, b| a.episode.cmp(&b.episode));
        if let Some(path) = &self.config.path {
            self.dataset.save(path)?;
            tracing::info!(path = %path.display(), samples = self.dataset.samples.len(), kept = self.dataset.kept().samples.len(), "dataset written");
        }
        Ok(())
    }
}

/// `imitate.job`'s config: how the policy of this dataset trains.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct JobConfig {
    /// The policy's name: its checkpoint folder under `imitate.train`'s `out`.
    pub key: String,
    /// `task` or `pretrain`.
    pub schedule: String,
    /// Scales every stage's epochs (1 = the paper's).
    pub epochs_scale: f64,
    /// Start from this checkpoint (a pretrained policy; its folder or `policy.safetensors`,
    /// read when the graph starts and sent with the job); none: from scratch.
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub init: Option<PathBuf>,
    /// Train on every trajectory, not only those Simulate kept (the "no trajectory filtering"
    /// ablation).
    pub unfiltered: bool,
    /// Network input size.
    pub width: Option<usize>,
    pub height: Option<usize>,
    /// The ResNet18s' base width (64: the standard ResNet18; 16 trains ~10× faster, for
    /// laptop-scale runs).
    pub channels: Option<usize>,
    /// Embed the goal point alone, not also its offset from the mask's centroid (the network
    /// as the paper's text describes it; see `psi_imitate::net`).
    pub absolute_goal: bool,
    /// A linear path from the goal features to the trajectory (`PolicyConfig::goal_skip`).
    pub goal_skip: bool,
    /// Random image shift in training, pixels each way (default 4; 0 = off).
    pub shift_px: Option<usize>,
    /// AdamW's learning rate (default the paper's 1e-4; a run with `epochs_scale` well
    /// under 1 takes fewer steps and may want more).
    pub lr: Option<f64>,
    pub seed: u64,
}

impl Default for JobConfig {
    fn default() -> Self {
        JobConfig {
            key: "policy".into(),
            schedule: "task".into(),
            epochs_scale: 1.0,
            init: None,
            unfiltered: false,
            width: None,
            height: None,
            channels: None,
            absolute_goal: false,
            goal_skip: false,
            shift_px: None,
            lr: None,
            seed: 0,
        }
    }
}

impl JobConfig {
    pub fn train_config(&self, anchors: usize) -> Result<TrainConfig, ImitateError> {
        let bad = ImitateError::Config;
        let schedule = crate::train::Schedule::by_name(&self.schedule).ok_or_else(|| {
            bad(format!(
                "unknown schedule `{}` (task, pretrain)",
                self.schedule
            ))
        })?;
        if !(self.epochs_scale > 0.0) {
            return Err(bad(format!(
                "epochs_scale must be > 0, found {}",
                self.epochs_scale
            )));
        }
        let mut cfg = TrainConfig {
            schedule: schedule.scaled(self.epochs_scale),
            ..TrainConfig::default()
        };
        cfg.policy.anchors = anchors;
        cfg.policy.width = self.width.unwrap_or(cfg.policy.width);
        cfg.policy.height = self.height.unwrap_or(cfg.policy.height);
        cfg.policy.base_channels = self.channels.unwrap_or(cfg.policy.base_channels);
        if cfg.policy.base_channels == 0 {
            return Err(bad("channels must be > 0".into()));
        }
        cfg.policy.goal_relative_to_mask = !self.absolute_goal;
        cfg.policy.goal_skip = self.goal_skip;
        cfg.shift_px = self.shift_px.unwrap_or(cfg.shift_px);
        cfg.optim.seed = self.seed;
        if let Some(lr) = self.lr {
            if !(lr > 0.0) {
                return Err(bad(format!("lr must be > 0, found {lr}")));
            }
            cfg.optim.lr = lr;
        }
        Ok(cfg)
    }
}

/// `imitate.job`: a dataset stream → one training job.
pub struct JobOp;

impl OperatorDef for JobOp {
    const NAME: &'static str = "imitate.job";
    const SUMMARY: &'static str = "collects a dataset's training samples into one training job (the policy's schedule and network) for imitate.train";
    const SHAPE: Shape = Shape::Operator;
    type Config = JobConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<Samples>(
            "samples",
            "training samples (imitate.dataset)",
        )]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<TrainingJob>(
            "jobs",
            "one training job, once every sample has arrived",
        )]
    }
    fn check(c: &JobConfig) -> Result<(), String> {
        c.train_config(8).map(|_| ()).map_err(|e| e.to_string())
    }
    fn build(c: &JobConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        if b.workers > 1 {
            return Err(format!(
                "`{}` cannot be a work pool: one job holds every sample",
                b.node
            )
            .into());
        }
        let init = match &c.init {
            Some(p) => {
                let file = if p.is_dir() {
                    p.join("policy.safetensors")
                } else {
                    p.clone()
                };
                let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
                crate::trainer::checkpoint_info_of(&bytes, &file)?;
                Some(StartWeights {
                    name: p.display().to_string(),
                    safetensors: Bytes::from(bytes),
                })
            }
            None => None,
        };
        Ok(Instance::Operator(Box::new(JobBuilder {
            config: c.clone(),
            init,
            dataset: None,
        })))
    }
}

struct JobBuilder {
    config: JobConfig,
    init: Option<StartWeights>,
    dataset: Option<Dataset>,
}

impl Operator for JobBuilder {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        _ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let Samples(part) = Samples::decode(&msg.body)?;
        match &mut self.dataset {
            None => self.dataset = Some(part),
            Some(ds) => {
                if (ds.width, ds.height, ds.anchors) != (part.width, part.height, part.anchors) {
                    return Err(format!(
                        "samples of {}×{} K = {} after {}×{} K = {}",
                        part.width, part.height, part.anchors, ds.width, ds.height, ds.anchors
                    )
                    .into());
                }
                for s in part.samples {
                    ds.push(s)?;
                }
            }
        }
        Ok(())
    }

    fn on_finish(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let Some(mut ds) = self.dataset.take() else {
            return Err("no training samples arrived".into());
        };
        // Arrival order depends on scheduling; sorted, the run is the same every time.
        ds.samples.sort_by(|a, b| a.episode.cmp(&b.episode));
        let all = ds.samples.len();
        let ds = if self.config.unfiltered {
            ds
        } else {
            ds.kept()
        };
        if ds.samples.is_empty() {
            return Err(format!(
                "none of the {all} trajectories was kept by Simulate: nothing to train on"
            )
            .into());
        }
        let job = TrainingJob {
            key: self.config.key.clone(),
            config: self.config.train_config(ds.anchors)?,
            dataset: ds,
            init: self.init.take(),
        };
        ctx.send("jobs", &job)?;
        Ok(())
    }
}

/// `imitate.train`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrainOpConfig {
    /// The folder of checkpoints: a job's goes to `<out>/<key>` (with `/` in the key made
    /// `_`), with its loss curve. None: the weights only travel on `policies`.
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub out: Option<PathBuf>,
    /// `flex` (CPU, the default), `cuda` or `wgpu` (builds with those features).
    pub backend: String,
}

impl Default for TrainOpConfig {
    fn default() -> Self {
        TrainOpConfig {
            out: None,
            backend: default_backend(),
        }
    }
}

/// `imitate.train`: a pool of trainers, one policy per job.
pub struct TrainOp;

impl OperatorDef for TrainOp {
    const NAME: &'static str = "imitate.train";
    const SUMMARY: &'static str = "trains one PSI policy per training job (a work pool: workers, machines); sends the trained weights, writes the checkpoint";
    const SHAPE: Shape = Shape::Operator;
    type Config = TrainOpConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<TrainingJob>(
            "jobs",
            "training jobs (imitate.job, eval.plan)",
        )]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<TrainedPolicy>(
            "policies",
            "each job's trained policy (weights and summary)",
        )]
    }
    fn build(c: &TrainOpConfig, _b: &BuildInfo) -> Result<Instance, BoxError> {
        let device = crate::device_named(&c.backend)?;
        Ok(Instance::Operator(Box::new(Trainer {
            config: c.clone(),
            device,
        })))
    }
}

struct Trainer {
    config: TrainOpConfig,
    device: crate::Device,
}

impl Operator for Trainer {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let job = TrainingJob::decode(&msg.body)?;
        let policy = train_job(&job, self.config.out.as_deref(), &self.device)
            .map_err(|e| format!("policy `{}`: {e}", job.key))?;
        ctx.send("policies", &policy)?;
        Ok(())
    }
}

/// Train one job (writing its checkpoint under `out`, if given).
pub fn train_job(
    job: &TrainingJob,
    out: Option<&std::path::Path>,
    device: &crate::Device,
) -> Result<TrainedPolicy, BoxError> {
    let cfg = &job.config;
    let total: usize = cfg.schedule.stages.iter().map(|s| s.epochs).sum();
    tracing::info!(
        policy = %job.key,
        samples = job.dataset.samples.len(),
        epochs = total,
        "training `{}` on {} samples",
        job.key,
        job.dataset.samples.len()
    );
    let dir = out.map(|o| o.join(folder_name(&job.key)));
    let start = match &job.init {
        Some(w) => Start::Weights {
            name: w.name.clone(),
            safetensors: w.safetensors.to_vec(),
        },
        None => Start::Fresh,
    };
    let t0 = std::time::Instant::now();
    let mut done = 0;
    let trained = train(cfg, &job.dataset, start, dir.as_deref(), device, |p| {
        done += 1;
        if done % 100 == 0 || done == total {
            tracing::debug!(policy = %job.key, stage = p.stage, epoch = p.epoch, trajectory = ?p.loss.trajectory, grasp = ?p.loss.grasp, "epoch {done}/{total}");
        }
        std::ops::ControlFlow::Continue(())
    })?;
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(dir) = &dir {
        crate::plot::loss_curve(&trained.info.history, &dir.join("loss.png"))?;
    }
    let last = |f: fn(&crate::train::EpochLoss) -> Option<f64>| {
        trained.info.history.iter().rev().find_map(f)
    };
    let safetensors = crate::trainer::policy_safetensors(&trained.policy, &trained.info)?;
    Ok(TrainedPolicy {
        key: job.key.clone(),
        safetensors: Bytes::from(safetensors),
        summary: TrainingSummary {
            checkpoint: dir.map(|d| d.display().to_string()),
            samples: job.dataset.samples.len(),
            dataset_digest: trained.info.dataset_digest.clone(),
            seconds,
            final_trajectory_loss: last(|l| l.trajectory),
            final_grasp_loss: last(|l| l.grasp),
        },
    })
}

/// `imitate.predict`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PredictConfig {
    /// `flex` (CPU, the default), `cuda` or `wgpu` (builds with those features).
    pub backend: String,
}

impl Default for PredictConfig {
    fn default() -> Self {
        PredictConfig {
            backend: default_backend(),
        }
    }
}

/// `imitate.predict`: trained policies (from a stream) on requested episodes.
pub struct PredictOp;

impl OperatorDef for PredictOp {
    const NAME: &'static str = "imitate.predict";
    const SUMMARY: &'static str = "runs streamed policies (imitate.train) on the first frames of requested episodes: one prediction per request";
    const SHAPE: Shape = Shape::Operator;
    type Config = PredictConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<TrainedPolicy>("policies", "trained policies (imitate.train)"),
            PortSpec::of::<PredictionRequest>("requests", "which policy to run on which episode"),
            PortSpec::of::<EpisodeInfo>("episode", "the observations' metadata (goal point)"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (each episode's frame 0 is used)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PolicyPrediction>(
            "predictions",
            "one prediction per request, naming its policy",
        )]
    }
    fn build(c: &PredictConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        let device = crate::device_named(&c.backend)?;
        if b.workers > 1 {
            return Err(format!(
                "`{}` cannot be a work pool: it joins policies, requests and frames",
                b.node
            )
            .into());
        }
        Ok(Instance::Operator(Box::new(PredictJoin {
            device,
            frames: FirstFrames::default(),
            observations: HashMap::new(),
            policies: HashMap::new(),
            waiting: Vec::new(),
        })))
    }
}

struct PredictJoin {
    /// Where the policies run (`backend`).
    device: burn::tensor::Device,
    frames: FirstFrames,
    observations: HashMap<String, FirstFrame>,
    policies: HashMap<String, Predictor>,
    /// Requests whose policy or frame has not arrived yet.
    waiting: Vec<PredictionRequest>,
}

impl PredictJoin {
    /// Answer every waiting request that can be answered now.
    fn answer(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let mut still = Vec::new();
        for r in std::mem::take(&mut self.waiting) {
            let (Some(p), Some(f)) = (
                self.policies.get(&r.policy),
                self.observations.get(&r.episode),
            ) else {
                still.push(r);
                continue;
            };
            let info = &f.info;
            let goal = info
                .goal_point_px
                .ok_or_else(|| format!("episode `{}` has no goal point", info.name))?;
            let out = p
                .predict(
                    &f.color.data,
                    &f.mask.data,
                    f.color.width,
                    f.color.height,
                    [goal[0] as f32, goal[1] as f32],
                )
                .map_err(|e| format!("policy `{}` on `{}`: {e}", r.policy, r.episode))?;
            ctx.send(
                "predictions",
                &PolicyPrediction {
                    episode: info.episode,
                    name: info.name.clone(),
                    task: info.task.clone(),
                    waypoints: out.waypoints.to_vec(),
                    grasp_probabilities: out.grasp_probabilities,
                    policy: Some(r.policy.clone()),
                },
            )?;
        }
        self.waiting = still;
        Ok(())
    }
}

impl Operator for PredictJoin {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        match input {
            "policies" => {
                let p = TrainedPolicy::decode(&msg.body)?;
                let predictor =
                    Predictor::from_safetensors_on(&p.safetensors, &p.key, self.device.clone())?;
                self.policies.insert(p.key, predictor);
            }
            "requests" => self.waiting.push(PredictionRequest::decode(&msg.body)?),
            _ => {
                for f in self.frames.push(input, msg)? {
                    self.observations.insert(f.info.name.clone(), f);
                }
            }
        }
        self.answer(ctx)
    }

    fn on_finish(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        self.answer(ctx)?;
        if let Some(r) = self.waiting.first() {
            let why = if self.policies.contains_key(&r.policy) {
                format!("no first frame of episode `{}` arrived", r.episode)
            } else {
                format!("policy `{}` never arrived on `policies`", r.policy)
            };
            return Err(format!(
                "{} prediction request(s) unanswered, the first: {why}",
                self.waiting.len()
            )
            .into());
        }
        Ok(())
    }
}

/// `imitate.policy`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// The checkpoint folder (or its `policy.safetensors`).
    #[serde(deserialize_with = "psi_operator::paths::resolve")]
    pub checkpoint: PathBuf,
    /// `flex` (CPU, the default), `cuda` or `wgpu` (builds with those features).
    #[serde(default = "default_backend")]
    pub backend: String,
}

/// The backend every operator that trains or predicts uses unless told: burn's CPU `flex`.
fn default_backend() -> String {
    "flex".into()
}

/// `imitate.policy`.
pub struct PolicyOp;

impl OperatorDef for PolicyOp {
    const NAME: &'static str = "imitate.policy";
    const SUMMARY: &'static str = "the trained policy: first frame + mask + goal point → 16-waypoint trajectory + K grasp probabilities";
    const SHAPE: Shape = Shape::Operator;
    type Config = PolicyConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<EpisodeInfo>("episode", "the observation's metadata (goal point)"),
            PortSpec::of::<RawImage>("color", "rgb8 frames (each episode's frame 0 is used)"),
            PortSpec::of::<RawImage>("mask", "object masks (frame 0)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PolicyPrediction>(
            "predictions",
            "the predicted trajectory and grasp probabilities per episode",
        )]
    }
    fn build(c: &PolicyConfig, _b: &BuildInfo) -> Result<Instance, BoxError> {
        let predictor = Predictor::load_on(&c.checkpoint, crate::device_named(&c.backend)?)?;
        Ok(Instance::Operator(Box::new(PolicyRunner {
            predictor,
            frames: FirstFrames::default(),
        })))
    }
}

struct PolicyRunner {
    predictor: Predictor,
    frames: FirstFrames,
}

impl Operator for PolicyRunner {
    fn on_message(
        &mut self,
        input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        for FirstFrame {
            info, color, mask, ..
        } in self.frames.push(input, msg)?
        {
            let goal = info
                .goal_point_px
                .ok_or_else(|| format!("episode `{}` has no goal point", info.name))?;
            let p = self.predictor.predict(
                &color.data,
                &mask.data,
                color.width,
                color.height,
                [goal[0] as f32, goal[1] as f32],
            )?;
            ctx.send(
                "predictions",
                &PolicyPrediction {
                    episode: info.episode,
                    name: info.name.clone(),
                    task: info.task.clone(),
                    waypoints: p.waypoints.to_vec(),
                    grasp_probabilities: p.grasp_probabilities,
                    policy: None,
                },
            )?;
        }
        Ok(())
    }
}

/// Register the Imitate operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<DatasetOp>()
        .register::<JobOp>()
        .register::<TrainOp>()
        .register::<PredictOp>()
        .register::<PolicyOp>();
}
