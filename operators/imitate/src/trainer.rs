//! A whole training run: stages in order, progress, resumable checkpoints.
//!
//! A checkpoint is a folder:
//! * `policy.safetensors` — the weights (burn's safetensors layout), with the run's
//!   [`CheckpointInfo`] as JSON in the header's `__metadata__["psi.checkpoint"]`: the network
//!   config, the schedule and where in it the weights are, the dataset's digest and sample
//!   count, the psi version. It is what inference and fine-tuning load.
//! * `checkpoint.json` — the same information and the loss history, for people and scripts.
//! * `resume/` — the optimiser's state and the weights with their parameter ids (burnpack),
//!   so `--resume` continues exactly where the run stopped.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::net::{Policy, PolicyConfig};
use crate::train::{
    BatchOrder, EpochLoss, OptimConfig, Schedule, Tensors, adamw, epoch_full, epoch_head,
    frozen_features,
};

/// Why training could not run or a checkpoint could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("the dataset has no samples to train on{0}")]
    Empty(String),
    #[error("the dataset is {found} with K = {k}, the network takes K = {want}")]
    Anchors {
        found: String,
        k: usize,
        want: usize,
    },
}

/// Everything that decides a run's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub policy: PolicyConfig,
    pub optim: OptimConfig,
    pub schedule: Schedule,
    /// Write a checkpoint every this many epochs (0 = only at the end of each stage).
    pub checkpoint_every: usize,
    /// Move each training sample's image, mask and goal by up to this many pixels each way,
    /// drawn anew every epoch (0 = off; see [`Tensors::shifted`]). With a few dozen
    /// demonstrations the network otherwise learns each image by heart instead of where the
    /// goal lies relative to the object.
    pub shift_px: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            policy: PolicyConfig::default(),
            optim: OptimConfig::default(),
            schedule: Schedule::task(),
            checkpoint_every: 0,
            shift_px: SHIFT_PX,
        }
    }
}

/// The default training shift, pixels at the default 64×48 input.
pub const SHIFT_PX: usize = 4;

/// What a checkpoint says about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointInfo {
    pub config: TrainConfig,
    /// The next stage and epoch to run (`stage == stages` when the schedule is done).
    pub stage: usize,
    pub epoch: usize,
    pub dataset_digest: String,
    pub dataset_samples: usize,
    /// The checkpoint training started from, if any (pretraining).
    pub init: Option<String>,
    pub psi_version: String,
    pub batch_order: BatchOrder,
    #[serde(default)]
    pub history: Vec<EpochLoss>,
}

/// One epoch done: what a progress bar shows.
pub struct Progress<'a> {
    pub stage: usize,
    pub stages: usize,
    pub epoch: usize,
    pub epochs: usize,
    pub loss: &'a EpochLoss,
}

/// The result of a run.
pub struct Trained {
    pub policy: Policy,
    pub info: CheckpointInfo,
    /// Seconds per stage (frozen-feature caching counted in its stage).
    pub stage_seconds: Vec<f64>,
}

// burn seeds one generator per backend; two networks initialised at once from two threads
// would interleave their draws. Initialisation takes this lock so a seed means one network.
static INIT: Mutex<()> = Mutex::new(());

impl Policy {
    /// A network initialised from `seed`.
    pub fn seeded(config: &PolicyConfig, seed: u64, device: &Device) -> Policy {
        let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        let policy = Policy::new(config, device);
        // burn initialises parameters lazily, at their first use: draw them all now, while
        // the generator is ours.
        policy.visit(&mut Materialize);
        policy
    }
}

struct Materialize;

impl burn::module::ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(
        &mut self,
        param: &burn::module::Param<burn::tensor::Tensor<D>>,
    ) {
        let _ = param.val();
    }
}

