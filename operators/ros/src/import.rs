//! Episodes from a bag: what `psi demo import` writes as episode folders and `capture.rosbag`
//! streams.
//!
//! Reading takes two passes over the bag. The first ([`Survey::of`]) decodes only headers,
//! camera infos and transforms: it lists the topics, pairs every color frame with the depth
//! frame nearest in stamp (within `pair_tolerance_ms`; each depth frame used once; the rest
//! counted as unmatched), cuts the pairs into episodes and works out each episode's
//! [`EpisodeInfo`] — so a source can announce an episode before its frames, and every problem
//! (a missing topic, an unknown encoding, a cut with no frames) is found before anything is
//! written. The second ([`Survey::frames`]) decodes the paired images, in stamp order.
//!
//! * **Stamps** are the messages' header stamps (the recorder's receive time where a header
//!   says 0). An episode's frame rate is the median interval of its frames; frame `f` is then
//!   stamped `first + f / fps` (psi's episodes are evenly spaced).
//! * **Depth** becomes millimetres: `16UC1`/`mono16` are millimetres in ROS (REP 118) and
//!   RealSense bags store the sensor's depth unit beside the stream (`Depth Units`, 1 mm
//!   unless set), `32FC1` is metres; NaN, ±∞ and non-positive depths become 0 (no return).
//!   Depth from another camera (a RealSense bag's raw depth stream, or a depth topic whose
//!   camera info differs from the color's) is registered into the color camera: each depth
//!   pixel is unprojected with the depth intrinsics, moved by the depth-to-color extrinsics
//!   (the RealSense bag's `tf` of each stream, or the tf tree) and projected with the color
//!   intrinsics, the nearest surface kept.
//! * **Intrinsics** come from the color camera info's `K` as they are: ROS, OpenCV and psi
//!   all put pixel centres at integers. Distortion is not removed (a warning says when the
//!   coefficients are not zero).
//! * **Camera-to-base** comes from the config (`camera_to_base`, a 4×4 matrix) or from the tf
//!   tree (`base_frame`: the chain of `/tf` and `/tf_static` transforms from it to the color
//!   camera's frame, each edge's first value).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use psi_msgs::{CameraModel, EpisodeInfo};
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::bag::{Bag, BagError, Ending, Flow, Format, Message, Want};
use crate::convert::{color_rgb8, compressed_depth_mm, compressed_rgb8, depth_mm, register_depth};
use crate::msg::{
    CameraInfo, CompressedImage, Float32, Header, Header1, Header2, HeaderOnly, Image, TfMessage,
    Transform, types,
};

/// What to read from a bag and how to cut it (the `capture.rosbag` config, and what
/// `psi demo import` builds from its flags).
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ImportConfig {
    /// The bag: a rosbag2 `.mcap` file or folder (MCAP storage), or a ROS 1 `.bag`
    /// (RealSense Viewer, `rs-record`).
    #[serde(deserialize_with = "psi_operator::paths::resolve")]
    pub path: PathBuf,
    /// Topic names; the defaults are the RealSense ROS 2 wrapper's (rosbag2) or the
    /// RealSense bag's own (ROS 1).
    #[serde(default)]
    pub topics: TopicNames,
    /// Color and depth frames further apart than this are not a pair, milliseconds.
    #[serde(default = "default_tolerance_ms")]
    pub pair_tolerance_ms: f64,
    /// Millimetres per unit of a 16-bit depth image (default: 1, or the RealSense bag's
    /// `Depth Units`).
    #[serde(default)]
    pub depth_unit_mm: Option<f64>,
    /// The color camera's pose in the robot base frame, a 4×4 matrix row by row, metres.
    #[serde(default)]
    pub camera_to_base: Option<[[f64; 4]; 4]>,
    /// Or: look the camera's pose up in the bag's tf tree, from this frame to the color
    /// camera's frame.
    #[serde(default)]
    pub base_frame: Option<String>,
    /// Cut the bag into these episodes (seconds from its first color frame); default: one
    /// episode of the whole bag.
    #[serde(default)]
    pub episodes: Vec<Cut>,
    /// The episode's name (default: the bag's file name); cuts without a name get `-NN`.
    #[serde(default)]
    pub name: Option<String>,
    /// `pick-place`, `pour`, `stir` or `draw`.
    #[serde(default)]
    pub task: Option<String>,
    /// The manipulated object's name.
    #[serde(default)]
    pub object: Option<String>,
    /// A mesh file of the object, for model-based tracking.
    #[serde(default)]
    pub mesh: Option<String>,
    /// The goal point in the first image, pixels.
    #[serde(default)]
    pub goal_point_px: Option<[f64; 2]>,
}

fn default_tolerance_ms() -> f64 {
    15.0
}

/// The topics an import reads.
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TopicNames {
    /// `sensor_msgs/Image` or `sensor_msgs/CompressedImage`, color.
    pub color: Option<String>,
    /// `sensor_msgs/Image` or `CompressedImage` (`compressedDepth`), depth.
    pub depth: Option<String>,
    /// The color camera's `sensor_msgs/CameraInfo`.
    pub camera_info: Option<String>,
    /// The depth camera's `CameraInfo`, when depth is not registered to color already.
    pub depth_camera_info: Option<String>,
}

/// One episode of a bag.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Cut {
    #[serde(default)]
    pub name: Option<String>,
    pub start_s: f64,
    pub end_s: f64,
}

/// What can go wrong with an import.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("`{path}`: {reason}")]
    Bad { path: PathBuf, reason: String },
    #[error(transparent)]
    Folder(#[from] psi_capture::FolderError),
}

