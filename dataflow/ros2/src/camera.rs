//! `ros2.camera`: episodes from a live ROS 2 camera (the RealSense ROS 2 wrapper with
//! `align_depth.enable:=true`, or any node publishing `sensor_msgs/Image` color, aligned depth
//! and `CameraInfo`), through rmw_zenoh. The same outputs as the other capture sources.
//!
//! Each episode is `duration_s` of the camera, from its first color frame on: its color and
//! depth frames are collected, paired by stamp as a bag's are (`psi_ros::import::pair`), and
//! streamed once complete (an episode's frame count comes before its frames). Depth must be
//! registered to color already (the wrapper's `aligned_depth_to_color`); intrinsics come from
//! the color camera info as they are, the camera's pose from the config.
//!
//! # Masks from an external segmenter
//!
//! With `mask_topic` set, the object's masks come from another process on the zenoh network
//! — a Grounding-SAM or Cutie node on the GPU box, in any language: it subscribes to the
//! color topic and publishes, per frame it segments, a `sensor_msgs/msg/Image` (`mono8` or
//! `8UC1`, the color's size, non-zero = the object) **with that color frame's header stamp**
//! on `mask_topic`, through rmw_zenoh (key
//! `<domain_id>/<mask_topic>/sensor_msgs::msg::dds_::Image_/RIHS01_<hash>`, CDR with the
//! encapsulation header; docs/ros.md). After an episode's last frame the source waits, up to
//! `mask_wait_s`, for the segmenter to catch up (a mask at or past that frame); frame 0's mask
//! is required — the trackers start from it — and later frames' masks go out where they came.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use psi_capture::operator::{outputs, send_frame};
use psi_msgs::{CameraModel, EpisodeInfo};
use psi_operator::{BoxError, BuildInfo, Context, Instance, OperatorDef, PortSpec, Shape, Source};
use psi_ros::convert::{color_rgb8, depth_mm};
use psi_ros::msg::{CameraInfo, Header, Header2, Image};
use psi_ros::wire::Wire;

use crate::names;
use crate::node::{NodeConfig, Ros2Node};

/// `ros2.camera`'s config.
#[derive(Clone, Debug, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// The ROS 2 node the source is.
    pub node: NodeConfig,
    /// `sensor_msgs/Image`, color (rgb8, bgr8, rgba8, bgra8, mono8).
    pub color_topic: String,
    /// `sensor_msgs/Image`, depth registered to color (16UC1 mm, 32FC1 m).
    pub depth_topic: String,
    /// The color camera's `sensor_msgs/CameraInfo`.
    pub camera_info_topic: String,
    /// `sensor_msgs/Image` object masks from an external segmenter, stamped like the color
    /// frames they segment (module docs); none: the graph prompts the tracker instead.
    pub mask_topic: Option<String>,
    /// How long to wait after an episode's last frame for the segmenter to catch up, seconds
    /// (frame 0's mask must have come by then).
    pub mask_wait_s: f64,
    /// Episodes to capture, one after another.
    pub episodes: u32,
    /// Each episode's length, seconds (at most 300: frames are held until it ends).
    pub duration_s: f64,
    /// Give up when no frame arrives for this long, seconds.
    pub timeout_s: f64,
    pub pair_tolerance_ms: f64,
    /// Millimetres per unit of 16-bit depth.
    pub depth_unit_mm: f64,
    /// Episode names: `<name>-<index>`.
    pub name: String,
    pub task: Option<String>,
    pub object: Option<String>,
    pub goal_point_px: Option<[f64; 2]>,
    /// The color camera's pose in the robot base frame (4×4, rows, metres).
    pub camera_to_base: Option<[[f64; 4]; 4]>,
}

