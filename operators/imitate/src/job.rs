//! Training as jobs: what one trainer needs to train one policy, and the trained policy it
//! hands back, as messages that cross machines.
//!
//! A [`TrainingJob`] is self-contained — its training samples, its [`TrainConfig`] and, for
//! a fine-tuning run, the starting weights — so any worker of an `imitate.train` pool, on any
//! machine, can take it with nothing but the binary. A [`TrainedPolicy`] carries the trained
//! weights (the bytes of the checkpoint's `policy.safetensors`, with its
//! [`CheckpointInfo`](crate::trainer::CheckpointInfo) inside), so prediction needs no shared
//! filesystem either.
//!
//! Both travel as *framed* bodies: a u32 LE length and a JSON header, then each binary part as
//! a u64 LE length and its bytes. Every length is checked against what is left of the body.

use psi_operator::{Bytes, DecodeError, Payload, SchemaDef};
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::trainer::TrainConfig;

/// One policy to train.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingJob {
    /// The policy's name: its checkpoint folder under the trainer's `out`, and how
    /// predictions and reports refer to it (`/` in it becomes `_` in the folder name).
    pub key: String,
    pub config: TrainConfig,
    /// Every sample trains (filter before: [`Dataset::kept`]).
    pub dataset: Dataset,
    /// Fine-tune from these weights (a `policy.safetensors`' bytes); none: fresh weights
    /// from the config's seed.
    pub init: Option<StartWeights>,
}

/// Weights a job starts from, with the name of the policy they came from.
#[derive(Clone, Debug, PartialEq)]
pub struct StartWeights {
    pub name: String,
    pub safetensors: Bytes,
}

/// A trained policy.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainedPolicy {
    pub key: String,
    /// The `policy.safetensors` bytes (with the checkpoint's metadata).
    pub safetensors: Bytes,
    pub summary: TrainingSummary,
}

/// What a training run reports besides its weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The checkpoint folder the trainer wrote (on its machine), if any.
    pub checkpoint: Option<String>,
    pub samples: usize,
    pub dataset_digest: String,
    pub seconds: f64,
    pub final_trajectory_loss: Option<f64>,
    pub final_grasp_loss: Option<f64>,
}

/// A job's checkpoint folder name: the key with path separators made harmless.
pub fn folder_name(key: &str) -> String {
    key.chars()
        .map(|c| match c {
            '/' | '\\' | ':' => '_',
            c => c,
        })
        .collect()
}

#[derive(Serialize, Deserialize)]
struct JobHeader {
    key: String,
    config: TrainConfig,
    init: Option<String>,
}

#[derive(Serialize, Deserialize)]
struct PolicyHeader {
    key: String,
    #[serde(flatten)]
    summary: TrainingSummary,
}

fn frame(out: &mut Vec<u8>, header: &impl Serialize, parts: &[&[u8]]) {
    // Plain data structs serialise to a Vec without fail.
    let json = serde_json::to_vec(header).expect("JSON encoding of a job header");
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    for p in parts {
        out.extend_from_slice(&(p.len() as u64).to_le_bytes());
        out.extend_from_slice(p);
    }
}

/// Splits a framed body into its JSON header and `n` binary parts (zero-copy slices).
fn unframe(
    schema: &'static str,
    body: &Bytes,
    n: usize,
) -> Result<(Bytes, Vec<Bytes>), DecodeError> {
    let bad = |reason: String| DecodeError::Malformed { schema, reason };
    let mut at = 0usize;
    let take = |at: &mut usize, len: usize, what: &str| -> Result<Bytes, DecodeError> {
        let end = at
            .checked_add(len)
            .filter(|&e| e <= body.len())
            .ok_or_else(|| {
                bad(format!(
                    "{what} of {len} bytes at offset {at} passes the body's end ({} bytes)",
                    body.len()
                ))
            })?;
        let part = body.slice(*at..end);
        *at = end;
        Ok(part)
    };
    let len = take(&mut at, 4, "header length")?;
    let len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]) as usize;
    let header = take(&mut at, len, "header")?;
    let mut parts = Vec::with_capacity(n);
    for i in 0..n {
        let l = take(&mut at, 8, "part length")?;
        let l = u64::from_le_bytes(std::array::from_fn(|k| l[k]));
        let l = usize::try_from(l).map_err(|_| bad(format!("part {i}: length {l}")))?;
        parts.push(take(&mut at, l, &format!("part {i}"))?);
    }
    if at != body.len() {
        return Err(bad(format!(
            "{} bytes after the last part",
            body.len() - at
        )));
    }
    Ok((header, parts))
}

fn no_schema(name: &'static str) -> SchemaDef {
    SchemaDef {
        name,
        encoding: "",
        data: std::borrow::Cow::Borrowed(b""),
    }
}