/// The RealSense ROS 2 wrapper's topics (`ros2 launch realsense2_camera rs_launch.py
/// align_depth.enable:=true`).
pub const ROS2_COLOR: &str = "/camera/camera/color/image_raw";
pub const ROS2_DEPTH: &str = "/camera/camera/aligned_depth_to_color/image_raw";
pub const ROS2_CAMERA_INFO: &str = "/camera/camera/color/camera_info";

/// A topic psi reads, resolved and checked.
#[derive(Clone, Debug)]
struct Stream {
    name: String,
    compressed: bool,
    /// The RealSense bag's stream prefix (`/device_0/sensor_1/Color_0`), where it has one.
    realsense: Option<String>,
}

/// A camera info, as far as psi needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    /// Row-major, OpenCV convention (pixel centres at integers).
    pub k: [f64; 9],
    pub d: Vec<f64>,
    pub frame_id: String,
}

impl Intrinsics {
    fn of<H: Header>(c: &CameraInfo<H>) -> Intrinsics {
        Intrinsics {
            width: c.width,
            height: c.height,
            k: c.k,
            d: c.d.clone(),
            frame_id: c.header.frame_id().to_string(),
        }
    }
}

/// The first pass's findings: topics, pairs, episodes. See the module docs.
#[derive(Clone, Debug)]
pub struct Survey {
    bag: Bag,
    color: Stream,
    depth: Stream,
    /// Every topic with its type and message count.
    pub topics: BTreeMap<String, (String, u64)>,
    pub color_info: Intrinsics,
    pub depth_info: Option<Intrinsics>,
    /// Depth camera to color camera, when depth must be registered.
    pub depth_to_color: Option<Isometry3<f64>>,
    pub depth_unit_mm: f64,
    /// Color stamps of the paired frames, ns, ascending, with their depth stamps.
    pub pairs: Vec<(i64, i64)>,
    pub unmatched_color: usize,
    pub unmatched_depth: usize,
    /// The episodes, and the range of `pairs` each holds.
    pub episodes: Vec<(EpisodeInfo, std::ops::Range<usize>)>,
    pub warnings: Vec<String>,
    pub ending: Ending,
}

/// One decoded frame of an episode.
pub struct ImportedFrame {
    pub episode: usize,
    pub frame: u32,
    pub rgbd: psi_capture::RgbdFrame,
}