fn ckpt_err(path: &Path, reason: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Save `policy` (and, for resuming, the optimiser) as a checkpoint folder.
pub fn save_checkpoint(
    dir: &Path,
    policy: &Policy,
    info: &CheckpointInfo,
    optim: Option<&ModuleOptimizer>,
) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir.join("resume")).map_err(|e| ckpt_err(dir, e))?;
    // burn's batch-norm running statistics reach the module's value lazily (one update
    // behind); `valid` brings them up to date, so what is saved is what was trained.
    let policy = &policy.valid();
    let weights = dir.join("policy.safetensors");
    let bytes = valid_policy_safetensors(policy, info)?;
    // Written beside and renamed over, so an interrupted save leaves the last whole file.
    let partial = dir.join("policy.safetensors.partial");
    std::fs::write(&partial, bytes).map_err(|e| ckpt_err(&partial, e))?;
    std::fs::rename(&partial, &weights).map_err(|e| ckpt_err(&weights, e))?;
    let state = dir.join("resume/policy.bpk");
    let mut store = BurnpackStore::from_file(&state).overwrite(true);
    policy
        .save_into(&mut store)
        .map_err(|e| ckpt_err(&state, format!("{e:?}")))?;
    let opt = dir.join("resume/optimizer.bpk");
    match optim {
        Some(o) => o.save(&opt).map_err(|e| ckpt_err(&opt, format!("{e:?}")))?,
        None => {
            let _ = std::fs::remove_file(&opt);
        }
    }
    let json = serde_json::to_vec_pretty(info).map_err(|e| ckpt_err(dir, e))?;
    std::fs::write(dir.join("checkpoint.json"), json).map_err(|e| ckpt_err(dir, e))
}

/// `policy`'s weights and `info` as the bytes of a `policy.safetensors` (what
/// [`save_checkpoint`] writes, without a file): how a trained policy crosses machines.
pub fn policy_safetensors(policy: &Policy, info: &CheckpointInfo) -> Result<Vec<u8>, TrainError> {
    valid_policy_safetensors(&policy.valid(), info)
}

/// [`policy_safetensors`] of a policy already brought up to date by `valid`.
fn valid_policy_safetensors(policy: &Policy, info: &CheckpointInfo) -> Result<Vec<u8>, TrainError> {
    let here = Path::new("policy.safetensors");
    let meta = serde_json::to_string(&CheckpointInfo {
        history: Vec::new(),
        ..info.clone()
    })
    .map_err(|e| ckpt_err(here, e))?;
    let mut store = SafetensorsStore::from_bytes(None).metadata("psi.checkpoint", meta);
    policy
        .save_into(&mut store)
        .map_err(|e| ckpt_err(here, format!("{e:?}")))?;
    let bytes = store
        .get_bytes()
        .map_err(|e| ckpt_err(here, format!("{e:?}")))?;
    Ok(with_sorted_header(bytes))
}

/// The safetensors file `bytes` with its JSON header's keys in sorted order: burn writes the
/// metadata from a hash map, whose order changes from process to process, so that the same
/// weights would give files that differ in their bytes. The sorted header has the same entries,
/// so the same length (padded with spaces as before); a header that does not parse is kept.
fn with_sorted_header(bytes: Vec<u8>) -> Vec<u8> {
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(map) => {
                let by_key: std::collections::BTreeMap<_, _> = map.into_iter().collect();
                serde_json::Value::Object(by_key.into_iter().map(|(k, v)| (k, sorted(v))).collect())
            }
            other => other,
        }
    }
    let Some(len) = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .and_then(|n| usize::try_from(n).ok())
    else {
        return bytes;
    };
    let Some(header) = bytes.get(8..8 + len) else {
        return bytes;
    };
    let Ok(value) = serde_json::from_slice::<serde_json::Value>(header) else {
        return bytes;
    };
    let Ok(mut new_header) = serde_json::to_vec(&sorted(value)) else {
        return bytes;
    };
    if new_header.len() > len {
        return bytes;
    }
    new_header.resize(len, b' ');
    let mut out = bytes;
    out[8..8 + len].copy_from_slice(&new_header);
    out
}

/// The [`CheckpointInfo`] in a `policy.safetensors`' bytes (`what` names them in errors).
pub fn checkpoint_info_of(bytes: &[u8], what: &Path) -> Result<CheckpointInfo, TrainError> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| ckpt_err(what, format!("not a safetensors file: {e}")))?;
    let meta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get("psi.checkpoint"))
        .ok_or_else(|| ckpt_err(what, "no `psi.checkpoint` metadata: not a PSI policy"))?;
    let info: CheckpointInfo = serde_json::from_str(meta)
        .map_err(|e| ckpt_err(what, format!("`psi.checkpoint` metadata: {e}")))?;
    // The metadata sizes the network that is built before the weights are read: check it
    // against what the file holds, so a crafted header cannot make it allocate gigabytes.
    info.config
        .policy
        .check()
        .map_err(|e| ckpt_err(what, format!("`psi.checkpoint` metadata: {e}")))?;
    let held: u128 = header
        .tensors()
        .values()
        .map(|t| t.shape.iter().map(|&d| d as u128).product::<u128>())
        .sum();
    let least = info.config.policy.least_parameters();
    if least > held {
        return Err(ckpt_err(
            what,
            format!(
                "`psi.checkpoint` metadata describes a network of at least {least} parameters, but the file holds {held}"
            ),
        ));
    }
    Ok(info)
}

