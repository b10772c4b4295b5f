//! Putting episodes back together on the consumer's side of a capture stream.
//!
//! A capture source sends an episode as one `EpisodeInfo` plus per-frame images on separate
//! streams, which may arrive interleaved in any order (they travel on separate queues, or
//! separate zenoh keys). [`EpisodeAssembler`] takes every message as it comes — it tells them
//! apart by schema and image encoding, so one input or several feed it alike — matches frames
//! to episodes by stamp, and hands out each episode once all of its frames are in.

use std::collections::BTreeMap;

use psi_msgs::EpisodeInfo;
use psi_msgs::sensor::RawImage;
use psi_operator::{Message, Payload};

use crate::synth::RgbdFrame;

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
            if !(info.fps > 0.0) || info.frames == 0 {
                return Err(bad(format!(
                    "episode `{}` has {} frames at {} fps",
                    info.name, info.frames, info.fps
                )));
            }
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
        let n = (img.width * img.height) as usize;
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
            .range(..=ns + 1_000_000)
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
        let stamps: Vec<u64> = (0..info.frames).map(|f| info.frame_stamp_ns(f)).collect();
        // Stamps went through a Foxglove timestamp (ns resolution): exact, but look up by the
        // nearest key within a millisecond to be safe.
        let key = |s: u64| {
            self.frames
                .range(s.saturating_sub(1_000_000)..=s + 1_000_000)
                .next()
                .map(|(k, _)| *k)
        };
        let mut keys = Vec::with_capacity(stamps.len());
        for (f, s) in stamps.iter().enumerate() {
            let k = key(*s)?;
            let p = &self.frames[&k];
            if p.color.is_none()
                || p.depth.is_none()
                || (info.mask_frames.contains(&(f as u32)) && p.mask.is_none())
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