fn bad(path: &Path, reason: impl Into<String>) -> ImportError {
    ImportError::Bad {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn located(bag: &Bag, m: &Message<'_>, reason: String) -> BagError {
    BagError::Message {
        path: bag.path().to_path_buf(),
        topic: m.topic.to_string(),
        reason,
    }
}

fn decode<T: DeserializeOwned>(bag: &Bag, m: &Message<'_>) -> Result<T, BagError> {
    let Some(wire) = m.wire else {
        return Err(located(
            bag,
            m,
            "messages not in CDR (psi reads CDR and ROS 1 messages)".into(),
        ));
    };
    wire.decode(m.data).map_err(|e| located(bag, m, e))
}

/// [`decode`] for `sensor_msgs/Image`, its pixels copied in one piece.
fn decode_image<H: DeserializeOwned>(bag: &Bag, m: &Message<'_>) -> Result<Image<H>, BagError> {
    let Some(wire) = m.wire else {
        return decode(bag, m);
    };
    wire.decode_image(m.data).map_err(|e| located(bag, m, e))
}

/// The header stamp, or the receive time where the header has none.
fn stamp_of<H: Header>(h: &H, m: &Message<'_>) -> i64 {
    match h.stamp_ns() {
        0 => i64::try_from(m.log_time_ns).unwrap_or(i64::MAX),
        s => s,
    }
}

impl Survey {
    /// Read the bag's headers, pair and cut (see the module docs).
    pub fn of(config: &ImportConfig) -> Result<Survey, ImportError> {
        if !(config.pair_tolerance_ms > 0.0) || !config.pair_tolerance_ms.is_finite() {
            return Err(bad(
                &config.path,
                format!(
                    "`pair_tolerance_ms` must be positive, not {}",
                    config.pair_tolerance_ms
                ),
            ));
        }
        if let Some(u) = config.depth_unit_mm
            && !(u > 0.0 && u.is_finite())
        {
            return Err(bad(
                &config.path,
                format!("`depth_unit_mm` must be positive, not {u}"),
            ));
        }
        let bag = Bag::open(&config.path)?;
        match bag.format() {
            Format::Ros1 => survey::<Header1>(bag, config),
            Format::Rosbag2Mcap => survey::<Header2>(bag, config),
        }
    }

    pub fn format(&self) -> Format {
        self.bag.format()
    }

    pub fn color_topic(&self) -> &str {
        &self.color.name
    }

    pub fn depth_topic(&self) -> &str {
        &self.depth.name
    }

    /// The color and depth images, whole.
    fn images(&self, topic: &str) -> Want {
        if topic == self.color.name || topic == self.depth.name {
            Want::Whole
        } else {
            Want::Skip
        }
    }

    /// The paired frames in stamp order, decoded, to `f`.
    pub fn frames(
        &self,
        f: &mut dyn FnMut(ImportedFrame) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        match self.bag.format() {
            Format::Ros1 => frames::<Header1>(self, f),
            Format::Rosbag2Mcap => frames::<Header2>(self, f),
        }
    }
}

#[derive(Default)]
struct Seen {
    topics: BTreeMap<String, (String, u64)>,
    color: Vec<i64>,
    depth: Vec<i64>,
    color_info: Option<Intrinsics>,
    depth_info: Option<Intrinsics>,
    /// (parent, child) → parent-from-child, first value of each edge.
    tf: HashMap<(String, String), Isometry3<f64>>,
    /// RealSense stream prefix → reference-from-stream.
    realsense_tf: HashMap<String, Isometry3<f64>>,
    realsense_depth_unit_m: Option<f32>,
    bad_tf: u64,
}

/// The RealSense bag's stream prefix of a topic (`/device_0/sensor_1/Color_0/image/data` →
/// `/device_0/sensor_1/Color_0`).
fn realsense_prefix(topic: &str) -> Option<String> {
    let mut parts = topic.split('/');
    let (Some(""), Some(d), Some(s), Some(stream)) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return None;
    };
    (d.starts_with("device_") && s.starts_with("sensor_")).then(|| format!("/{d}/{s}/{stream}"))
}

/// The one topic ending in `suffix` (a RealSense bag numbers its devices and sensors).
fn find_suffix(topics: &BTreeMap<String, (String, u64)>, suffix: &str) -> Option<String> {
    let mut found = topics.keys().filter(|t| t.ends_with(suffix));
    let first = found.next()?;
    found.next().is_none().then(|| first.clone())
}

/// How much of each image message the survey reads: its header (stamp and frame id) comes
/// first. The survey reads the camera info, tf and RealSense option messages whole and no
/// others.
const HEADER_BYTES: usize = 4096;

fn describe(topics: &BTreeMap<String, (String, u64)>) -> String {
    if topics.is_empty() {
        return "the bag has no messages".into();
    }
    let list: Vec<String> = topics
        .iter()
        .take(12)
        .map(|(t, (ty, _))| format!("{t} ({ty})"))
        .collect();
    format!(
        "the bag has {}{}",
        list.join(", "),
        if topics.len() > 12 { ", …" } else { "" }
    )
}

fn resolve_stream(
    bag: &Bag,
    topics: &BTreeMap<String, (String, u64)>,
    what: &str,
    given: Option<&String>,
    ros2: &str,
    realsense_suffix: &str,
) -> Result<Stream, ImportError> {
    let name = match given {
        Some(t) => t.clone(),
        None => match bag.format() {
            Format::Rosbag2Mcap => ros2.to_string(),
            Format::Ros1 => find_suffix(topics, realsense_suffix)
                .unwrap_or_else(|| format!("/device_0/sensor_?/{realsense_suffix}")),
        },
    };
    let Some((ty, _)) = topics.get(&name) else {
        return Err(bad(
            bag.path(),
            format!(
                "no {what} topic `{name}` ({}; choose one with `topics.{what}`)",
                describe(topics)
            ),
        ));
    };
    let compressed = match ty.as_str() {
        types::IMAGE => false,
        types::COMPRESSED_IMAGE => true,
        other => {
            return Err(bad(
                bag.path(),
                format!("topic `{name}` is `{other}`, not a sensor_msgs/Image or CompressedImage"),
            ));
        }
    };
    Ok(Stream {
        realsense: realsense_prefix(&name),
        name,
        compressed,
    })
}

fn info_topic(
    bag: &Bag,
    topics: &BTreeMap<String, (String, u64)>,
    given: Option<&String>,
    image: &Stream,
    ros2_default: Option<&str>,
) -> Result<Option<String>, ImportError> {
    let name = match (given, &image.realsense, ros2_default) {
        (Some(t), _, _) => t.clone(),
        (None, Some(prefix), _) => format!("{prefix}/info/camera_info"),
        (None, None, Some(d)) => d.to_string(),
        (None, None, None) => {
            // A sibling `camera_info` of the image topic, if there is one.
            let Some((dir, _)) = image.name.rsplit_once('/') else {
                return Ok(None);
            };
            let sibling = format!("{dir}/camera_info");
            return Ok(topics.contains_key(&sibling).then_some(sibling));
        }
    };
    match topics.get(&name) {
        Some((ty, _)) if ty == types::CAMERA_INFO => Ok(Some(name)),
        Some((ty, _)) => Err(bad(
            bag.path(),
            format!("topic `{name}` is `{ty}`, not a sensor_msgs/CameraInfo"),
        )),
        None if given.is_some() || ros2_default.is_some() => Err(bad(
            bag.path(),
            format!(
                "no camera info topic `{name}` ({}; choose one with `topics.camera_info`)",
                describe(topics)
            ),
        )),
        None => Ok(None),
    }
}

fn survey<H: Header + DeserializeOwned>(
    bag: Bag,
    config: &ImportConfig,
) -> Result<Survey, ImportError> {
    let topics = bag.topics()?.0;
    let t = &config.topics;
    let color = resolve_stream(
        &bag,
        &topics,
        "color",
        t.color.as_ref(),
        ROS2_COLOR,
        "Color_0/image/data",
    )?;
    let depth = resolve_stream(
        &bag,
        &topics,
        "depth",
        t.depth.as_ref(),
        ROS2_DEPTH,
        "Depth_0/image/data",
    )?;
    let color_info_topic = info_topic(
        &bag,
        &topics,
        t.camera_info.as_ref(),
        &color,
        (bag.format() == Format::Rosbag2Mcap && t.color.is_none()).then_some(ROS2_CAMERA_INFO),
    )?
    .ok_or_else(|| {
        bad(
            bag.path(),
            format!(
                "no camera info for `{}` ({}; choose one with `topics.camera_info`)",
                color.name,
                describe(&topics)
            ),
        )
    })?;
    let depth_info_topic = match (&t.depth_camera_info, &depth.realsense) {
        (Some(_), _) | (None, Some(_)) => {
            info_topic(&bag, &topics, t.depth_camera_info.as_ref(), &depth, None)?
        }
        _ => None,
    };
    let mut seen = Seen {
        topics,
        ..Seen::default()
    };
    let want = |topic: &str, type_name: &str| {
        if topic == color.name || topic == depth.name {
            Want::Prefix(HEADER_BYTES)
        } else if topic == color_info_topic
            || Some(topic) == depth_info_topic.as_deref()
            || [types::TF_MESSAGE, types::TRANSFORM, types::FLOAT32].contains(&type_name)
        {
            Want::Whole
        } else {
            Want::Skip
        }
    };
    let ending = bag.read_selected(&want, &mut |m| {
        if m.topic == color.name || m.topic == depth.name {
            let h: HeaderOnly<H> = decode(&bag, &m)?;
            let s = stamp_of(&h.header, &m);
            if m.topic == color.name {
                seen.color.push(s);
            } else {
                seen.depth.push(s);
            }
        } else if m.topic == color_info_topic {
            if seen.color_info.is_none() {
                seen.color_info = Some(Intrinsics::of(&decode::<CameraInfo<H>>(&bag, &m)?));
            }
        } else if Some(m.topic) == depth_info_topic.as_deref() {
            if seen.depth_info.is_none() {
                seen.depth_info = Some(Intrinsics::of(&decode::<CameraInfo<H>>(&bag, &m)?));
            }
        } else if m.type_name == types::TF_MESSAGE {
            // A tf message psi cannot read is skipped (and counted): tf may not be needed.
            let Ok(tf) = decode::<TfMessage<H>>(&bag, &m) else {
                seen.bad_tf += 1;
                return Ok(Flow::Continue);
            };
            for edge in tf.transforms {
                if let Some(iso) = edge.transform.isometry() {
                    seen.tf
                        .entry((
                            frame_name(edge.header.frame_id()).to_string(),
                            frame_name(&edge.child_frame_id).to_string(),
                        ))
                        .or_insert(iso);
                }
            }
        } else if m.type_name == types::TRANSFORM && m.topic.contains("/tf/") {
            // A RealSense bag's extrinsics: `<stream>/tf/<reference>`.
            if let Some(prefix) = realsense_prefix(m.topic) {
                let tf: Transform = decode(&bag, &m)?;
                if let Some(iso) = tf.isometry() {
                    seen.realsense_tf.entry(prefix).or_insert(iso);
                }
            }
        } else if m.type_name == types::FLOAT32
            // `Depth Units` in older bags, `Depth_Units` since librealsense 2.50.
            && (m.topic.ends_with("/option/Depth Units/value")
                || m.topic.ends_with("/option/Depth_Units/value"))
            && depth
                .realsense
                .as_ref()
                .and_then(|p| p.rsplit_once('/'))
                .is_some_and(|(sensor, _)| m.topic.starts_with(sensor))
        {
            let v: Float32 = decode(&bag, &m)?;
            seen.realsense_depth_unit_m.get_or_insert(v.data);
        }
        Ok(Flow::Continue)
    })?;
    let survey = finish_survey(bag, config, color, depth, seen, ending)?;
    probe::<H>(&survey)?;
    Ok(survey)
}

/// Decode the first paired color and depth frames, so that an encoding psi cannot read or an
/// image of the wrong size fails the survey, before anything is written.
fn probe<H: Header + DeserializeOwned>(s: &Survey) -> Result<(), ImportError> {
    let (color, depth) = s.pairs[s.episodes[0].1.start];
    let (mut color_done, mut depth_done) = (false, false);
    s.bag.read_selected(&|topic, _| s.images(topic), &mut |m| {
        let is_color = m.topic == s.color.name;
        if !is_color && m.topic != s.depth.name {
            return Ok(Flow::Continue);
        }
        let h: HeaderOnly<H> = decode(&s.bag, &m)?;
        let stamp = stamp_of(&h.header, &m);
        if is_color && stamp == color && !color_done {
            color_of::<H>(s, &m, stamp)?;
            color_done = true;
        } else if !is_color && stamp == depth && !depth_done {
            depth_of::<H>(s, &m, stamp)?;
            depth_done = true;
        }
        Ok(if color_done && depth_done {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    Ok(())
}

/// Color-from-depth from a RealSense bag's per-stream extrinsics: librealsense writes each
/// stream's `tf/<reference>` as the transform from the reference stream into that stream
/// (`ros_writer::write_extrinsics`, `try_fetch_extrinsics(reference, stream)`), so
/// color-from-depth = color-from-reference · (depth-from-reference)⁻¹.
pub fn realsense_color_from_depth(
    depth_from_ref: &Isometry3<f64>,
    color_from_ref: &Isometry3<f64>,
) -> Isometry3<f64> {
    color_from_ref * depth_from_ref.inverse()
}

/// A tf frame's name as tf2 knows it: ROS 1 names may start with `/` (`/camera_link`), tf2's
/// never do.
fn frame_name(name: &str) -> &str {
    name.trim_start_matches('/')
}

/// Parent-from-child of `child` in `parent`'s frame, through the tf tree (edges both ways;
/// names compared as tf2 does, without a leading `/`).
pub fn lookup(
    tf: &HashMap<(String, String), Isometry3<f64>>,
    parent: &str,
    child: &str,
) -> Option<Isometry3<f64>> {
    let (parent, child) = (frame_name(parent), frame_name(child));
    // Breadth-first from the parent; each frame reached with parent-from-frame.
    let mut reached: HashMap<&str, Isometry3<f64>> = HashMap::new();
    reached.insert(parent, Isometry3::identity());
    let mut queue = std::collections::VecDeque::from([parent]);
    while let Some(frame) = queue.pop_front() {
        if frame == child {
            return reached.get(child).copied();
        }
        let here = reached[frame];
        for ((p, c), iso) in tf {
            let (next, step) = if p == frame {
                (c.as_str(), *iso)
            } else if c == frame {
                (p.as_str(), iso.inverse())
            } else {
                continue;
            };
            if !reached.contains_key(next) {
                reached.insert(next, here * step);
                queue.push_back(next);
            }
        }
    }
    None
}

/// Greedy nearest pairing: each color stamp (ascending) takes the nearest unused depth stamp
/// within `tol`. Returns the pairs and how many stamps of each side went unpaired.
pub fn pair(color: &[i64], depth: &[i64], tol: i64) -> (Vec<(i64, i64)>, usize, usize) {
    let mut depth: Vec<i64> = depth.to_vec();
    depth.sort_unstable();
    depth.dedup();
    let mut used = vec![false; depth.len()];
    let mut pairs = Vec::new();
    let mut color = color.to_vec();
    color.sort_unstable();
    color.dedup();
    for &c in &color {
        let i = depth.partition_point(|&d| d < c);
        let mut best: Option<usize> = None;
        // The nearest unused on each side.
        // (The walks stop past the tolerance, so pairing stays linear in the frames.)
        let tol = tol.unsigned_abs();
        let mut lo = i;
        while lo > 0 && used[lo - 1] && c.abs_diff(depth[lo - 1]) <= tol {
            lo -= 1;
        }
        let mut hi = i;
        while hi < depth.len() && used[hi] && depth[hi].abs_diff(c) <= tol {
            hi += 1;
        }
        for j in [lo.checked_sub(1), Some(hi)].into_iter().flatten() {
            if j < depth.len() && !used[j] && depth[j].abs_diff(c) <= tol {
                best = match best {
                    Some(b) if depth[b].abs_diff(c) <= depth[j].abs_diff(c) => Some(b),
                    _ => Some(j),
                };
            }
        }
        if let Some(j) = best {
            used[j] = true;
            pairs.push((c, depth[j]));
        }
    }
    let unmatched_color = color.len() - pairs.len();
    let unmatched_depth = depth.len() - pairs.len();
    (pairs, unmatched_color, unmatched_depth)
}

fn median_interval_ns(stamps: &[i64]) -> Option<f64> {
    let mut d: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_unstable();
    Some(d[d.len() / 2] as f64)
}

fn finish_survey(
    bag: Bag,
    config: &ImportConfig,
    color: Stream,
    depth: Stream,
    seen: Seen,
    ending: Ending,
) -> Result<Survey, ImportError> {
    let path = bag.path().to_path_buf();
    let mut warnings = Vec::new();
    if let Ending::CutShort(why) = &ending {
        warnings.push(format!(
            "the bag is cut short ({why}); what came before was read"
        ));
    }
    if seen.bad_tf > 0 {
        warnings.push(format!(
            "{} tf messages could not be read and were skipped",
            seen.bad_tf
        ));
    }
    let color_info = seen.color_info.clone().ok_or_else(|| {
        bad(
            &path,
            format!("no camera info message for `{}` in the bag", color.name),
        )
    })?;
    if color_info.width == 0 || color_info.height == 0 || !(color_info.k[0] > 0.0) {
        return Err(bad(
            &path,
            format!(
                "the camera info of `{}` says {}×{} with fx {}: not a calibrated camera",
                color.name, color_info.width, color_info.height, color_info.k[0]
            ),
        ));
    }
    let max = psi_operator::limits::max_image_side();
    if color_info.width as u64 > max || color_info.height as u64 > max {
        return Err(bad(
            &path,
            format!(
                "a {}×{} camera: larger than {max} px a side (PSI_MAX_IMAGE_SIDE)",
                color_info.width, color_info.height
            ),
        ));
    }
    if color_info.d.iter().any(|d| d.abs() > 1e-9) {
        warnings.push(format!(
            "the color camera has distortion coefficients {:?}: psi does not undistort",
            color_info.d
        ));
    }
    // Extrinsics: depth registered into color when they are two cameras.
    let depth_to_color = match &seen.depth_info {
        Some(di) => {
            let same_camera = di.k == color_info.k
                && di.width == color_info.width
                && di.height == color_info.height;
            let realsense = match (&depth.realsense, &color.realsense) {
                (Some(d), Some(c)) => match (seen.realsense_tf.get(d), seen.realsense_tf.get(c)) {
                    (Some(ref_d), Some(ref_c)) => Some(realsense_color_from_depth(ref_d, ref_c)),
                    _ => None,
                },
                _ => None,
            };
            let tree = lookup(&seen.tf, &color_info.frame_id, &di.frame_id);
            match (realsense.or(tree), same_camera) {
                (Some(t), _) => Some(t),
                (None, true) => None,
                (None, false) => {
                    warnings.push(format!(
                        "no extrinsics from `{}` to `{}`: depth registered as if the two \
                         cameras sat at one point",
                        depth.name, color.name
                    ));
                    Some(Isometry3::identity())
                }
            }
        }
        None => None,
    };
    let depth_unit_mm = config
        .depth_unit_mm
        .or(seen
            .realsense_depth_unit_m
            .filter(|u| *u > 0.0 && u.is_finite())
            .map(|u| u as f64 * 1000.0))
        .unwrap_or(1.0);
    let tol = (config.pair_tolerance_ms * 1e6).round() as i64;
    let (pairs, unmatched_color, unmatched_depth) = pair(&seen.color, &seen.depth, tol);
    if pairs.is_empty() {
        return Err(bad(
            &path,
            format!(
                "no color frame of `{}` ({} messages) has a depth frame of `{}` ({}) within \
                 {} ms",
                color.name,
                seen.color.len(),
                depth.name,
                seen.depth.len(),
                config.pair_tolerance_ms
            ),
        ));
    }
    let camera_to_base = match (&config.camera_to_base, &config.base_frame) {
        (Some(m), _) => Some(*m),
        (None, Some(base)) => {
            let iso = lookup(&seen.tf, base, &color_info.frame_id).ok_or_else(|| {
                let frames: std::collections::BTreeSet<&str> = seen
                    .tf
                    .keys()
                    .flat_map(|(p, c)| [p.as_str(), c.as_str()])
                    .collect();
                bad(
                    &path,
                    format!(
                        "no tf chain from `{base}` to the camera's frame `{}` (frames in the \
                         bag's tf: {})",
                        color_info.frame_id,
                        if frames.is_empty() {
                            "none".to_string()
                        } else {
                            frames.into_iter().collect::<Vec<_>>().join(", ")
                        }
                    ),
                )
            })?;
            let m = iso.to_homogeneous();
            Some(std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])))
        }
        (None, None) => None,
    };
    let episodes = cut(&path, config, &pairs, &color_info, camera_to_base)?;
    Ok(Survey {
        bag,
        color,
        depth,
        topics: seen.topics,
        color_info,
        depth_info: seen.depth_info,
        depth_to_color,
        depth_unit_mm,
        pairs,
        unmatched_color,
        unmatched_depth,
        episodes,
        warnings,
        ending,
    })
}

fn cut(
    path: &Path,
    config: &ImportConfig,
    pairs: &[(i64, i64)],
    k: &Intrinsics,
    camera_to_base: Option<[[f64; 4]; 4]>,
) -> Result<Vec<(EpisodeInfo, std::ops::Range<usize>)>, ImportError> {
    let base_name = config.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into())
    });
    let t0 = pairs[0].0;
    let whole = [Cut {
        name: Some(base_name.clone()),
        start_s: 0.0,
        end_s: f64::INFINITY,
    }];
    let cuts: &[Cut] = if config.episodes.is_empty() {
        &whole
    } else {
        &config.episodes
    };
    let mut out = Vec::new();
    for (i, c) in cuts.iter().enumerate() {
        if !(c.start_s >= 0.0) || !(c.end_s > c.start_s) {
            return Err(bad(
                path,
                format!(
                    "episode {i}: `start_s` {} and `end_s` {} (need 0 ≤ start < end)",
                    c.start_s, c.end_s
                ),
            ));
        }
        let at = |s: f64| t0.saturating_add((s * 1e9).min(9e18) as i64);
        let (from, to) = (at(c.start_s), at(c.end_s));
        let range = pairs.partition_point(|p| p.0 < from)..pairs.partition_point(|p| p.0 < to);
        let name = c
            .name
            .clone()
            .unwrap_or_else(|| format!("{base_name}-{i:02}"));
        if range.is_empty() {
            return Err(bad(
                path,
                format!(
                    "episode `{name}` ({} s to {} s) holds no paired frame",
                    c.start_s, c.end_s
                ),
            ));
        }
        if range.len() > psi_msgs::episode::MAX_EPISODE_FRAMES as usize {
            return Err(bad(
                path,
                format!(
                    "episode `{name}` has {} frames (at most {}): cut it with `episodes`",
                    range.len(),
                    psi_msgs::episode::MAX_EPISODE_FRAMES
                ),
            ));
        }
        let stamps: Vec<i64> = pairs[range.clone()].iter().map(|p| p.0).collect();
        let fps = median_interval_ns(&stamps)
            .filter(|d| *d > 0.0)
            // Stamps are whole nanoseconds: 30 fps is 33,333,333 ns, read back as 30.0000003.
            .map(|d| (1e12 / d).round() / 1000.0)
            .unwrap_or(30.0);
        let info = EpisodeInfo {
            episode: i as u32,
            name,
            task: config.task.clone(),
            object: config.object.clone(),
            mesh: config.mesh.clone(),
            fps,
            frames: range.len() as u32,
            first_stamp_ns: stamps[0].max(0) as u64,
            camera: CameraModel {
                width: k.width,
                height: k.height,
                fx: k.k[0],
                fy: k.k[4],
                cx: k.k[2],
                cy: k.k[5],
            },
            goal_point_px: config.goal_point_px,
            camera_to_base,
            mask_frames: Vec::new(),
            hard_case: None,
            variant: None,
        };
        info.check().map_err(|e| bad(path, e))?;
        if let Some((other, r)) =
            out.iter()
                .find(|(o, r): &&(EpisodeInfo, std::ops::Range<usize>)| {
                    o.name == info.name || (r.start < range.end && range.start < r.end)
                })
        {
            let why = if other.name == info.name {
                "has the same name as another"
            } else {
                "overlaps another"
            };
            return Err(bad(
                path,
                format!(
                    "episode `{}` {why} (`{}`, frames {}..{}): cuts must be disjoint and named apart",
                    info.name, other.name, r.start, r.end
                ),
            ));
        }
        out.push((info, range));
    }
    Ok(out)
}