/// Load a policy from a `policy.safetensors`' bytes (`what` names them in errors).
pub fn load_policy_bytes(
    bytes: &[u8],
    what: &Path,
    device: &Device,
) -> Result<(Policy, CheckpointInfo), TrainError> {
    let info = checkpoint_info_of(bytes, what)?;
    let mut policy = Policy::seeded(&info.config.policy, 0, device);
    let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec()));
    let r = policy
        .load_from(&mut store)
        .map_err(|e| ckpt_err(what, format!("{e:?}")))?;
    if !r.missing.is_empty() || !r.errors.is_empty() {
        return Err(ckpt_err(
            what,
            format!(
                "weights do not fit the network: missing {:?}, errors {:?}",
                r.missing, r.errors
            ),
        ));
    }
    Ok((policy, info))
}

/// The [`CheckpointInfo`] in a `policy.safetensors` (or a checkpoint folder).
pub fn checkpoint_info(path: &Path) -> Result<CheckpointInfo, TrainError> {
    let file = if path.is_dir() {
        path.join("policy.safetensors")
    } else {
        path.to_path_buf()
    };
    let max = psi_operator::limits::max_file_bytes();
    if let Ok(m) = std::fs::metadata(&file)
        && m.len() > max
    {
        return Err(ckpt_err(
            &file,
            format!("{} bytes, more than PSI_MAX_FILE_BYTES ({max})", m.len()),
        ));
    }
    let bytes = std::fs::read(&file).map_err(|e| ckpt_err(&file, e))?;
    checkpoint_info_of(&bytes, &file)
}

/// Load a checkpoint's policy (for inference or as the start of training).
pub fn load_policy(path: &Path, device: &Device) -> Result<(Policy, CheckpointInfo), TrainError> {
    let info = checkpoint_info(path)?;
    let file = if path.is_dir() {
        path.join("policy.safetensors")
    } else {
        path.to_path_buf()
    };
    let mut policy = Policy::seeded(&info.config.policy, 0, device);
    let mut store = SafetensorsStore::from_file(&file);
    let r = policy
        .load_from(&mut store)
        .map_err(|e| ckpt_err(&file, format!("{e:?}")))?;
    if !r.missing.is_empty() || !r.errors.is_empty() {
        return Err(ckpt_err(
            &file,
            format!(
                "weights do not fit the network: missing {:?}, errors {:?}",
                r.missing, r.errors
            ),
        ));
    }
    Ok((policy, info))
}

fn check_data(ds: &Dataset, cfg: &TrainConfig) -> Result<(), TrainError> {
    if ds.samples.is_empty() {
        return Err(TrainError::Empty(String::new()));
    }
    if ds.anchors != cfg.policy.anchors {
        return Err(TrainError::Anchors {
            found: format!("{} samples", ds.samples.len()),
            k: ds.anchors,
            want: cfg.policy.anchors,
        });
    }
    Ok(())
}

/// Where a run starts from.
pub enum Start {
    /// Fresh weights from the config's seed.
    Fresh,
    /// A pretrained checkpoint's weights (schedule from its beginning).
    From(PathBuf),
    /// Continue a checkpoint's run where it stopped.
    Resume(PathBuf),
    /// Pretrained weights from a message (a `policy.safetensors`' bytes), named.
    Weights { name: String, safetensors: Vec<u8> },
}

