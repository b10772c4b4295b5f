//! Property: a damaged bag — a rosbag2 MCAP file or a RealSense-style ROS 1 bag, bytes
//! flipped, cut short, length fields overwritten — is surveyed and imported, or fails with an
//! error naming the file; never a panic, never an unbounded allocation.

use std::path::Path;

use psi_ros::import::{ImportConfig, Survey, TopicNames};
use psi_ros::msg::{CameraInfo, Header1, Header2, Image, Time, Time1};
use psi_ros::wire::{encode_cdr, encode_ros1};
use psi_testkit::{check, mutated};

const W: u32 = 8;
const H: u32 = 6;
const FRAMES: u32 = 3;

fn k() -> [f64; 9] {
    [10.0, 0.0, 4.0, 0.0, 10.0, 3.0, 0.0, 0.0, 1.0]
}

/// The messages of a small recording: (topic, ROS 2 type, stamp ns, message as CDR, as ROS 1).
fn messages() -> Vec<(String, &'static str, u64, Vec<u8>, Vec<u8>)> {
    let mut out = Vec::new();
    let h2 = |ns: u64| Header2 {
        stamp: Time::from_ns(ns as i64),
        frame_id: "camera_color_optical_frame".into(),
    };
    let h1 = |ns: u64| Header1 {
        seq: 0,
        stamp: Time1 {
            secs: (ns / 1_000_000_000) as u32,
            nsecs: (ns % 1_000_000_000) as u32,
        },
        frame_id: String::new(),
    };
    let t0 = 1_700_000_000_000_000_000u64;
    let info2 = CameraInfo {
        header: h2(t0),
        width: W,
        height: H,
        k: k(),
        ..Default::default()
    };
    let info1 = CameraInfo {
        header: h1(t0),
        width: W,
        height: H,
        k: k(),
        ..Default::default()
    };
    out.push((
        "info".to_string(),
        "sensor_msgs/msg/CameraInfo",
        t0,
        encode_cdr(&info2).unwrap(),
        encode_ros1(&info1).unwrap(),
    ));
    for f in 0..FRAMES as u64 {
        let ns = t0 + f * 33_333_333;
        let img = |enc: &str, bpp: u32, byte: u8| Image {
            header: (),
            width: W,
            height: H,
            encoding: enc.into(),
            is_bigendian: 0,
            step: W * bpp,
            data: vec![byte; (W * H * bpp) as usize],
        };
        for (topic, enc, bpp, byte) in [("color", "rgb8", 3, 90u8), ("depth", "16UC1", 2, 3u8)] {
            let i = img(enc, bpp, byte);
            let m2 = Image {
                header: h2(ns),
                width: i.width,
                height: i.height,
                encoding: i.encoding.clone(),
                is_bigendian: 0,
                step: i.step,
                data: i.data.clone(),
            };
            let m1 = Image {
                header: h1(ns),
                width: i.width,
                height: i.height,
                encoding: i.encoding,
                is_bigendian: 0,
                step: i.step,
                data: i.data,
            };
            out.push((
                topic.to_string(),
                "sensor_msgs/msg/Image",
                ns,
                encode_cdr(&m2).unwrap(),
                encode_ros1(&m1).unwrap(),
            ));
        }
    }
    out
}

/// The frames as a rosbag2 MCAP with chunks compressed so (`None`: plain chunks, rosbag2's
/// default, read in place).
fn rosbag2(compression: Option<mcap::Compression>) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .create(&mut buf)
        .unwrap();
    let mut channels = std::collections::HashMap::new();
    for (i, (topic, ty, ns, cdr, _)) in messages().into_iter().enumerate() {
        let topic = match topic.as_str() {
            "info" => psi_ros::import::ROS2_CAMERA_INFO,
            "color" => psi_ros::import::ROS2_COLOR,
            _ => psi_ros::import::ROS2_DEPTH,
        };
        let channel = *channels.entry(topic).or_insert_with(|| {
            let schema = w.add_schema(ty, "ros2msg", b"").unwrap();
            w.add_channel(schema, topic, "cdr", &Default::default())
                .unwrap()
        });
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: ns,
                publish_time: ns,
            },
            &cdr,
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    buf.into_inner()
}

/// A ROS 1 record: its header fields, then its data.
fn record(fields: &[(&str, Vec<u8>)], data: &[u8]) -> Vec<u8> {
    let mut header = Vec::new();
    for (name, value) in fields {
        let field = [name.as_bytes(), b"=", value].concat();
        header.extend_from_slice(&(field.len() as u32).to_le_bytes());
        header.extend_from_slice(&field);
    }
    let mut out = (header.len() as u32).to_le_bytes().to_vec();
    out.extend_from_slice(&header);
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out
}

