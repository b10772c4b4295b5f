//! PSI's Imitate step: training samples, the policy network, two-stage training,
//! checkpoints, inference.
pub mod bench;
pub mod dataset;
pub mod eval;
pub mod infer;
pub mod net;
pub mod operator;
pub mod plot;
pub mod train;
pub mod trainer;

/// The device training and inference run on: burn's `flex` CPU backend (all cores).
pub fn device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}