/// One color message as RGB8 at the camera info's size.
fn color_of<H: Header + DeserializeOwned>(
    s: &Survey,
    m: &Message<'_>,
    stamp: i64,
) -> Result<Vec<u8>, BagError> {
    let bag = &s.bag;
    let at = |reason: String| located(bag, m, format!("frame stamped {stamp} ns: {reason}"));
    let (cw, ch) = (s.color_info.width, s.color_info.height);
    let (w, h, rgb) = if s.color.compressed {
        compressed_rgb8(&decode::<CompressedImage<H>>(bag, m)?).map_err(at)?
    } else {
        let img: Image<H> = decode_image(bag, m)?;
        let rgb = color_rgb8(&img).map_err(at)?;
        (img.width, img.height, rgb)
    };
    if (w, h) != (cw, ch) {
        return Err(at(format!(
            "a {w}×{h} image where the camera info says {cw}×{ch}"
        )));
    }
    Ok(rgb)
}

/// One depth message in millimetres, registered into the color camera where it must be.
fn depth_of<H: Header + DeserializeOwned>(
    s: &Survey,
    m: &Message<'_>,
    stamp: i64,
) -> Result<Vec<u16>, BagError> {
    let bag = &s.bag;
    let at = |reason: String| located(bag, m, format!("frame stamped {stamp} ns: {reason}"));
    let (cw, ch) = (s.color_info.width, s.color_info.height);
    let (w, h, mm) = if s.depth.compressed {
        compressed_depth_mm(&decode::<CompressedImage<H>>(bag, m)?, s.depth_unit_mm).map_err(at)?
    } else {
        let img: Image<H> = decode_image(bag, m)?;
        let mm = depth_mm(&img, s.depth_unit_mm).map_err(at)?;
        (img.width, img.height, mm)
    };
    match (&s.depth_to_color, &s.depth_info) {
        (Some(t), Some(di)) => {
            if (w, h) != (di.width, di.height) {
                return Err(at(format!(
                    "a {w}×{h} depth image where its camera info says {}×{}",
                    di.width, di.height
                )));
            }
            Ok(register_depth(
                &mm,
                (w, h),
                &di.k,
                (cw, ch),
                &s.color_info.k,
                t,
            ))
        }
        _ if (w, h) != (cw, ch) => Err(at(format!(
            "a {w}×{h} depth image beside {cw}×{ch} color, and no depth camera info to \
             register it with (`topics.depth_camera_info`)"
        ))),
        _ => Ok(mm),
    }
}

