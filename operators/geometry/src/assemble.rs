//! Putting episodes back together on the consumer's side of a capture stream: whole episodes
//! ([`EpisodeAssembler`], for trackers) or only their first frames ([`FirstFrames`], for the
//! policy and the training set).
//!
//! A capture source sends an episode as one `EpisodeInfo` plus per-frame images on separate
//! streams, which may arrive interleaved in any order (they travel on separate queues, or
//! separate zenoh keys). [`EpisodeAssembler`] takes every message as it comes — it tells them
//! apart by schema and image encoding, so one input or several feed it alike — matches frames
//! to episodes by stamp, and hands out each episode once all of its frames are in.

use std::collections::{BTreeMap, HashMap};

use psi_msgs::EpisodeInfo;
use psi_msgs::sensor::RawImage;
use psi_operator::{Message, Payload};

use crate::{Image, RgbdFrame};

/// A message the assembler cannot use.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    #[error("stream `{stream}`: {reason}")]
    Malformed { stream: String, reason: String },
}

/// An episode with all of its frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub info: EpisodeInfo,
    /// One per frame, in order. Color is kept for every frame unless the assembler was made
    /// with `first_color_only` (then only frame 0 has color; the rest have empty `color`).
    pub frames: Vec<RgbdFrame>,
}

#[derive(Default)]
struct Pending {
    color: Option<Vec<u8>>,
    depth: Option<Vec<u16>>,
    mask: Option<Vec<u8>>,
}

/// Collects capture messages into whole episodes.
#[derive(Default)]
pub struct EpisodeAssembler {
    /// Episodes by first stamp.
    infos: BTreeMap<u64, EpisodeInfo>,
    frames: BTreeMap<u64, Pending>,
    first_color_only: bool,
    /// Episodes already handed out (late duplicates are ignored).
    done: Vec<u32>,
}

impl EpisodeAssembler {
    pub fn new() -> EpisodeAssembler {
        EpisodeAssembler::default()
    }

    /// Keep color for each episode's first frame only (what the policy sees), saving memory
    /// for consumers that work on depth.
    pub fn first_color_only() -> EpisodeAssembler {
        EpisodeAssembler {
            first_color_only: true,
            ..Default::default()
        }
    }