impl Default for CameraConfig {
    fn default() -> CameraConfig {
        CameraConfig {
            node: NodeConfig {
                name: "psi_camera".into(),
                ..NodeConfig::default()
            },
            color_topic: psi_ros::import::ROS2_COLOR.into(),
            depth_topic: psi_ros::import::ROS2_DEPTH.into(),
            camera_info_topic: psi_ros::import::ROS2_CAMERA_INFO.into(),
            mask_topic: None,
            mask_wait_s: 5.0,
            episodes: 1,
            duration_s: 10.0,
            timeout_s: 10.0,
            pair_tolerance_ms: 15.0,
            depth_unit_mm: 1.0,
            name: "live".into(),
            task: None,
            object: None,
            goal_point_px: None,
            camera_to_base: None,
        }
    }
}

/// `ros2.camera`.
pub struct CameraOp;

impl OperatorDef for CameraOp {
    const NAME: &'static str = "ros2.camera";
    const SUMMARY: &'static str = "episodes from a live ROS 2 camera through rmw_zenoh: color, \
                                   aligned depth and camera info, paired by stamp";
    const SHAPE: Shape = Shape::Source;
    type Config = CameraConfig;
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn check(c: &CameraConfig) -> Result<(), String> {
        c.node.validate().map_err(|e| e.to_string())?;
        if c.episodes == 0 {
            return Err("`episodes` must be at least 1".into());
        }
        for (name, v, max) in [
            ("duration_s", c.duration_s, 300.0),
            ("timeout_s", c.timeout_s, 3600.0),
            ("pair_tolerance_ms", c.pair_tolerance_ms, 1000.0),
            ("depth_unit_mm", c.depth_unit_mm, 1000.0),
            ("mask_wait_s", c.mask_wait_s, 3600.0),
        ] {
            if !(v > 0.0 && v <= max) {
                return Err(format!("`{name}` must be in (0, {max}], not {v}"));
            }
        }
        Ok(())
    }
    fn build(c: &CameraConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Source(Box::new(CameraSource { c: c.clone() })))
    }
}

#[derive(Default)]
struct Collected {
    color: Vec<(i64, Image<Header2>)>,
    depth: Vec<(i64, Image<Header2>)>,
    mask: Vec<(i64, Image<Header2>)>,
    info: Option<CameraInfo<Header2>>,
    bad: u64,
    last_arrival: Option<Instant>,
}

struct CameraSource {
    c: CameraConfig,
}

#[derive(Clone, Copy)]
enum Stream {
    Color,
    Depth,
    Mask,
}

