//! Position tracks of the manipulated object.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The 3D center of the manipulated object through one episode, in meters in the camera frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PositionTrack {
    pub episode: u32,
    /// What produced the positions (`observed`, `smoothed`, …).
    pub method: String,
    /// Seconds since the episode's first frame, one per position.
    pub stamps_s: Vec<f64>,
    pub positions: Vec<[f64; 3]>,
    /// Ground truth where known (synthetic episodes), one per position; empty otherwise.
    #[serde(default)]
    pub truth: Vec<[f64; 3]>,
}

crate::json_payload!(PositionTrack, "psi.msgs.PositionTrack");

impl PositionTrack {
    /// Root-mean-square distance to the ground truth, in meters (`None` without truth).
    pub fn rmse(&self) -> Option<f64> {
        if self.truth.len() != self.positions.len() || self.truth.is_empty() {
            return None;
        }
        let sum: f64 = self
            .positions
            .iter()
            .zip(&self.truth)
            .map(|(p, t)| (0..3).map(|i| (p[i] - t[i]).powi(2)).sum::<f64>())
            .sum();
        Some((sum / self.positions.len() as f64).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use psi_operator::{Bytes, Payload};

    #[test]
    fn round_trip_and_schema() {
        let t = PositionTrack {
            episode: 3,
            method: "observed".into(),
            stamps_s: vec![0.0, 0.033],
            positions: vec![[0.0, 0.1, 0.7], [0.01, 0.1, 0.7]],
            truth: vec![[0.0, 0.1, 0.7], [0.0, 0.1, 0.7]],
        };
        let mut buf = Vec::new();
        t.encode(&mut buf);
        assert_eq!(PositionTrack::decode(&Bytes::from(buf)).unwrap(), t);
        let schema: serde_json::Value =
            serde_json::from_slice(&PositionTrack::schema().data).unwrap();
        assert!(schema["properties"]["positions"].is_object(), "{schema}");
        assert!((t.rmse().unwrap() - (0.0001f64 / 2.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn malformed_body_is_an_error() {
        assert!(PositionTrack::decode(&Bytes::from_static(b"{\"episode\": \"x\"}")).is_err());
    }
}