    /// Take one message (an `EpisodeInfo` or a color, depth or mask image; others are
    /// ignored) and return the episodes it completes.
    pub fn push(&mut self, msg: &Message) -> Result<Vec<Episode>, AssembleError> {
        let bad = |reason: String| AssembleError::Malformed {
            stream: msg.header.stream.to_string(),
            reason,
        };
        if &*msg.header.schema == EpisodeInfo::SCHEMA {
            let info = EpisodeInfo::decode(&msg.body).map_err(|e| bad(e.to_string()))?;
            info.check().map_err(bad)?;
            let stamp = info.first_stamp_ns;
            self.infos.insert(stamp, info);
            return Ok(self.complete(stamp).into_iter().collect());
        }
        if &*msg.header.schema != RawImage::SCHEMA {
            return Ok(Vec::new());
        }
        let img = RawImage::decode(&msg.body)
            .map_err(|e| bad(e.to_string()))?
            .0;
        let ns = img
            .timestamp
            .map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64)
            .unwrap_or(0);
        // Sides from a peer: a product that cannot overflow (u32 × u32 fits in u64).
        let n = (u64::from(img.width) * u64::from(img.height)) as usize;
        let pending = self.frames.entry(ns).or_default();
        match img.encoding.as_str() {
            "rgb8" if img.data.len() == n * 3 => pending.color = Some(img.data.to_vec()),
            "16UC1" if img.data.len() == n * 2 => {
                pending.depth = Some(
                    img.data
                        .chunks_exact(2)
                        .map(|b| u16::from_le_bytes([b[0], b[1]]))
                        .collect(),
                )
            }
            "mono8" if img.data.len() == n => pending.mask = Some(img.data.to_vec()),
            e @ ("rgb8" | "16UC1" | "mono8") => {
                return Err(bad(format!(
                    "a {}×{} {e} image of {} bytes",
                    img.width,
                    img.height,
                    img.data.len()
                )));
            }
            _ => return Ok(Vec::new()),
        }
        // The episode this frame belongs to: the last one starting at or before it.
        let owner = self
            .infos
            .range(..=ns.saturating_add(1_000_000))
            .next_back()
            .map(|(s, _)| *s);
        Ok(owner.and_then(|s| self.complete(s)).into_iter().collect())
    }

    /// Episodes whose info arrived but whose frames did not all come (call when the inputs
    /// have ended to report what is missing).
    pub fn incomplete(&self) -> Vec<(String, usize, u32)> {
        self.infos
            .values()
            .filter(|i| !self.done.contains(&i.episode))
            .map(|i| (i.name.clone(), self.frames_of(i).count(), i.frames))
            .collect()
    }

    fn frames_of<'a>(&'a self, info: &EpisodeInfo) -> impl Iterator<Item = (&'a u64, &'a Pending)> {
        let (lo, hi) = (info.first_stamp_ns, info.end_stamp_ns());
        self.frames
            .range(lo.saturating_sub(1_000_000)..hi.saturating_sub(1_000_000))
            .filter(|(_, p)| p.color.is_some() && p.depth.is_some())
    }

    fn complete(&mut self, first_stamp: u64) -> Option<Episode> {
        let info = self.infos.get(&first_stamp)?;
        if self.done.contains(&info.episode) {
            return None;
        }
        // Stamps went through a Foxglove timestamp (ns resolution): exact, but look up by the
        // nearest key within a millisecond to be safe. Nothing is sized from `info.frames`
        // before the frames are there.
        let key = |s: u64| {
            self.frames
                .range(s.saturating_sub(1_000_000)..=s.saturating_add(1_000_000))
                .next()
                .map(|(k, _)| *k)
        };
        let mut keys = Vec::new();
        for f in 0..info.frames {
            let k = key(info.frame_stamp_ns(f))?;
            let p = &self.frames[&k];
            if p.color.is_none()
                || p.depth.is_none()
                || (info.mask_frames.contains(&f) && p.mask.is_none())
            {
                return None;
            }
            keys.push(k);
        }
        let info = info.clone();
        let mut frames = Vec::with_capacity(keys.len());
        for (f, k) in keys.into_iter().enumerate() {
            let p = self.frames.remove(&k).unwrap_or_default();
            let color = if self.first_color_only && f > 0 {
                Vec::new()
            } else {
                p.color.unwrap_or_default()
            };
            frames.push(RgbdFrame {
                width: info.camera.width,
                height: info.camera.height,
                color,
                depth_mm: p.depth.unwrap_or_default(),
                mask: p.mask,
            });
        }
        self.done.push(info.episode);
        self.infos.remove(&first_stamp);
        Some(Episode { info, frames })
    }
}

fn ns_of(img: &psi_msgs::sensor::schemas::RawImage) -> u64 {
    img.timestamp
        .map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64)
        .unwrap_or(0)
}

/// One episode's first frame.
#[derive(Clone, Debug)]
pub struct FirstFrame {
    pub info: EpisodeInfo,
    pub color: Image,
    pub mask: Image,
    /// `16UC1` millimetres, little endian; only when asked for ([`FirstFrames::with_depth`]).
    pub depth: Option<Image>,
}

/// Frame 0's color and mask (and depth, if asked) of each episode, matched by stamp,
/// whatever order the streams arrive in (later frames are dropped as soon as their episode is
/// known): what a consumer of first frames (the policy, the dataset) needs, without holding
/// whole episodes as [`EpisodeAssembler`] does. Inputs, by name: `episode`, `color`, `mask`,
/// `depth`.
#[derive(Default)]
pub struct FirstFrames {
    infos: BTreeMap<u64, EpisodeInfo>,
    color: HashMap<u64, Image>,
    mask: HashMap<u64, Image>,
    depth: Option<HashMap<u64, Image>>,
}

impl FirstFrames {
    /// Also collect (and wait for) each episode's first depth frame.
    pub fn with_depth() -> FirstFrames {
        FirstFrames {
            depth: Some(HashMap::new()),
            ..FirstFrames::default()
        }
    }