impl Payload for TrainingJob {
    const SCHEMA: &'static str = "psi.imitate.TrainingJob";
    const ENCODING: &'static str = "x-psi-framed";
    fn schema() -> SchemaDef {
        no_schema(Self::SCHEMA)
    }
    fn encode(&self, out: &mut Vec<u8>) {
        let header = JobHeader {
            key: self.key.clone(),
            config: self.config.clone(),
            init: self.init.as_ref().map(|w| w.name.clone()),
        };
        let data = self.dataset.to_bytes();
        let init: &[u8] = self.init.as_ref().map_or(&[], |w| &w.safetensors);
        frame(out, &header, &[&data, init]);
    }
    fn decode(body: &Bytes) -> Result<Self, DecodeError> {
        let bad = |reason: String| DecodeError::Malformed {
            schema: Self::SCHEMA,
            reason,
        };
        let (header, parts) = unframe(Self::SCHEMA, body, 2)?;
        let h: JobHeader =
            serde_json::from_slice(&header).map_err(|e| bad(format!("header: {e}")))?;
        let dataset = Dataset::from_bytes(&parts[0]).map_err(|e| bad(format!("dataset: {e}")))?;
        let init = match h.init {
            Some(name) if !parts[1].is_empty() => Some(StartWeights {
                name,
                safetensors: parts[1].clone(),
            }),
            Some(name) => return Err(bad(format!("starts from `{name}` but has no weights"))),
            None => None,
        };
        Ok(TrainingJob {
            key: h.key,
            config: h.config,
            dataset,
            init,
        })
    }
}

impl Payload for TrainedPolicy {
    const SCHEMA: &'static str = "psi.imitate.TrainedPolicy";
    const ENCODING: &'static str = "x-psi-framed";
    fn schema() -> SchemaDef {
        no_schema(Self::SCHEMA)
    }
    fn encode(&self, out: &mut Vec<u8>) {
        let header = PolicyHeader {
            key: self.key.clone(),
            summary: self.summary.clone(),
        };
        frame(out, &header, &[&self.safetensors]);
    }
    fn decode(body: &Bytes) -> Result<Self, DecodeError> {
        let (header, mut parts) = unframe(Self::SCHEMA, body, 1)?;
        let h: PolicyHeader =
            serde_json::from_slice(&header).map_err(|e| DecodeError::Malformed {
                schema: Self::SCHEMA,
                reason: format!("header: {e}"),
            })?;
        Ok(TrainedPolicy {
            key: h.key,
            safetensors: parts.remove(0),
            summary: h.summary,
        })
    }
}

/// Ask `imitate.predict` for policy `policy`'s prediction on episode `episode`'s first frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PredictionRequest {
    pub policy: String,
    /// The episode's name (as in its `EpisodeInfo`).
    pub episode: String,
}

psi_msgs::json_payload!(PredictionRequest, "psi.imitate.PredictionRequest");

#[cfg(test)]
mod tests {
    use super::*;

    fn job(init: Option<StartWeights>) -> TrainingJob {
        TrainingJob {
            key: "data-model/pour/filtered".into(),
            config: TrainConfig::default(),
            dataset: Dataset::new(32, 24, 8, Some("xarm7".into())),
            init,
        }
    }

    #[test]
    fn a_job_and_a_policy_round_trip() {
        for init in [
            None,
            Some(StartWeights {
                name: "pretrain".into(),
                safetensors: Bytes::from(vec![1u8, 2, 3]),
            }),
        ] {
            let j = job(init);
            let mut body = Vec::new();
            j.encode(&mut body);
            assert_eq!(TrainingJob::decode(&Bytes::from(body)).unwrap(), j);
        }
        let p = TrainedPolicy {
            key: "pretrain".into(),
            safetensors: Bytes::from(vec![9u8; 40]),
            summary: TrainingSummary {
                checkpoint: None,
                samples: 3,
                dataset_digest: "abc".into(),
                seconds: 1.5,
                final_trajectory_loss: Some(0.1),
                final_grasp_loss: None,
            },
        };
        let mut body = Vec::new();
        p.encode(&mut body);
        assert_eq!(TrainedPolicy::decode(&Bytes::from(body)).unwrap(), p);
    }

    #[test]
    fn a_truncated_or_lying_body_is_an_error_not_a_panic() {
        let mut body = Vec::new();
        job(None).encode(&mut body);
        for cut in [0, 3, 4, 10, body.len() - 1] {
            let e = TrainingJob::decode(&Bytes::from(body[..cut].to_vec())).unwrap_err();
            assert!(e.to_string().contains("TrainingJob"), "{e}");
        }
        // A part length past the end of the body.
        let hlen = u32::from_le_bytes(body[..4].try_into().unwrap()) as usize;
        let mut lying = body.clone();
        lying[4 + hlen..4 + hlen + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        let e = TrainingJob::decode(&Bytes::from(lying)).unwrap_err();
        assert!(e.to_string().contains("passes the body's end"), "{e}");
        let mut extra = body;
        extra.push(0);
        assert!(TrainingJob::decode(&Bytes::from(extra)).is_err());
        assert_eq!(folder_name("a/b:c"), "a_b_c");
    }
}
