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
use psi_operator::{Bytes, DecodeError, Payload, SchemaDef};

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
    schemas::Timestamp::new_checked((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
        .unwrap_or_default()
}

/// `count` synthetic 640×480-like RGB-D frame pairs (`rgb8` color and `16UC1` depth in mm, as
/// Foxglove RawImages on streams `camera/color` and `camera/depth`), for benchmarks and tests:
/// a textured table plane with a box on it and sensor noise, so compressors see image-like
/// data rather than zeros or white noise.
pub fn synthetic_rgbd(
    count: usize,
    width: u32,
    height: u32,
) -> (Vec<psi_operator::Message>, Vec<psi_operator::StreamInfo>) {
    use psi_operator::{Header, Message, StreamInfo};
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut noise = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let (color_stream, depth_stream): (std::sync::Arc<str>, std::sync::Arc<str>) =
        ("camera/color".into(), "camera/depth".into());
    let mut messages = Vec::with_capacity(count * 2);
    for f in 0..count {
        let t = 1_700_000_000_000_000_000u64 + f as u64 * 33_333_333;
        let shift = f as u32 * 3;
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        let mut depth = Vec::with_capacity((width * height * 2) as usize);
        for y in 0..height {
            for x in 0..width {
                let on_box = (x + 640 - shift % 640) % 640 > 250
                    && (x + 640 - shift % 640) % 640 < 360
                    && y > 180
                    && y < 300;
                let grain = ((x as f32 * 0.05 + (y as f32 * 0.31).sin() * 4.0).sin() * 18.0) as i32;
                let n = (noise() % 7) as i32 - 3;
                let (r, g, b) = if on_box {
                    (40 + n, 90 + n, 200 + n)
                } else {
                    (150 + grain + n, 105 + grain / 2 + n, 60 + n)
                };
                rgb.extend_from_slice(&[
                    r.clamp(0, 255) as u8,
                    g.clamp(0, 255) as u8,
                    b.clamp(0, 255) as u8,
                ]);
                // Table plane from 0.55 m (bottom rows) to 1.2 m (top), the box 6 cm closer;
                // noise ~2 mm at 0.7 m growing with depth², quantised to 1 mm.
                let z = 1200.0 - 650.0 * y as f32 / height as f32 - if on_box { 60.0 } else { 0.0 };
                let sigma = 2.0 * (z / 700.0).powi(2);
                let d = (z + sigma * (((noise() % 2001) as f32 / 1000.0) - 1.0)).round() as u16;
                depth.extend_from_slice(&d.to_le_bytes());
            }
        }
        let img = |data: Vec<u8>, encoding: &str, step: u32, frame_id: &str| {
            RawImage::from(schemas::RawImage {
                timestamp: Some(timestamp(t)),
                frame_id: frame_id.into(),
                width,
                height,
                encoding: encoding.into(),
                step,
                data: data.into(),
            })
        };
        for (stream, image) in [
            (&color_stream, img(rgb, "rgb8", width * 3, "camera_color")),
            (
                &depth_stream,
                img(depth, "16UC1", width * 2, "camera_depth"),
            ),
        ] {
            let mut body = Vec::new();
            image.encode(&mut body);
            messages.push(Message {
                header: Header {
                    stream: stream.clone(),
                    seq: f as u64,
                    timestamp_ns: t,
                    schema: RawImage::SCHEMA.into(),
                    encoding: RawImage::ENCODING.into(),
                },
                body: body.into(),
            });
        }
    }
    let info = |stream: &str| StreamInfo {
        stream: stream.into(),
        key: format!("psi/bench/{stream}"),
        encoding: RawImage::ENCODING,
        schema: RawImage::schema(),
    };
    (messages, vec![info("camera/color"), info("camera/depth")])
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
        assert!(
            inside.contains(&back.0.data.as_ptr()),
            "pixels are a slice of the body"
        );
        assert!(RawImage::decode(&Bytes::from_static(b"\xff\xff\xff")).is_err());
    }
}