/// Train on `ds` (every sample it holds: filter it first), writing checkpoints to `out`.
pub fn train(
    cfg: &TrainConfig,
    ds: &Dataset,
    start: Start,
    out: Option<&Path>,
    device: &Device,
    mut on_epoch: impl FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Trained, TrainError> {
    check_data(ds, cfg)?;
    let ad = device.clone().autodiff();
    let digest = ds.digest();
    let (mut policy, mut info, mut optim) = match &start {
        Start::Fresh | Start::From(_) | Start::Weights { .. } => {
            let mut init = None;
            let differs = "its network config differs from this run's (resolution, K or widths)";
            let policy = match &start {
                Start::From(p) => {
                    let (policy, from) = load_policy(p, &ad)?;
                    if from.config.policy != cfg.policy {
                        return Err(ckpt_err(p, differs));
                    }
                    init = Some(p.display().to_string());
                    policy
                }
                Start::Weights { name, safetensors } => {
                    let (policy, from) = load_policy_bytes(safetensors, Path::new(name), &ad)?;
                    if from.config.policy != cfg.policy {
                        return Err(ckpt_err(Path::new(name), differs));
                    }
                    init = Some(name.clone());
                    policy
                }
                _ => Policy::seeded(&cfg.policy, cfg.optim.seed, &ad),
            };
            let info = CheckpointInfo {
                config: cfg.clone(),
                stage: 0,
                epoch: 0,
                dataset_digest: digest.clone(),
                dataset_samples: ds.samples.len(),
                init,
                psi_version: env!("CARGO_PKG_VERSION").into(),
                batch_order: BatchOrder::new(cfg.optim.seed),
                history: Vec::new(),
            };
            (policy, info, None)
        }
        Start::Resume(dir) => {
            let json = std::fs::read(dir.join("checkpoint.json")).map_err(|e| ckpt_err(dir, e))?;
            let info: CheckpointInfo = serde_json::from_slice(&json)
                .map_err(|e| ckpt_err(&dir.join("checkpoint.json"), e))?;
            if info.dataset_digest != digest {
                return Err(ckpt_err(
                    dir,
                    format!(
                        "it was trained on dataset {}, this one is {digest}",
                        info.dataset_digest
                    ),
                ));
            }
            let mut policy = Policy::seeded(&info.config.policy, 0, &ad);
            let state = dir.join("resume/policy.bpk");
            let mut store = BurnpackStore::from_file(&state);
            policy
                .load_from(&mut store)
                .map_err(|e| ckpt_err(&state, format!("{e:?}")))?;
            let opt = dir.join("resume/optimizer.bpk");
            let optim = if opt.exists() {
                Some(
                    adamw(&info.config.optim)
                        .init()
                        .load(&opt)
                        .map_err(|e| ckpt_err(&opt, format!("{e:?}")))?,
                )
            } else {
                None
            };
            (policy, info, optim)
        }
    };
    let cfg = info.config.clone();
    let data = Tensors::new(ds, &cfg.policy, &ad);
    // A run that starts by training the trajectory starts from the goal's line through this
    // data; a resumed run has it already, and a frozen grasp-only stage must not touch it.
    let trains_trajectory = cfg
        .schedule
        .stages
        .first()
        .is_some_and(|s| !s.grasp_head_only && !matches!(s.loss, crate::train::Loss::Grasp));
    if trains_trajectory && !matches!(start, Start::Resume(_)) {
        policy = crate::train::fit_goal_skip(policy, &data);
    }
    let stages = cfg.schedule.stages.clone();
    let mut stage_seconds = vec![0.0; stages.len()];
    let save = |policy: &Policy,
                info: &CheckpointInfo,
                optim: Option<&ModuleOptimizer>|
     -> Result<(), TrainError> {
        match out {
            Some(dir) => save_checkpoint(dir, policy, info, optim),
            None => Ok(()),
        }
    };
    let mut interrupted = false;
    while info.stage < stages.len() {
        let s = info.stage;
        let stage = &stages[s];
        let lr = cfg.optim.lr * stage.lr_scale;
        let t0 = Instant::now();
        let mut optim_state = optim.take().unwrap_or_else(|| adamw(&cfg.optim).init());
        if stage.from_prior && info.epoch == 0 {
            policy.grasp = policy
                .grasp
                .clone()
                .starting_at(&crate::train::prior_logits(&data.grasp));
        }
        // A frozen encoder's outputs are constants: compute them once for the head-only stage.
        let cached = stage.grasp_head_only.then(|| {
            burn::tensor::Tensor::from_inner(frozen_features(&policy, &data, 64).detach())
        });
        while info.epoch < stage.epochs {
            let batches = info.batch_order.epoch(data.len, cfg.optim.batch);
            let mut loss = match &cached {
                Some(features) => {
                    let (head, g) = epoch_head(
                        policy.grasp.clone(),
                        &mut optim_state,
                        features,
                        &data.grasp,
                        &batches,
                        lr,
                    );
                    policy.grasp = head;
                    EpochLoss {
                        stage: 0,
                        epoch: 0,
                        trajectory: None,
                        grasp: Some(g),
                    }
                }
                None => {
                    let inputs = batches
                        .iter()
                        .map(|b| match cfg.shift_px {
                            0 => data.select(b),
                            max => {
                                let shifts: Vec<(i32, i32)> =
                                    b.iter().map(|_| info.batch_order.shift(max)).collect();
                                data.shifted(b, &shifts)
                            }
                        })
                        .collect();
                    let (p, loss) = epoch_full(policy, &mut optim_state, inputs, stage.loss, lr);
                    policy = p;
                    loss
                }
            };
            loss.stage = s;
            loss.epoch = info.epoch;
            info.epoch += 1;
            let flow = on_epoch(&Progress {
                stage: s,
                stages: stages.len(),
                epoch: info.epoch,
                epochs: stage.epochs,
                loss: &loss,
            });
            info.history.push(loss);
            interrupted = flow.is_break();
            let stop = interrupted && info.epoch < stage.epochs;
            if stop
                || (cfg.checkpoint_every > 0
                    && info.epoch % cfg.checkpoint_every == 0
                    && info.epoch < stage.epochs)
            {
                save(&policy, &info, Some(&optim_state))?;
            }
            if stop {
                return Ok(Trained {
                    policy: policy.valid(),
                    info,
                    stage_seconds,
                });
            }
        }
        stage_seconds[s] = t0.elapsed().as_secs_f64();
        info.stage += 1;
        info.epoch = 0;
        // A new stage starts with a fresh optimiser (other parameters, other learning rate).
        save(&policy, &info, None)?;
        if interrupted {
            return Ok(Trained {
                policy: policy.valid(),
                info,
                stage_seconds,
            });
        }
    }
    Ok(Trained {
        policy: policy.valid(),
        info,
        stage_seconds,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::dataset::TrainingSample;
    use crate::net::WAYPOINTS;
    use crate::train::{Loss, Stage};

    /// A small network (the paper's layout, narrower) so the tests train in seconds.
    fn small() -> PolicyConfig {
        PolicyConfig {
            width: 32,
            height: 24,
            anchors: 4,
            base_channels: 8,
            fuser_dim: 64,
            trajectory_dim: 32,
            grasp_dim: 16,
            goal_dim: 8,
            goal_relative_to_mask: true,
            goal_skip: false,
        }
    }

    /// The metadata of [`small`] before any training.
    fn untrained_small() -> CheckpointInfo {
        CheckpointInfo {
            config: TrainConfig {
                policy: small(),
                ..TrainConfig::default()
            },
            stage: 0,
            epoch: 0,
            dataset_digest: String::new(),
            dataset_samples: 0,
            init: None,
            psi_version: String::new(),
            batch_order: BatchOrder::new(0),
            history: Vec::new(),
        }
    }

    #[test]
    fn checkpoint_metadata_that_does_not_fit_its_weights_is_refused_before_building() {
        use burn::module::Module;
        let device = Device::flex();
        for cfg in [small(), PolicyConfig::default()] {
            let p = Policy::seeded(&cfg, 0, &device);
            assert!(p.num_params() as u128 >= cfg.least_parameters(), "{cfg:?}");
        }
        let policy = Policy::seeded(&small(), 0, &device);
        let mut info = untrained_small();
        let here = Path::new("crafted.safetensors");
        let bytes = policy_safetensors(&policy, &info).unwrap();
        assert!(load_policy_bytes(&bytes, here, &device).is_ok());
        // The same weights under metadata that claims a network 64 times wider.
        info.config.policy.base_channels = 512;
        let bytes = policy_safetensors(&policy, &info).unwrap();
        let e = load_policy_bytes(&bytes, here, &device)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("crafted.safetensors") && e.contains("at least"),
            "{e}"
        );
        info.config.policy.base_channels = 100_000;
        let bytes = policy_safetensors(&policy, &info).unwrap();
        let e = load_policy_bytes(&bytes, here, &device)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("base_channels: 100000"), "{e}");
    }

    /// Four distinguishable samples: a bright square at a different place in each, a
    /// different goal and trajectory and grasp labels.
    pub(crate) fn tiny_set(n: usize) -> Dataset {
        let (w, h) = (32, 24);
        let mut ds = Dataset::new(w, h, 4, Some("xarm7".into()));
        for i in 0..n {
            let (cx, cy) = (6 + 6 * i, 8 + 2 * i);
            let inside = |p: usize| (p % w).abs_diff(cx) < 3 && (p / w).abs_diff(cy) < 3;
            ds.push(TrainingSample {
                episode: format!("e{i}"),
                task: Some("pick-place".into()),
                source: "ground-truth".into(),
                image: (0..w * h)
                    .flat_map(|p| {
                        if inside(p) {
                            [230, 40, 40]
                        } else {
                            [90, 110, 90]
                        }
                    })
                    .collect(),
                mask: (0..w * h).map(|p| inside(p) as u8).collect(),
                goal: [0.2 + 0.15 * i as f32, 0.7],
                trajectory: std::array::from_fn(|j| {
                    let s = (j + 1) as f32 / WAYPOINTS as f32;
                    [
                        0.0,
                        0.0,
                        0.3 * s * i as f32,
                        0.1 * s * (i as f32 - 1.5),
                        0.05 * s,
                        0.1 * s,
                    ]
                }),
                grasp: (0..4).map(|k| ((k + i) % 2) as f32).collect(),
                kept: true,
            })
            .unwrap();
        }
        ds
    }

    fn config(stages: Vec<Stage>, lr: f64) -> TrainConfig {
        TrainConfig {
            policy: small(),
            optim: OptimConfig {
                lr,
                seed: 3,
                ..OptimConfig::default()
            },
            schedule: Schedule {
                name: "test".into(),
                stages,
            },
            checkpoint_every: 0,
            shift_px: 0,
        }
    }

    fn traj(epochs: usize) -> Stage {
        Stage {
            epochs,
            loss: Loss::Trajectory,
            lr_scale: 1.0,
            grasp_head_only: false,
            from_prior: false,
        }
    }

    fn head(epochs: usize) -> Stage {
        Stage {
            epochs,
            loss: Loss::Grasp,
            lr_scale: 1.0,
            grasp_head_only: true,
            from_prior: false,
        }
    }

    /// Every tensor of the network by name, as bytes.
    fn weights(policy: &Policy) -> BTreeMap<String, Vec<u8>> {
        let mut store = SafetensorsStore::from_bytes(None);
        policy.save_into(&mut store).unwrap();
        let bytes = store.get_bytes().unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        st.tensors()
            .into_iter()
            .map(|(n, t)| (n, t.data().to_vec()))
            .collect()
    }

    fn go(cfg: &TrainConfig, ds: &Dataset, start: Start, out: Option<&Path>) -> Trained {
        train(cfg, ds, start, out, &crate::device(), |_| {
            ControlFlow::Continue(())
        })
        .unwrap()
    }

    #[test]
    fn a_tiny_set_is_overfitted() {
        let ds = tiny_set(4);
        // 250 epochs: at 150 the eval-mode predictions (BatchNorm's running statistics, which
        // lag the batch statistics training fits) were 2.1–2.2 cm off on an AVX-512 machine,
        // under 2 cm on an AVX2 one; at 250 they are 2–5 mm off here.
        let t = go(
            &config(vec![traj(250), head(400)], 1e-3),
            &ds,
            Start::Fresh,
            None,
        );
        let first = t.info.history[0].trajectory.unwrap();
        let last_t = t.info.history[249].trajectory.unwrap();
        assert!(
            last_t < 2e-4 && last_t < first / 20.0,
            "L_traj {first} → {last_t}"
        );
        let g0 = t.info.history[250].grasp.unwrap();
        let g1 = t.info.history.last().unwrap().grasp.unwrap();
        assert!(g1 < 0.1 && g1 < g0 / 4.0, "L_grasp {g0} → {g1}");
        // And the network says so on its own inputs.
        let p = crate::infer::Predictor::new(t.policy, t.info).unwrap();
        for s in &ds.samples {
            let goal = [s.goal[0] * 32.0, s.goal[1] * 24.0];
            let out = p.predict(&s.image, &s.mask, 32, 24, goal).unwrap();
            let e = crate::eval::waypoint_error(&out.waypoints, &s.trajectory);
            assert!(e.translation_m < 0.02, "{}: {e:?}", s.episode);
            for (prob, label) in out.grasp_probabilities.iter().zip(&s.grasp) {
                assert!(
                    (prob - label).abs() < 0.3,
                    "{}: {:?} vs {:?}",
                    s.episode,
                    out.grasp_probabilities,
                    s.grasp
                );
            }
        }
    }

    #[test]
    fn a_head_stage_from_the_prior_starts_every_input_at_each_anchors_training_rate() {
        // tiny_set's labels: anchor k feasible on samples i with (k + i) odd. Of 3 samples,
        // anchors 0 and 2 are feasible on 1, anchors 1 and 3 on 2.
        let ds = tiny_set(3);
        let mut stage = head(1);
        stage.from_prior = true;
        // A learning rate too small to move it: what the head starts from.
        let t = go(
            &config(vec![traj(1), stage], 1e-12),
            &ds,
            Start::Fresh,
            None,
        );
        let p = crate::infer::Predictor::new(t.policy, t.info).unwrap();
        let laplace = |f: f32| (f + 1.0) / (3.0 + 2.0);
        let want = [laplace(1.0), laplace(2.0), laplace(1.0), laplace(2.0)];
        for s in &ds.samples {
            let out = p.predict(&s.image, &s.mask, 32, 24, [5.0, 20.0]).unwrap();
            for (got, want) in out.grasp_probabilities.iter().zip(want) {
                assert!((got - want).abs() < 1e-4, "{:?}", out.grasp_probabilities);
            }
        }
    }

    #[test]
    fn save_then_load_predicts_the_same_and_records_its_origin() {
        let ds = tiny_set(4);
        let dir = tempfile::tempdir().unwrap();
        let t = go(
            &config(vec![traj(3), head(2)], 1e-3),
            &ds,
            Start::Fresh,
            Some(dir.path()),
        );
        let s = &ds.samples[1];
        let before = crate::infer::Predictor::new(t.policy.clone(), t.info.clone())
            .unwrap()
            .predict(&s.image, &s.mask, 32, 24, [10.0, 12.0])
            .unwrap();
        // burn's network, what a GPU backend runs, predicts the same to float rounding.
        let burns = crate::infer::Predictor::through_burn(t.policy, t.info.clone())
            .predict(&s.image, &s.mask, 32, 24, [10.0, 12.0])
            .unwrap();
        let pairs = (burns.waypoints.iter().flatten())
            .zip(before.waypoints.iter().flatten())
            .chain(
                burns
                    .grasp_probabilities
                    .iter()
                    .zip(&before.grasp_probabilities),
            );
        for (b, c) in pairs {
            assert!(
                (b - c).abs() <= 1e-5 * b.abs().max(1.0),
                "burn's {b}, compiled {c}"
            );
        }
        let loaded = crate::infer::Predictor::load(dir.path()).unwrap();
        assert_eq!(
            loaded
                .predict(&s.image, &s.mask, 32, 24, [10.0, 12.0])
                .unwrap(),
            before
        );
        assert_eq!(loaded.info.dataset_digest, ds.digest());
        assert_eq!(loaded.info.dataset_samples, 4);
        assert_eq!(
            (loaded.info.stage, loaded.info.config.policy.clone()),
            (2, small())
        );
        assert!(dir.path().join("checkpoint.json").exists());
        // Not a checkpoint: the file is named.
        let bad = dir.path().join("bad.safetensors");
        std::fs::write(&bad, b"xx").unwrap();
        let e = crate::infer::Predictor::load(&bad)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("bad.safetensors"), "{e}");
    }

    #[test]
    fn the_frozen_stage_changes_only_the_grasp_head() {
        for skip in [false, true] {
            frozen_stage_changes_only_the_grasp_head(PolicyConfig {
                goal_skip: skip,
                ..small()
            });
        }
    }

    fn frozen_stage_changes_only_the_grasp_head(policy: PolicyConfig) {
        let ds = tiny_set(4);
        let dir = tempfile::tempdir().unwrap();
        let cfg = |stages| TrainConfig {
            policy: policy.clone(),
            ..config(stages, 1e-3)
        };
        let first = go(&cfg(vec![traj(3)]), &ds, Start::Fresh, Some(dir.path()));
        let before = weights(&first.policy);
        let loaded = weights(&load_policy(dir.path(), &crate::device()).unwrap().0);
        for (name, w) in &before {
            assert!(loaded[name] == *w, "{name} differs after save → load");
        }
        let second = go(
            &cfg(vec![head(5)]),
            &ds,
            Start::From(dir.path().to_path_buf()),
            None,
        );
        let after = weights(&second.policy);
        assert_eq!(
            before.keys().collect::<Vec<_>>(),
            after.keys().collect::<Vec<_>>()
        );
        let mut changed = 0;
        for (name, w) in &before {
            if name.starts_with("grasp.") {
                changed += (after[name] != *w) as usize;
            } else {
                assert!(after[name] == *w, "{name} changed in the frozen stage");
            }
        }
        assert!(changed >= 6, "only {changed} grasp-head tensors changed");
        // Batch-norm running statistics are frozen too: they are among the unchanged tensors.
        assert!(before.keys().any(|k| k.contains("running_mean")));
        // And so is the goal skip, where there is one (saved, loaded, left alone).
        assert_eq!(
            before.keys().any(|k| k.starts_with("goal_skip")),
            policy.goal_skip
        );
    }

    /// A checkpoint's bytes are a function of its weights and metadata: the same policy saved
    /// twice gives the same file (burn orders its metadata by a hash map's seed).
    #[test]
    fn the_same_policy_gives_the_same_file() {
        let policy = Policy::seeded(&small(), 0, &crate::device());
        let info = untrained_small();
        let first = policy_safetensors(&policy, &info).unwrap();
        for _ in 0..8 {
            assert!(policy_safetensors(&policy, &info).unwrap() == first);
        }
        let here = Path::new("sorted.safetensors");
        assert!(load_policy_bytes(&first, here, &crate::device()).is_ok());
    }

    #[test]
    fn the_same_seed_gives_the_same_weights() {
        let ds = tiny_set(4);
        let mut cfg = config(vec![traj(2), head(2)], 1e-3);
        cfg.shift_px = 2; // the shifts are drawn from the seed too
        let a = weights(&go(&cfg, &ds, Start::Fresh, None).policy);
        let b = weights(&go(&cfg, &ds, Start::Fresh, None).policy);
        assert!(a == b);
        let mut other = cfg.clone();
        other.optim.seed = 4;
        assert!(weights(&go(&other, &ds, Start::Fresh, None).policy) != a);
    }

    /// What a short run trains is fixed by the dataset, the configuration and the seed alone:
    /// the same bits with gemm's AVX2 or AVX-512 kernels, any cache and any number of threads
    /// (`crate::product`), so this digest holds on every x86-64 CPU with FMA. A change to
    /// training's arithmetic changes it, and with it the main job's trial outcomes: make such a
    /// change on purpose, and say so in the CHANGELOG.
    #[test]
    fn the_weights_are_the_same_on_every_cpu() {
        let ds = tiny_set(4);
        let mut cfg = config(vec![traj(3), head(3)], 1e-3);
        cfg.policy.goal_skip = true;
        let w = weights(&go(&cfg, &ds, Start::Fresh, None).policy);
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for (name, bytes) in &w {
            for b in name.bytes().chain(bytes.iter().copied()) {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        }
        assert_eq!(
            format!("{h:016x}"),
            "d277e86c9a13cacc",
            "the trained weights' digest"
        );
    }

    #[test]
    fn an_interrupted_run_resumes_to_the_same_weights() {
        let ds = tiny_set(4);
        let mut cfg = config(vec![traj(4), head(3)], 1e-3);
        cfg.optim.batch = 3; // two batches an epoch: the batch order's state matters too
        cfg.shift_px = 2; // and so do the shifts drawn from it
        let whole = weights(&go(&cfg, &ds, Start::Fresh, None).policy);
        for stop_at in [2, 5] {
            let dir = tempfile::tempdir().unwrap();
            let mut n = 0;
            let part = train(
                &cfg,
                &ds,
                Start::Fresh,
                Some(dir.path()),
                &crate::device(),
                |_| {
                    n += 1;
                    if n == stop_at {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                },
            )
            .unwrap();
            assert!(part.info.stage < 2, "stopped at epoch {stop_at}");
            let resumed = go(
                &cfg,
                &ds,
                Start::Resume(dir.path().to_path_buf()),
                Some(dir.path()),
            );
            assert_eq!(resumed.info.history.len(), 7);
            let got = weights(&resumed.policy);
            let differ: Vec<&String> = whole.keys().filter(|k| got[*k] != whole[*k]).collect();
            assert!(
                differ.is_empty(),
                "resumed after epoch {stop_at}: {} of {} tensors differ, e.g. {:?}",
                differ.len(),
                whole.len(),
                &differ[..differ.len().min(5)]
            );
        }
    }
}