    /// Returns the episodes whose first frame became complete.
    pub fn push(&mut self, input: &str, msg: &Message) -> Result<Vec<FirstFrame>, AssembleError> {
        let bad = |reason: String| AssembleError::Malformed {
            stream: msg.header.stream.to_string(),
            reason,
        };
        match input {
            "episode" => {
                let info = EpisodeInfo::decode(&msg.body).map_err(|e| bad(e.to_string()))?;
                info.check().map_err(bad)?;
                let s = info.first_stamp_ns;
                self.infos.insert(s, info);
                // Frames that came before their episode: keep only frame 0.
                let infos = &self.infos;
                let keep = |ns: &u64| {
                    infos
                        .range(..=ns.saturating_add(1_000_000))
                        .next_back()
                        .is_none_or(|(&s0, i)| {
                            ns.abs_diff(s0) < 1_000_000 || *ns >= i.end_stamp_ns()
                        })
                };
                self.color.retain(|ns, _| keep(ns));
                self.mask.retain(|ns, _| keep(ns));
                if let Some(d) = &mut self.depth {
                    d.retain(|ns, _| keep(ns));
                }
                Ok(self.take(s).into_iter().collect())
            }
            "color" | "mask" | "depth" => {
                if input == "depth" && self.depth.is_none() {
                    return Ok(Vec::new());
                }
                let img = RawImage::decode(&msg.body)
                    .map_err(|e| bad(e.to_string()))?
                    .0;
                let ns = ns_of(&img);
                let (want, channels) = match input {
                    "color" => ("rgb8", 3),
                    "mask" => ("mono8", 1),
                    _ => ("16UC1", 2),
                };
                if img.encoding != want
                    || img.data.len() as u64
                        != u64::from(img.width) * u64::from(img.height) * channels as u64
                {
                    return Err(bad(format!(
                        "`{input}`: a {}×{} {} image of {} bytes (expected {want})",
                        img.width,
                        img.height,
                        img.encoding,
                        img.data.len()
                    )));
                }
                let owner = self
                    .infos
                    .range(..=ns.saturating_add(1_000_000))
                    .next_back()
                    .filter(|(_, i)| ns < i.end_stamp_ns())
                    .map(|(&s, _)| s);
                match owner {
                    Some(s) if ns.abs_diff(s) >= 1_000_000 => return Ok(Vec::new()),
                    _ => {}
                }
                let slot = match input {
                    "color" => &mut self.color,
                    "mask" => &mut self.mask,
                    _ => self.depth.get_or_insert_with(HashMap::new),
                };
                slot.insert(
                    owner.unwrap_or(ns),
                    Image {
                        width: img.width,
                        height: img.height,
                        data: img.data.to_vec(),
                    },
                );
                Ok(owner.and_then(|s| self.take(s)).into_iter().collect())
            }
            _ => Ok(Vec::new()),
        }
    }

    fn take(&mut self, s: u64) -> Option<FirstFrame> {
        let depth_ready = self.depth.as_ref().is_none_or(|d| d.contains_key(&s));
        if !(self.color.contains_key(&s)
            && self.mask.contains_key(&s)
            && self.infos.contains_key(&s)
            && depth_ready)
        {
            return None;
        }
        let info = self.infos.get(&s)?.clone();
        let depth = match &mut self.depth {
            Some(d) => Some(d.remove(&s)?),
            None => None,
        };
        Some(FirstFrame {
            info,
            color: self.color.remove(&s)?,
            mask: self.mask.remove(&s)?,
            depth,
        })
    }
}

#[cfg(test)]
mod first_frames_tests {
    use std::sync::Arc;

    use psi_msgs::CameraModel;
    use psi_msgs::sensor::{schemas, timestamp};
    use psi_operator::Header;

    use super::*;
    use psi_operator::Payload;

    fn msg<P: Payload>(p: &P) -> Message {
        let mut body = Vec::new();
        p.encode(&mut body);
        Message {
            header: Header {
                stream: Arc::from("s"),
                seq: 0,
                timestamp_ns: 0,
                schema: Arc::from(P::SCHEMA),
                encoding: Arc::from(P::ENCODING),
            },
            body: body.into(),
        }
    }