/// A decoded frame waiting for its other half.
#[derive(Default)]
struct Slot {
    color: Option<Vec<u8>>,
    depth: Option<Vec<u16>>,
}

/// How much decoded image data may wait for its other half (color or depth) before the import
/// gives up: a bag whose color and depth sit far apart in file order.
const MAX_PENDING_BYTES: usize = 1 << 30;

fn frames<H: Header + DeserializeOwned>(
    s: &Survey,
    f: &mut dyn FnMut(ImportedFrame) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    // Which pair each wanted stamp belongs to, and which episode each pair.
    let mut episode_of = vec![None; s.pairs.len()];
    for (e, (_, range)) in s.episodes.iter().enumerate() {
        for i in range.clone() {
            episode_of[i] = Some(e);
        }
    }
    let wanted: Vec<usize> = (0..s.pairs.len())
        .filter(|&i| episode_of[i].is_some())
        .collect();
    let by_color: HashMap<i64, usize> = wanted.iter().map(|&i| (s.pairs[i].0, i)).collect();
    let by_depth: HashMap<i64, usize> = wanted.iter().map(|&i| (s.pairs[i].1, i)).collect();
    let (cw, ch) = (s.color_info.width, s.color_info.height);
    let mut pending: BTreeMap<usize, Slot> = BTreeMap::new();
    let frame_bytes = (cw as usize * ch as usize * 5).max(1);
    let max_pending = (MAX_PENDING_BYTES / frame_bytes).max(8);
    let mut next = 0usize; // index into `wanted`
    let mut error: Option<ImportError> = None;
    let bag = &s.bag;
    let result = bag.read_selected(&|topic, _| s.images(topic), &mut |m| {
        let is_color = m.topic == s.color.name;
        if !is_color && m.topic != s.depth.name {
            return Ok(Flow::Continue);
        }
        let h: HeaderOnly<H> = decode(bag, &m)?;
        let stamp = stamp_of(&h.header, &m);
        let index = if is_color {
            by_color.get(&stamp)
        } else {
            by_depth.get(&stamp)
        };
        let Some(&i) = index else {
            return Ok(Flow::Continue);
        };
        let slot = pending.entry(i).or_default();
        if is_color {
            slot.color = Some(color_of::<H>(s, &m, stamp)?);
        } else {
            slot.depth = Some(depth_of::<H>(s, &m, stamp)?);
        }
        // Hand out every complete frame that is next in stamp order.
        while let Some(&i) = wanted.get(next) {
            let Some(slot) = pending.get(&i) else { break };
            if slot.color.is_none() || slot.depth.is_none() {
                break;
            }
            let slot = pending.remove(&i).unwrap_or_default();
            let e = episode_of[i].unwrap_or(0);
            let frame = (i - s.episodes[e].1.start) as u32;
            let rgbd = psi_capture::RgbdFrame {
                width: cw,
                height: ch,
                color: slot.color.unwrap_or_default(),
                depth_mm: slot.depth.unwrap_or_default(),
                mask: None,
            };
            if let Err(err) = f(ImportedFrame {
                episode: e,
                frame,
                rgbd,
            }) {
                error = Some(err);
                return Ok(Flow::Stop);
            }
            next += 1;
        }
        if pending.len() > max_pending {
            return Err(located(
                bag,
                &m,
                format!(
                    "more than {max_pending} frames wait for their color or depth half: the \
                     bag is not in time order"
                ),
            ));
        }
        Ok(Flow::Continue)
    });
    if let Some(e) = error {
        return Err(e);
    }
    result?;
    if next < wanted.len() {
        return Err(bad(
            bag.path(),
            format!(
                "{} of {} paired frames were not found again on the second reading",
                wanted.len() - next,
                wanted.len()
            ),
        ));
    }
    Ok(())
}

