//! PSI's Imitate step: training samples, the policy network, two-stage training,
//! checkpoints, inference.
pub mod adamw;
pub mod bench;
pub mod branches;
pub mod conv;
pub mod cpu;
pub mod dataset;
pub mod error;
pub mod eval;
mod flex;
pub mod infer;
pub mod job;
pub mod linear;
pub mod net;
pub mod norm;
pub mod operator;
pub mod plot;
pub mod pool;
pub mod product;
pub mod taps;
pub mod train;
pub mod trainer;

/// burn's device handle (which backend, which GPU).
pub use burn::tensor::Device;
pub use error::ImitateError;

/// The default device: burn's `flex` CPU backend (all cores).
pub fn device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}

/// A device by name: `flex` (the CPU default), or `cuda` / `wgpu` on a GPU box, for a build
/// with the crate's `cuda` / `wgpu` feature.
pub fn device_named(name: &str) -> Result<burn::tensor::Device, ImitateError> {
    match name {
        "flex" | "cpu" => Ok(device()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(burn::tensor::Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(burn::tensor::Device::wgpu(Default::default())),
        #[cfg(not(feature = "cuda"))]
        "cuda" => Err(ImitateError::BackendNotBuilt(name.to_string())),
        #[cfg(not(feature = "wgpu"))]
        "wgpu" => Err(ImitateError::BackendNotBuilt(name.to_string())),
        other => Err(ImitateError::UnknownBackend(other.to_string())),
    }
}
