//! Inference: one observation (first frame, mask, goal point) → the predicted trajectory and
//! grasp probabilities.
//!
//! On the CPU a [`Predictor`] runs the policy compiled by [`crate::cpu`] (batch norms folded,
//! no tensor library between the products, one core); on a GPU backend, burn's forward.

use crate::ImitateError;
use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};

use crate::cpu::CpuPolicy;
use crate::dataset::resize_observation;
use crate::net::{Policy, WAYPOINTS};
use crate::train::observation_values;
use crate::trainer::{CheckpointInfo, TrainError, load_policy, load_policy_bytes};

/// What the policy predicts for one observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// 16 × (rotation vector, translation), relative to frame 0 (see `dataset`).
    pub waypoints: [[f32; 6]; WAYPOINTS],
    /// K probabilities (sigmoid of the grasp logits).
    pub grasp_probabilities: Vec<f32>,
}

/// A loaded policy, ready to predict.
pub struct Predictor {
    pub info: CheckpointInfo,
    model: Model,
}

/// What a prediction runs: the compiled policy on the CPU (burn's copy of the weights is
/// dropped: a policy is 88 MB of them), burn's network on a GPU backend.
enum Model {
    Cpu(Box<CpuPolicy>),
    Burn { policy: Box<Policy>, device: Device },
}

impl Predictor {
    /// Load a checkpoint folder (or its `policy.safetensors`), on the CPU.
    pub fn load(path: &Path) -> Result<Predictor, TrainError> {
        Predictor::load_on(path, crate::device())
    }

    /// [`Predictor::load`] on `device` (see [`crate::device_named`]).
    pub fn load_on(path: &Path, device: Device) -> Result<Predictor, TrainError> {
        let (policy, info) = load_policy(path, &device)?;
        Predictor::on(policy, info, device).map_err(|e| TrainError::Checkpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// A policy sent as a `policy.safetensors`' bytes (`name` names it in errors), on the CPU.
    pub fn from_safetensors(bytes: &[u8], name: &str) -> Result<Predictor, TrainError> {
        Predictor::from_safetensors_on(bytes, name, crate::device())
    }

    /// [`Predictor::from_safetensors`] on `device` (see [`crate::device_named`]).
    pub fn from_safetensors_on(
        bytes: &[u8],
        name: &str,
        device: Device,
    ) -> Result<Predictor, TrainError> {
        let (policy, info) = load_policy_bytes(bytes, Path::new(name), &device)?;
        Predictor::on(policy, info, device).map_err(|e| TrainError::Checkpoint {
            path: Path::new(name).to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// A policy trained in this process, on the CPU.
    pub fn new(policy: Policy, info: CheckpointInfo) -> Result<Predictor, ImitateError> {
        Predictor::on(policy, info, crate::device())
    }

    /// A predictor that runs burn's network on the CPU, as on a GPU backend (for tests).
    #[cfg(test)]
    pub(crate) fn through_burn(policy: Policy, info: CheckpointInfo) -> Predictor {
        Predictor {
            info,
            model: Model::Burn {
                policy: Box::new(policy),
                device: crate::device(),
            },
        }
    }

    fn on(policy: Policy, info: CheckpointInfo, device: Device) -> Result<Predictor, ImitateError> {
        let c = &info.config.policy;
        let model = if device == crate::device() {
            Model::Cpu(Box::new(CpuPolicy::compile(&policy, c.width, c.height)?))
        } else {
            Model::Burn {
                policy: Box::new(policy),
                device,
            }
        };
        Ok(Predictor { info, model })
    }

    /// `rgb` (`w × h × 3`), `mask` (`w × h`, non-zero = object), goal in pixels of that image.
    pub fn predict(
        &self,
        rgb: &[u8],
        mask: &[u8],
        w: u32,
        h: u32,
        goal_px: [f32; 2],
    ) -> Result<Prediction, ImitateError> {
        let c = &self.info.config.policy;
        // u64: the sides may come from a peer, and their u32 product can overflow.
        let px = u64::from(w) * u64::from(h);
        if rgb.len() as u64 != px * 3 || mask.len() as u64 != px {
            return Err(ImitateError::Observation(format!(
                "a {w}×{h} observation needs {} color and {} mask bytes, found {} and {}",
                px * 3,
                px,
                rgb.len(),
                mask.len()
            )));
        }
        let (img, m) = resize_observation(rgb, mask, w, h, c.width, c.height)
            .ok_or_else(|| ImitateError::Observation("image size mismatch".into()))?;
        let (img, m) = observation_values(&img, &m, c.width, c.height);
        let goal = crate::net::image_fraction([goal_px[0] as f64, goal_px[1] as f64], w, h);
        let (policy, device) = match &self.model {
            Model::Cpu(compiled) => {
                let (t, g) = compiled.forward(&img, &m, goal)?;
                return Ok(Prediction {
                    waypoints: std::array::from_fn(|i| std::array::from_fn(|k| t[i * 6 + k])),
                    grasp_probabilities: g.iter().map(|&l| 1.0 / (1.0 + (-l).exp())).collect(),
                });
            }
            Model::Burn { policy, device } => (policy, device),
        };
        let image = Tensor::from_data(TensorData::new(img, [1, 3, c.height, c.width]), device);
        let mask = Tensor::from_data(TensorData::new(m, [1, 1, c.height, c.width]), device);
        let goal = Tensor::from_data(TensorData::new(goal.to_vec(), [1, 2]), device);
        let (t, g) = policy.forward(image, mask, goal);
        let t: Vec<f32> = t
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ImitateError::Tensor(format!("{e:?}")))?;
        let g: Vec<f32> = burn::tensor::activation::sigmoid(g)
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ImitateError::Tensor(format!("{e:?}")))?;
        Ok(Prediction {
            waypoints: std::array::from_fn(|i| std::array::from_fn(|k| t[i * 6 + k])),
            grasp_probabilities: g,
        })
    }
}