/// What [`import_folders`] wrote.
#[derive(Clone, Debug)]
pub struct Written {
    pub dir: PathBuf,
    pub info: EpisodeInfo,
}

/// Write every episode of the survey as an episode folder under `out` (`out/<name>/`);
/// `progress(frames written, frames in all)` after each frame.
pub fn import_folders(
    survey: &Survey,
    out: &Path,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Vec<Written>, ImportError> {
    let total: u64 = survey.episodes.iter().map(|(i, _)| i.frames as u64).sum();
    let mut writers: Vec<Option<psi_capture::EpisodeWriter>> = Vec::new();
    for (info, _) in &survey.episodes {
        writers.push(Some(psi_capture::EpisodeWriter::create(
            &out.join(&info.name),
            info,
        )?));
    }
    let mut done = 0u64;
    let mut written = Vec::new();
    survey.frames(&mut |fr| {
        if let Some(w) = writers[fr.episode].as_mut() {
            w.write_frame(&fr.rgbd)?;
        }
        done += 1;
        progress(done, total);
        if fr.frame + 1 == survey.episodes[fr.episode].0.frames
            && let Some(w) = writers[fr.episode].take()
        {
            let dir = w.finish(None, None)?;
            written.push(Written {
                dir,
                info: survey.episodes[fr.episode].0.clone(),
            });
        }
        Ok(())
    })?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairing_takes_the_nearest_unused_depth_within_the_tolerance() {
        let ms = 1_000_000;
        let color = [0, 33 * ms, 66 * ms, 100 * ms, 133 * ms];
        // 66 has no depth near it; 100 has two (the nearer wins, the other is unmatched).
        let depth = [2 * ms, 31 * ms, 90 * ms, 101 * ms, 135 * ms, 500 * ms];
        let (pairs, uc, ud) = pair(&color, &depth, 5 * ms);
        assert_eq!(
            pairs,
            vec![
                (0, 2 * ms),
                (33 * ms, 31 * ms),
                (100 * ms, 101 * ms),
                (133 * ms, 135 * ms)
            ]
        );
        assert_eq!((uc, ud), (1, 2));
        // A depth frame pairs once: two colors 1 ms either side of it.
        let (pairs, uc, _) = pair(&[9 * ms, 11 * ms], &[10 * ms], 5 * ms);
        assert_eq!((pairs.len(), uc), (1, 1));
    }

    #[test]
    fn a_realsense_color_stream_right_of_depth_sees_points_further_left() {
        // librealsense writes each stream's tf as stream-from-reference; depth is the
        // reference. A color camera 15 mm along +x of depth sees a point 15 mm further to -x.
        let depth_from_ref = Isometry3::identity();
        let color_from_ref = Isometry3::translation(-0.015, 0.0, 0.0);
        let t = realsense_color_from_depth(&depth_from_ref, &color_from_ref);
        let p = t * nalgebra::Point3::new(0.1, 0.0, 0.6);
        assert!((p.x - 0.085).abs() < 1e-12, "{p}");
    }

    #[test]
    fn cuts_must_be_disjoint_and_named_apart() {
        let config = |episodes: serde_json::Value| -> ImportConfig {
            serde_json::from_value(serde_json::json!({"path": "x.mcap", "episodes": episodes}))
                .unwrap()
        };
        let ms = 1_000_000i64;
        let pairs: Vec<(i64, i64)> = (0..90).map(|f| (f * 33 * ms, f * 33 * ms)).collect();
        let k = Intrinsics {
            width: 64,
            height: 48,
            k: [50.0, 0.0, 32.0, 0.0, 50.0, 24.0, 0.0, 0.0, 1.0],
            d: vec![],
            frame_id: "c".into(),
        };
        let path = Path::new("x.mcap");
        let ok = cut(
            path,
            &config(serde_json::json!([{"start_s": 0, "end_s": 1}, {"start_s": 1, "end_s": 2}])),
            &pairs,
            &k,
            None,
        )
        .unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!((ok[0].1.clone(), ok[1].1.clone()), (0..31, 31..61));
        for (episodes, says) in [
            (
                serde_json::json!([{"start_s": 0, "end_s": 1}, {"start_s": 0.5, "end_s": 2}]),
                "overlaps",
            ),
            (
                serde_json::json!([{"name": "a", "start_s": 0, "end_s": 1}, {"name": "a", "start_s": 1, "end_s": 2}]),
                "same name",
            ),
            (
                serde_json::json!([{"start_s": 5, "end_s": 6}]),
                "no paired frame",
            ),
        ] {
            let e = cut(path, &config(episodes), &pairs, &k, None)
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{e}");
        }
    }

    #[test]
    fn the_tf_tree_is_walked_both_ways() {
        let t = |x: f64, y: f64| Isometry3::translation(x, y, 0.0);
        let mut tf = HashMap::new();
        tf.insert(("base".to_string(), "mount".to_string()), t(1.0, 0.0));
        tf.insert(("camera".to_string(), "mount".to_string()), t(0.0, 2.0));
        // camera-from-mount = +2 y, so base-from-camera = base-from-mount · mount-from-camera.
        let b_c = lookup(&tf, "base", "camera").unwrap();
        assert!((b_c.translation.vector - nalgebra::Vector3::new(1.0, -2.0, 0.0)).norm() < 1e-12);
        assert!(lookup(&tf, "base", "elsewhere").is_none());
        assert_eq!(lookup(&tf, "base", "base"), Some(Isometry3::identity()));
        // ROS 1's leading `/` names the same frame (the tree is stored without it).
        assert_eq!(lookup(&tf, "/base", "camera"), Some(b_c));
    }
}
