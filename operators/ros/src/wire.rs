//! The two wire formats of ROS messages.
//!
//! * **CDR** (ROS 2: rosbag2, DDS, rmw_zenoh): a 4-byte encapsulation header (`00 01` little
//!   endian, `00 00` big endian, then two option bytes), then the fields in order, each
//!   aligned to its size relative to the end of the header; sequences and strings carry a
//!   `u32` length (strings count their NUL).
//! * **ROS 1**: the fields in order, little endian, unaligned; sequences and strings carry a
//!   `u32` length.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::msg::{Image, ImageMeta};

/// Which serialization a payload is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wire {
    Cdr,
    Ros1,
}

impl Wire {
    /// Decode one message. Bytes after the message are allowed (so a prefix type such as
    /// [`crate::msg::HeaderOnly`] reads only what it needs).
    pub fn decode<T: DeserializeOwned>(self, data: &[u8]) -> Result<T, String> {
        match self {
            Wire::Cdr => {
                let Some((head, body)) = data.split_first_chunk::<4>() else {
                    return Err(format!(
                        "{} bytes: too short for a CDR encapsulation header",
                        data.len()
                    ));
                };
                match [head[0], head[1]] {
                    [0, 1] => cdr_encoding::from_bytes::<T, byteorder_le::LE>(body),
                    [0, 0] => cdr_encoding::from_bytes::<T, byteorder_le::BE>(body),
                    other => {
                        return Err(format!(
                            "CDR encapsulation {:02x} {:02x} (only plain CDR, 00 00 or 00 01, is read)",
                            other[0], other[1]
                        ));
                    }
                }
                .map(|(v, _)| v)
                .map_err(|e| format!("bad CDR: {e}"))
            }
            Wire::Ros1 => {
                let len = u32::try_from(data.len()).map_err(|_| "a message over 4 GiB")?;
                let mut de = serde_rosmsg::de::Deserializer::new(std::io::Cursor::new(data), len);
                T::deserialize(&mut de).map_err(|e| format!("bad ROS 1 message: {e}"))
            }
        }
    }
}

impl Wire {
    /// Decode a `sensor_msgs/Image`. In ROS 1's serialization the pixels are a `uint8[]`
    /// that `serde_rosmsg` reads a byte at a time (a quarter of a RealSense bag's import);
    /// here the crate decodes the fields before them ([`ImageMeta`]) and the pixels, a
    /// little-endian `u32` count and that many bytes, are copied in one piece.
    pub fn decode_image<H: DeserializeOwned>(self, data: &[u8]) -> Result<Image<H>, String> {
        match self {
            Wire::Cdr => self.decode(data),
            Wire::Ros1 => {
                let len = u32::try_from(data.len()).map_err(|_| "a message over 4 GiB")?;
                let mut cursor = std::io::Cursor::new(data);
                let meta: ImageMeta<H> = {
                    let mut de = serde_rosmsg::de::Deserializer::new(&mut cursor, len);
                    ImageMeta::deserialize(&mut de)
                        .map_err(|e| format!("bad ROS 1 message: {e}"))?
                };
                let rest = &data[(cursor.position() as usize).min(data.len())..];
                let Some((count, pixels)) = rest.split_first_chunk::<4>() else {
                    return Err("bad ROS 1 message: it ends before the image's data".into());
                };
                let n = u32::from_le_bytes(*count) as usize;
                let Some(pixels) = pixels.get(..n) else {
                    return Err(format!(
                        "bad ROS 1 message: {n} bytes of image data announced, {} there",
                        pixels.len()
                    ));
                };
                Ok(Image {
                    header: meta.header,
                    height: meta.height,
                    width: meta.width,
                    encoding: meta.encoding,
                    is_bigendian: meta.is_bigendian,
                    step: meta.step,
                    data: pixels.to_vec(),
                })
            }
        }
    }
}

/// `value` as CDR, little endian, with its encapsulation header (what rosbag2 stores and a ROS
/// 2 subscriber expects).
pub fn encode_cdr<T: Serialize>(value: &T) -> Result<Vec<u8>, String> {
    let body = cdr_encoding::to_vec::<T, byteorder_le::LE>(value).map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&[0, 1, 0, 0]);
    out.extend_from_slice(&body);
    Ok(out)
}