    fn info(episode: u32, first_stamp_ns: u64) -> EpisodeInfo {
        EpisodeInfo {
            episode,
            name: format!("e{episode}"),
            task: Some("pour".into()),
            object: None,
            mesh: None,
            fps: 10.0,
            frames: 5,
            first_stamp_ns,
            camera: CameraModel {
                width: 2,
                height: 1,
                fx: 1.0,
                fy: 1.0,
                cx: 1.0,
                cy: 0.5,
            },
            goal_point_px: Some([1.0, 0.0]),
            camera_to_base: None,
            mask_frames: vec![0],
            hard_case: None,
            variant: None,
        }
    }

    fn image(ns: u64, encoding: &str, value: u8) -> Message {
        let ch = if encoding == "rgb8" { 3 } else { 1 };
        msg(&RawImage::from(schemas::RawImage {
            timestamp: Some(timestamp(ns)),
            width: 2,
            height: 1,
            encoding: encoding.into(),
            step: 2 * ch,
            data: vec![value; 2 * ch as usize].into(),
            ..Default::default()
        }))
    }

    #[test]
    fn frame_zero_is_matched_whatever_arrives_first() {
        let mut f = FirstFrames::default();
        // Episode 1's frames 0 and 2 come before its info; episode 0's info before its frames.
        assert!(
            f.push("color", &image(1_000_000_000, "rgb8", 7))
                .unwrap()
                .is_empty()
        );
        assert!(
            f.push("color", &image(1_200_000_000, "rgb8", 9))
                .unwrap()
                .is_empty()
        );
        assert!(f.push("episode", &msg(&info(0, 0))).unwrap().is_empty());
        assert!(
            f.push("color", &image(100_000_000, "rgb8", 1))
                .unwrap()
                .is_empty(),
            "frame 1 is not frame 0"
        );
        assert!(f.push("color", &image(0, "rgb8", 2)).unwrap().is_empty());
        let done = f.push("mask", &image(0, "mono8", 1)).unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!(
            (done[0].info.name.as_str(), done[0].color.data[0]),
            ("e0", 2)
        );
        assert!(
            f.push("mask", &image(1_000_000_000, "mono8", 1))
                .unwrap()
                .is_empty()
        );
        let done = f.push("episode", &msg(&info(1, 1_000_000_000))).unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!(
            (done[0].info.name.as_str(), done[0].color.data[0]),
            ("e1", 7)
        );
        // Nothing of either episode is left behind.
        assert!(f.color.is_empty() && f.mask.is_empty());
        // A wrong image is named.
        let e = f
            .push("color", &image(0, "mono8", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`color`") && e.contains("expected rgb8"), "{e}");
    }

    #[test]
    fn a_peers_numbers_are_checked_before_anything_is_sized_from_them() {
        // An episode that claims 4 billion frames, or a camera of 2^32 pixels a side.
        let mut huge = info(0, 0);
        huge.frames = u32::MAX;
        let mut wide = info(0, 0);
        wide.camera.width = u32::MAX;
        let mut late = info(0, u64::MAX - 5);
        late.fps = 1e-300;
        for bad in [huge, wide, late] {
            let e = EpisodeAssembler::default()
                .push(&msg(&bad))
                .unwrap_err()
                .to_string();
            assert!(e.contains("episode `e0`"), "{e}");
            let e = FirstFrames::default()
                .push("episode", &msg(&bad))
                .unwrap_err()
                .to_string();
            assert!(e.contains("episode `e0`"), "{e}");
        }
        // An image whose sides overflow a u32 product is refused, not wrapped.
        let mut img = image(0, "rgb8", 1);
        let mut raw = RawImage::decode(&img.body).unwrap().0;
        raw.width = 65_536;
        raw.height = 65_536;
        img = msg(&RawImage::from(raw));
        assert!(EpisodeAssembler::default().push(&img).is_err());
        assert!(FirstFrames::default().push("color", &img).is_err());
    }
}
