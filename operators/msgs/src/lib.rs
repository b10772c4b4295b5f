//! `psi-msgs`: the message types PSI operators exchange, and how each is encoded.
//!
//! # Encodings
//!
//! Every type implements [`psi_operator::Payload`]: a schema name (what graph validation
//! compares between an output and the input it feeds), an MCAP message encoding, and a schema
//! that a recorder writes beside the messages so any MCAP reader can decode them.
//!
//! * PSI's own types (tracks, trajectories, pair labels, …) are **JSON** with a **JSON Schema**
//!   generated from the Rust type by `schemars` (MCAP's `json` / `jsonschema`): readable by
//!   the Python `mcap` reader, by Foxglove, and by `jq`, with no code generation on the other
//!   side. Their sizes are small (a few KiB), so JSON's cost does not matter.
//! * Sensor data and geometry (images, camera calibration, poses, transforms, point clouds)
//!   use the **Foxglove protobuf schemas** ([`sensor`]), so a recording opens in Foxglove
//!   with no plug-in.
//!
//! Define a JSON message with [`json_payload!`].

pub mod command;
pub mod episode;
pub mod perceive;
pub mod policy;
pub mod sensor;
pub mod simulate;
pub mod track;

pub use command::{GripperCommand, JointTrajectory, JointTrajectoryPoint};
pub use episode::{CameraModel, EpisodeInfo, GroundTruth, Pose, SceneObstacle};
pub use perceive::{FrameStatus, ObjectTrack, TrackedFrame};
pub use policy::PolicyPrediction;
pub use psi_operator::{Bytes, DecodeError, Payload, SchemaDef};
pub use simulate::{ObjectTrajectory, PairLabel, PairLabels};
pub use track::PositionTrack;

#[doc(hidden)]
pub mod __private {
    pub use schemars;
    pub use serde_json;
}

/// Implement [`Payload`] for a `Serialize + Deserialize + JsonSchema` type, as JSON
/// (`json_payload!(T, "name", no_schema)` for a type without a JSON Schema).
///
/// ```
/// #[derive(serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
/// struct Hello { text: String }
/// psi_msgs::json_payload!(Hello, "psi.msgs.Hello");
/// ```
#[macro_export]
macro_rules! json_payload {
    ($ty:ty, $name:literal) => {
        impl $crate::Payload for $ty {
            const SCHEMA: &'static str = $name;
            const ENCODING: &'static str = "json";
            fn schema() -> $crate::SchemaDef {
                let schema = $crate::__private::schemars::schema_for!($ty);
                $crate::SchemaDef {
                    name: $name,
                    encoding: "jsonschema",
                    data: ::std::borrow::Cow::Owned(
                        $crate::__private::serde_json::to_vec(&schema).unwrap_or_default(),
                    ),
                }
            }
            fn encode(&self, out: &mut Vec<u8>) {
                // Serializing plain data structs to a Vec cannot fail.
                $crate::__private::serde_json::to_writer(out, self)
                    .expect("JSON encoding of a message type");
            }
            fn decode(body: &$crate::Bytes) -> Result<Self, $crate::DecodeError> {
                $crate::__private::serde_json::from_slice(body).map_err(|e| {
                    $crate::DecodeError::Malformed {
                        schema: $name,
                        reason: e.to_string(),
                    }
                })
            }
        }
    };
    // Types holding fields without a JSON Schema (nalgebra poses): no schema is published.
    ($ty:ty, $name:literal, no_schema) => {
        impl $crate::Payload for $ty {
            const SCHEMA: &'static str = $name;
            const ENCODING: &'static str = "json";
            fn schema() -> $crate::SchemaDef {
                $crate::SchemaDef {
                    name: $name,
                    encoding: "",
                    data: ::std::borrow::Cow::Borrowed(b""),
                }
            }
            fn encode(&self, out: &mut Vec<u8>) {
                // Serializing plain data structs to a Vec cannot fail.
                $crate::__private::serde_json::to_writer(out, self)
                    .expect("JSON encoding of a message type");
            }
            fn decode(body: &$crate::Bytes) -> Result<Self, $crate::DecodeError> {
                $crate::__private::serde_json::from_slice(body).map_err(|e| {
                    $crate::DecodeError::Malformed {
                        schema: $name,
                        reason: e.to_string(),
                    }
                })
            }
        }
    };
}