impl CameraSource {
    /// Each paired frame's mask (`None` where the segmenter sent none), matched to its color
    /// frame by stamp. Waits, up to `mask_wait_s`, until the segmenter has caught up (a mask
    /// at or past the episode's last frame); only frame 0's mask, which the trackers start
    /// from, is required.
    fn masks(
        &self,
        ctx: &Context,
        got: &Mutex<Collected>,
        topic: &str,
        e: u32,
        pairs: &[(i64, i64)],
        info: &CameraInfo<Header2>,
    ) -> Result<Vec<Option<Vec<u8>>>, BoxError> {
        let (first, last) = (pairs[0].0, pairs[pairs.len() - 1].0);
        let waited = Instant::now();
        loop {
            let g = got.lock().unwrap_or_else(|p| p.into_inner());
            let has_first = g.mask.iter().any(|(s, _)| *s == first);
            if ctx.stopping() || (has_first && g.mask.iter().any(|(s, _)| *s >= last)) {
                break;
            }
            drop(g);
            if waited.elapsed().as_secs_f64() > self.c.mask_wait_s {
                if has_first {
                    break;
                }
                return Err(format!(
                    "episode {e}: no mask on `{topic}` stamped {first} ns (frame 0's color stamp) \
                     within {} s: the segmenter must publish each mask with the header of the \
                     color frame it segments",
                    self.c.mask_wait_s
                )
                .into());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let taken = {
            let mut g = got.lock().unwrap_or_else(|p| p.into_inner());
            let (mine, rest) = std::mem::take(&mut g.mask)
                .into_iter()
                .partition::<Vec<_>, _>(|(s, _)| *s <= last);
            g.mask = rest;
            mine
        };
        pairs
            .iter()
            .enumerate()
            .map(|(f, (cst, _))| {
                let Some((_, m)) = taken.iter().rev().find(|(s, _)| s == cst) else {
                    return Ok(None);
                };
                psi_ros::convert::mask_u8(m, info.width, info.height)
                    .map(Some)
                    .map_err(|why| format!("`{topic}` frame {f}: {why}").into())
            })
            .collect()
    }
}

impl Source for CameraSource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let c = &self.c;
        let node = Ros2Node::open(&c.node)?;
        let got: Arc<Mutex<Collected>> = Arc::new(Mutex::new(Collected::default()));
        let image = |stream: Stream| {
            let g = got.clone();
            move |r: crate::node::Received| {
                let mut g = g.lock().unwrap_or_else(|p| p.into_inner());
                match Wire::Cdr.decode::<Image<Header2>>(&r.payload) {
                    Ok(img) => {
                        let stamp = img.header.stamp_ns();
                        match stream {
                            Stream::Color => {
                                g.last_arrival = Some(Instant::now());
                                g.color.push((stamp, img));
                            }
                            Stream::Depth => g.depth.push((stamp, img)),
                            Stream::Mask => g.mask.push((stamp, img)),
                        }
                    }
                    Err(_) => g.bad += 1,
                }
            }
        };
        let _color = node.subscribe(&c.color_topic, &names::IMAGE, 10, image(Stream::Color))?;
        let _depth = node.subscribe(&c.depth_topic, &names::IMAGE, 10, image(Stream::Depth))?;
        let _mask = match &c.mask_topic {
            Some(t) => Some(node.subscribe(t, &names::IMAGE, 10, image(Stream::Mask))?),
            None => None,
        };
        let g = got.clone();
        let _info = node.subscribe(&c.camera_info_topic, &names::CAMERA_INFO, 10, move |r| {
            if let Ok(i) = Wire::Cdr.decode::<CameraInfo<Header2>>(&r.payload) {
                let mut g = g.lock().unwrap_or_else(|p| p.into_inner());
                if g.info.is_none() {
                    g.info = Some(i);
                }
            }
        })?;
        let mut stamp = 0u64;
        for e in 0..c.episodes {
            // Collect: from the first color frame on, for duration_s.
            let waited = Instant::now();
            let started = loop {
                if ctx.stopping() {
                    return Ok(());
                }
                let g = got.lock().unwrap_or_else(|p| p.into_inner());
                if let Some((s, _)) = g.color.first() {
                    break *s;
                }
                drop(g);
                if waited.elapsed().as_secs_f64() > c.timeout_s {
                    return Err(format!(
                        "no color frame on `{}` within {} s",
                        c.color_topic, c.timeout_s
                    )
                    .into());
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            let end = started + (c.duration_s * 1e9) as i64;
            loop {
                if ctx.stopping() {
                    return Ok(());
                }
                let g = got.lock().unwrap_or_else(|p| p.into_inner());
                let past = g.color.last().is_some_and(|(s, _)| *s >= end);
                let quiet = g
                    .last_arrival
                    .is_some_and(|t| t.elapsed().as_secs_f64() > c.timeout_s);
                drop(g);
                if past {
                    break;
                }
                if quiet {
                    return Err(format!(
                        "the camera went quiet for {} s in episode {e}",
                        c.timeout_s
                    )
                    .into());
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            let (color, depth, info) = {
                let mut g = got.lock().unwrap_or_else(|p| p.into_inner());
                let split = |v: &mut Vec<(i64, Image<Header2>)>| {
                    let rest = v.split_off(v.partition_point(|(s, _)| *s < end));
                    std::mem::replace(v, rest)
                };
                // Frames before this episode's start (a previous episode's leftovers) go.
                g.color.retain(|(s, _)| *s >= started);
                g.depth
                    .retain(|(s, _)| *s >= started - (c.pair_tolerance_ms * 1e6) as i64);
                let color = split(&mut g.color);
                let depth = split(&mut g.depth);
                (color, depth, g.info.clone())
            };
            let info = info.ok_or_else(|| {
                format!(
                    "no camera info on `{}` during episode {e}",
                    c.camera_info_topic
                )
            })?;
            let tol = (c.pair_tolerance_ms * 1e6) as i64;
            let cs: Vec<i64> = color.iter().map(|(s, _)| *s).collect();
            let ds: Vec<i64> = depth.iter().map(|(s, _)| *s).collect();
            let (pairs, unmatched_color, unmatched_depth) = psi_ros::import::pair(&cs, &ds, tol);
            if pairs.is_empty() {
                return Err(format!(
                    "episode {e}: no color frame with a depth frame within {} ms ({} color, {} depth)",
                    c.pair_tolerance_ms,
                    cs.len(),
                    ds.len()
                )
                .into());
            }
            if unmatched_color + unmatched_depth > 0 {
                tracing::info!(
                    episode = e,
                    unmatched_color,
                    unmatched_depth,
                    "frames without their other half"
                );
            }
            let median = {
                let mut d: Vec<i64> = pairs.windows(2).map(|w| w[1].0 - w[0].0).collect();
                d.sort_unstable();
                d.get(d.len() / 2).copied().filter(|d| *d > 0)
            };
            let fps = median.map_or(30.0, |d| (1e12 / d as f64).round() / 1000.0);
            let masks = match &c.mask_topic {
                Some(topic) => self.masks(ctx, &got, topic, e, &pairs, &info)?,
                None => Vec::new(),
            };
            let k = info.k;
            let ep = EpisodeInfo {
                episode: e,
                name: format!("{}-{e:03}", c.name),
                task: c.task.clone(),
                object: c.object.clone(),
                mesh: None,
                fps,
                frames: pairs.len() as u32,
                first_stamp_ns: stamp,
                camera: CameraModel {
                    width: info.width,
                    height: info.height,
                    fx: k[0],
                    fy: k[4],
                    cx: k[2],
                    cy: k[5],
                },
                goal_point_px: c.goal_point_px,
                camera_to_base: c.camera_to_base,
                mask_frames: masks
                    .iter()
                    .enumerate()
                    .filter_map(|(f, m)| m.as_ref().map(|_| f as u32))
                    .collect(),
                hard_case: None,
                variant: None,
            };
            ep.check().map_err(|e| format!("ros2.camera: {e}"))?;
            ctx.send("episode", &ep)?;
            let find = |v: &[(i64, Image<Header2>)], s: i64| {
                v.iter().find(|(t, _)| *t == s).map(|(_, i)| i.clone())
            };
            for (f, (cst, dst)) in pairs.iter().enumerate() {
                let (Some(ci), Some(di)) = (find(&color, *cst), find(&depth, *dst)) else {
                    continue;
                };
                let at = |what: &str, why: String| format!("`{what}` frame {f}: {why}");
                let rgb = color_rgb8(&ci).map_err(|e| at(&c.color_topic, e))?;
                let mm = depth_mm(&di, c.depth_unit_mm).map_err(|e| at(&c.depth_topic, e))?;
                if (ci.width, ci.height) != (info.width, info.height)
                    || (di.width, di.height) != (info.width, info.height)
                {
                    return Err(at(
                        &c.color_topic,
                        format!(
                            "color {}×{} and depth {}×{} where the camera info says {}×{} (depth must be aligned to color)",
                            ci.width, ci.height, di.width, di.height, info.width, info.height
                        ),
                    )
                    .into());
                }
                let frame = psi_capture::RgbdFrame {
                    width: info.width,
                    height: info.height,
                    color: rgb,
                    depth_mm: mm,
                    mask: masks.get(f).cloned().flatten(),
                };
                send_frame(ctx, &ep, f as u32, &frame)?;
            }
            stamp = ep.end_stamp_ns();
            ctx.progress(e as u64 + 1, c.episodes as u64);
        }
        Ok(())
    }
}
