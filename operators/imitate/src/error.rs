//! The errors of this crate's library API (besides [`DatasetError`](crate::dataset::DatasetError)
//! and [`TrainError`](crate::trainer::TrainError), which name the file at fault).

use std::path::PathBuf;

/// Why a backend, a training config, a prediction or a plot failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImitateError {
    #[error("unknown backend `{0}` (flex, cuda, wgpu)")]
    UnknownBackend(String),
    #[error(
        "this psi was built without the `{0}` backend: build with `--features psi-imitate/{0}`"
    )]
    BackendNotBuilt(String),
    /// A training setting out of range (the message names it).
    #[error("{0}")]
    Config(String),
    /// An observation the policy cannot take (sizes that do not match, a bad goal).
    #[error("{0}")]
    Observation(String),
    /// The backend could not hand back a tensor's values.
    #[error("reading a tensor back from the backend: {0}")]
    Tensor(String),
    #[error("{path}: {reason}")]
    Plot { path: PathBuf, reason: String },
}
