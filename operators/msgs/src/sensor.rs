//! Sensor data and geometry in the **Foxglove schemas** (protobuf), so a recording opens in
//! Foxglove with no plug-in and any MCAP reader with protobuf support decodes it.
//!
//! [`Foxglove<T>`] carries one of the `foxglove` crate's schema types on a stream; the aliases
//! below name the ones PSI uses. Decoding keeps image and point buffers as slices of the
//! message body (no copy).
//!
//! ```
//! use psi_msgs::{sensor::{RawImage, schemas}, Payload};
//! let img = RawImage::from(schemas::RawImage { width: 2, height: 1, encoding: "mono8".into(), step: 2,
//!     data: vec![1u8, 2].into(), ..Default::default() });
//! let mut body = Vec::new();
//! img.encode(&mut body);
//! let back = RawImage::decode(&body.into()).unwrap();
//! assert_eq!(back.0.data.as_ref(), &[1, 2]);
//! ```

use std::borrow::Cow;

pub use foxglove::messages as schemas;
use psi_dataflow::{Bytes, DecodeError, Payload, SchemaDef};

/// A Foxglove schema message as a psi payload.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Foxglove<T>(pub T);

impl<T> From<T> for Foxglove<T> {
    fn from(t: T) -> Self {
        Foxglove(t)
    }
}

macro_rules! foxglove_payload {
    ($($alias:ident = $ty:ident, $name:literal;)*) => {$(
        #[doc = concat!("`", $name, "` (protobuf).")]
        pub type $alias = Foxglove<schemas::$ty>;

        impl Payload for Foxglove<schemas::$ty> {
            const SCHEMA: &'static str = $name;
            const ENCODING: &'static str = "protobuf";
            fn schema() -> SchemaDef {
                let data = <schemas::$ty as foxglove::Encode>::get_schema().map(|s| s.data).unwrap_or(Cow::Borrowed(b""));
                SchemaDef { name: $name, encoding: "protobuf", data }
            }
            fn encode(&self, out: &mut Vec<u8>) {
                // Encoding into a growable Vec cannot run out of space.
                let _ = foxglove::Encode::encode(&self.0, out);
            }
            fn decode(body: &Bytes) -> Result<Self, DecodeError> {
                <schemas::$ty as foxglove::Decode>::decode(body.clone())
                    .map(Foxglove)
                    .map_err(|e| DecodeError::Malformed { schema: $name, reason: e.to_string() })
            }
        }
    )*};
}

foxglove_payload! {
    RawImage = RawImage, "foxglove.RawImage";
    CompressedImage = CompressedImage, "foxglove.CompressedImage";
    CameraCalibration = CameraCalibration, "foxglove.CameraCalibration";
    PoseInFrame = PoseInFrame, "foxglove.PoseInFrame";
    PosesInFrame = PosesInFrame, "foxglove.PosesInFrame";
    FrameTransform = FrameTransform, "foxglove.FrameTransform";
    FrameTransforms = FrameTransforms, "foxglove.FrameTransforms";
    PointCloud = PointCloud, "foxglove.PointCloud";
    SceneUpdate = SceneUpdate, "foxglove.SceneUpdate";
}

/// A timestamp from nanoseconds since the Unix epoch.
pub fn timestamp(ns: u64) -> schemas::Timestamp {
    schemas::Timestamp::new_checked((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_protobuf_descriptors() {
        let s = RawImage::schema();
        assert_eq!(s.encoding, "protobuf");
        assert!(s.data.len() > 100, "a FileDescriptorSet, not empty");
        assert!(!PointCloud::schema().data.is_empty());
    }

    #[test]
    fn depth_image_round_trips_without_copying_pixels() {
        let pixels: Vec<u8> = (0..640u32 * 2).map(|i| i as u8).collect();
        let img = RawImage::from(schemas::RawImage {
            timestamp: Some(timestamp(1_700_000_000_123_456_789)),
            frame_id: "camera".into(),
            width: 640,
            height: 1,
            encoding: "16UC1".into(),
            step: 1280,
            data: pixels.clone().into(),
        });
        let mut body = Vec::new();
        img.encode(&mut body);
        let body = Bytes::from(body);
        let back = RawImage::decode(&body).unwrap();
        assert_eq!(back, img);
        let inside = body.as_ptr_range();
        assert!(inside.contains(&back.0.data.as_ptr()), "pixels are a slice of the body");
        assert!(RawImage::decode(&Bytes::from_static(b"\xff\xff\xff")).is_err());
    }
}