/// `value` in ROS 1's serialization (no length prefix: what a bag's message record holds).
pub fn encode_ros1<T: Serialize>(value: &T) -> Result<Vec<u8>, String> {
    let mut v = serde_rosmsg::to_vec(value).map_err(|e| e.to_string())?;
    // serde_rosmsg prefixes the TCPROS length; a bag stores the message alone.
    v.drain(..4.min(v.len()));
    Ok(v)
}

/// cdr-encoding takes its byte order from `byteorder`'s types.
mod byteorder_le {
    pub use byteorder::{BigEndian as BE, LittleEndian as LE};
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{CameraInfo, Header1, Header2, HeaderOnly, Image, Time};

    fn image<H: Default>(header: H) -> Image<H> {
        Image {
            header,
            height: 2,
            width: 3,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        }
    }

    #[test]
    fn cdr_lays_out_an_image_as_ros_2_does() {
        let mut h = Header2 {
            stamp: Time { sec: 7, nanosec: 9 },
            frame_id: "cam".into(),
        };
        let bytes = encode_cdr(&image(h.clone())).unwrap();
        // header, sec, nanosec, "cam\0" with its length, then height at offset 4+16 aligned.
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[4..8], &7i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &4u32.to_le_bytes());
        assert_eq!(&bytes[16..20], b"cam\0");
        assert_eq!(&bytes[20..24], &2u32.to_le_bytes());
        let back: Image<Header2> = Wire::Cdr.decode(&bytes).unwrap();
        assert_eq!(back, image(h.clone()));
        let head: HeaderOnly<Header2> = Wire::Cdr.decode(&bytes).unwrap();
        assert_eq!(head.header, h);
        h.frame_id.clear();
        assert!(Wire::Cdr.decode::<Image<Header2>>(&bytes[..30]).is_err());
    }

    #[test]
    fn images_decode_in_one_piece_as_the_serde_format_decodes_them() {
        let h = Header1 {
            seq: 3,
            stamp: crate::msg::Time1 { secs: 7, nsecs: 9 },
            frame_id: "cam".into(),
        };
        let bytes = encode_ros1(&image(h.clone())).unwrap();
        let fast = Wire::Ros1.decode_image::<Header1>(&bytes).unwrap();
        assert_eq!(fast, Wire::Ros1.decode::<Image<Header1>>(&bytes).unwrap());
        assert_eq!(fast, image(h));
        // Cut inside the pixels, or before their count: errors, not panics.
        let e = Wire::Ros1
            .decode_image::<Header1>(&bytes[..bytes.len() - 1])
            .unwrap_err();
        assert!(
            e.contains("18 bytes of image data announced, 17 there"),
            "{e}"
        );
        assert!(
            Wire::Ros1
                .decode_image::<Header1>(&bytes[..bytes.len() - 20])
                .is_err()
        );
        let cdr = encode_cdr(&image(Header2::default())).unwrap();
        assert_eq!(
            Wire::Cdr.decode_image::<Header2>(&cdr).unwrap(),
            image(Header2::default())
        );
    }

    #[test]
    fn an_unknown_encapsulation_is_named() {
        let mut bytes = encode_cdr(&image(Header2::default())).unwrap();
        bytes[1] = 3; // PL_CDR_LE
        let e = Wire::Cdr.decode::<Image<Header2>>(&bytes).unwrap_err();
        assert!(e.contains("00 03"), "{e}");
        assert!(Wire::Cdr.decode::<Image<Header2>>(&[0, 1]).is_err());
    }

    #[test]
    fn ros_1_messages_round_trip_and_fixed_arrays_carry_no_length() {
        let info = CameraInfo::<Header1> {
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [1.0, 0.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        let bytes = encode_ros1(&info).unwrap();
        // seq, secs, nsecs, frame_id "" (4), height, width, "plumb_bob" (4 + 9), d (4 + 40),
        // k, r (9 × 8 each), p (12 × 8), binning ×2, roi (4 × 4 + 1).
        assert_eq!(bytes.len(), 12 + 4 + 8 + 13 + 44 + 72 * 2 + 96 + 8 + 17);
        let back: CameraInfo<Header1> = Wire::Ros1.decode(&bytes).unwrap();
        assert_eq!(back, info);
        assert!(
            Wire::Ros1
                .decode::<CameraInfo<Header1>>(&bytes[..50])
                .is_err()
        );
    }
}