/// A ROS 1 bag laid out as RealSense writes one: one uncompressed chunk, its connections, an
/// index.
fn ros1_bag() -> Vec<u8> {
    let topic = |t: &str| match t {
        "info" => "/device_0/sensor_1/Color_0/info/camera_info",
        "color" => "/device_0/sensor_1/Color_0/image/data",
        _ => "/device_0/sensor_0/Depth_0/image/data",
    };
    let ros1_type = |ty: &str| ty.replace("/msg/", "/");
    let mut conns: Vec<(String, String)> = Vec::new();
    let mut chunk = Vec::new();
    let mut connection_records = Vec::new();
    for (t, ty, ns, _, ros1) in messages() {
        let name = topic(&t).to_string();
        let id = match conns.iter().position(|(n, _)| *n == name) {
            Some(i) => i,
            None => {
                conns.push((name.clone(), ros1_type(ty)));
                let mut conn_header = Vec::new();
                for (k, v) in [
                    ("topic", name.as_str()),
                    ("type", &ros1_type(ty)),
                    ("md5sum", "00000000000000000000000000000000"),
                    ("message_definition", ""),
                ] {
                    let f = format!("{k}={v}");
                    conn_header.extend_from_slice(&(f.len() as u32).to_le_bytes());
                    conn_header.extend_from_slice(f.as_bytes());
                }
                let r = record(
                    &[
                        ("op", vec![7]),
                        ("conn", ((conns.len() - 1) as u32).to_le_bytes().to_vec()),
                        ("topic", name.as_bytes().to_vec()),
                    ],
                    &conn_header,
                );
                chunk.extend_from_slice(&r);
                connection_records.extend_from_slice(&r);
                conns.len() - 1
            }
        };
        let time = [
            ((ns / 1_000_000_000) as u32).to_le_bytes(),
            ((ns % 1_000_000_000) as u32).to_le_bytes(),
        ]
        .concat();
        chunk.extend_from_slice(&record(
            &[
                ("op", vec![2]),
                ("conn", (id as u32).to_le_bytes().to_vec()),
                ("time", time),
            ],
            &ros1,
        ));
    }
    let chunk_record = record(
        &[
            ("op", vec![5]),
            ("compression", b"none".to_vec()),
            ("size", (chunk.len() as u32).to_le_bytes().to_vec()),
        ],
        &chunk,
    );
    let magic = b"#ROSBAG V2.0\n";
    let header_of = |index_pos: u64| {
        record(
            &[
                ("op", vec![3]),
                ("index_pos", index_pos.to_le_bytes().to_vec()),
                ("conn_count", (conns.len() as u32).to_le_bytes().to_vec()),
                ("chunk_count", 1u32.to_le_bytes().to_vec()),
            ],
            &[b' '; 64],
        )
    };
    let index_pos = (magic.len() + header_of(0).len() + chunk_record.len()) as u64;
    [
        magic.to_vec(),
        header_of(index_pos),
        chunk_record,
        connection_records,
    ]
    .concat()
}

fn survey_and_read(path: &Path) -> Result<(), String> {
    let config = ImportConfig {
        path: path.to_path_buf(),
        topics: TopicNames::default(),
        pair_tolerance_ms: 15.0,
        depth_unit_mm: None,
        camera_to_base: None,
        base_frame: None,
        episodes: Vec::new(),
        name: None,
        task: None,
        object: None,
        mesh: None,
        goal_point_px: None,
    };
    let named = |e: String| {
        if e.contains(&path.display().to_string()) {
            Err(e)
        } else {
            Err(format!("an error that does not name the file: {e}"))
        }
    };
    let survey = match Survey::of(&config) {
        Ok(s) => s,
        Err(e) => return named(e.to_string()).or(Ok(())),
    };
    let mut frames = 0u32;
    match survey.frames(&mut |f| {
        // A damaged compressed chunk can stay self-consistent (an LZ back-reference copies one
        // changed byte into the camera info and every image alike): every frame must be the
        // size its camera info says, not necessarily the size the bag was written at.
        let (w, h) = (survey.color_info.width, survey.color_info.height);
        assert_eq!((f.rgbd.width, f.rgbd.height), (w, h));
        assert_eq!(f.rgbd.color.len(), (w * h * 3) as usize);
        assert_eq!(f.rgbd.depth_mm.len(), (w * h) as usize);
        frames += 1;
        Ok(())
    }) {
        Ok(()) => {
            let want: u32 = survey.episodes.iter().map(|(i, _)| i.frames).sum();
            if frames != want {
                return Err(format!("{frames} frames of {want}"));
            }
            Ok(())
        }
        Err(e) => named(e.to_string()).or(Ok(())),
    }
}

#[test]
fn the_valid_bags_import_whole() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("ok.mcap", rosbag2(None)),
        ("ok-zstd.mcap", rosbag2(Some(mcap::Compression::Zstd))),
        ("ok-lz4.mcap", rosbag2(Some(mcap::Compression::Lz4))),
        ("ok.bag", ros1_bag()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let config: ImportConfig =
            serde_json::from_value(serde_json::json!({"path": path})).unwrap();
        let survey = Survey::of(&config).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(survey.pairs.len(), FRAMES as usize, "{name}");
        assert_eq!(survey.color_info.k, k());
        survey_and_read(&path).unwrap();
    }
}

#[test]
fn damaged_bags_import_or_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (name, valid) in [
        ("damaged.mcap", rosbag2(None)),
        ("damaged-zstd.mcap", rosbag2(Some(mcap::Compression::Zstd))),
        ("damaged-lz4.mcap", rosbag2(Some(mcap::Compression::Lz4))),
        ("damaged.bag", ros1_bag()),
    ] {
        let path = dir.path().join(name);
        check(name, mutated(valid), |bytes| {
            std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
            survey_and_read(&path)
        });
    }
}
