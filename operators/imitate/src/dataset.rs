//! Training samples and the dataset file.
//!
//! One [`TrainingSample`] per demonstration: the first RGB frame, the object's binary mask,
//! the 2D goal point, the object trajectory resampled to [`WAYPOINTS`] waypoints in the frame
//! centred at u, and the K anchor-grasp labels from Simulate.
//!
//! A [`Dataset`] is stored as one **safetensors** file, so training can run again without the
//! pipeline and any safetensors reader (Python's `safetensors`, `numpy`) can open it:
//!
//! | tensor | dtype | shape |
//! |---|---|---|
//! | `image` | u8 | N × H × W × 3 (RGB) |
//! | `mask` | u8 | N × H × W (0 / 1) |
//! | `goal` | f32 | N × 2 (pixel / image size, in [0, 1]) |
//! | `trajectory` | f32 | N × 16 × 6 (rotation vector rad, translation m) |
//! | `grasp` | f32 | N × K (1 = the pair succeeded) |
//! | `kept` | u8 | N (1 = some anchor grasp performs the trajectory) |
//!
//! The header's `__metadata__["psi.dataset"]` holds the per-sample names, tasks, sources and
//! robot as JSON ([`DatasetInfo`]).
//!
//! **Waypoint convention.** Waypoint `i` (0-based) is the object's pose at time
//! `(i + 1) / 16` of the demonstration, relative to its pose at frame 0, with axes of the
//! robot base frame: rotation `R_t R_0ᵀ` as a rotation vector, translation `p_t − p_0`
//! (`p_0` = u). It does not depend on how the object frame's orientation was chosen, and
//! [`poses_from_waypoints`] turns a prediction back into base-frame poses around u.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use psi_msgs::Pose;
use safetensors::{Dtype, SafeTensors, View};
use serde::{Deserialize, Serialize};

use crate::net::WAYPOINTS;

/// Why a dataset could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a PSI dataset: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("not a PSI dataset: {0}")]
    Malformed(String),
    #[error("sample `{episode}`: {reason}")]
    Sample { episode: String, reason: String },
}

/// One demonstration, ready for training.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSample {
    pub episode: String,
    pub task: Option<String>,
    /// What produced the trajectory (`ground-truth`, `icp`, `model`).
    pub source: String,
    /// RGB, row-major, `width × height × 3`.
    pub image: Vec<u8>,
    /// 0 / 1, `width × height`.
    pub mask: Vec<u8>,
    /// The goal point over the image size, in [0, 1].
    pub goal: [f32; 2],
    pub trajectory: [[f32; 6]; WAYPOINTS],
    /// K labels, 1.0 = success.
    pub grasp: Vec<f32>,
    pub kept: bool,
}

/// Per-sample metadata, and the file's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    pub version: u32,
    pub width: usize,
    pub height: usize,
    pub anchors: usize,
    pub robot: Option<String>,
    pub episodes: Vec<String>,
    pub tasks: Vec<Option<String>>,
    pub sources: Vec<String>,
}

/// A set of training samples of one image size and one K.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub width: usize,
    pub height: usize,
    pub anchors: usize,
    pub robot: Option<String>,
    pub samples: Vec<TrainingSample>,
}

struct Raw<'a>(Dtype, Vec<usize>, &'a [u8]);

impl View for &Raw<'_> {
    fn dtype(&self) -> Dtype {
        self.0
    }
    fn shape(&self) -> &[usize] {
        &self.1
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(self.2)
    }
    fn data_len(&self) -> usize {
        self.2.len()
    }
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

impl Dataset {
    pub fn new(width: usize, height: usize, anchors: usize, robot: Option<String>) -> Dataset {
        Dataset {
            width,
            height,
            anchors,
            robot,
            samples: Vec::new(),
        }
    }

    /// Add a sample, checking its sizes against the dataset's.
    pub fn push(&mut self, s: TrainingSample) -> Result<(), DatasetError> {
        let bad = |reason: String| DatasetError::Sample {
            episode: s.episode.clone(),
            reason,
        };
        if s.image.len() != self.width * self.height * 3 || s.mask.len() != self.width * self.height
        {
            return Err(bad(format!(
                "image/mask of {}/{} bytes for a {}×{} dataset",
                s.image.len(),
                s.mask.len(),
                self.width,
                self.height
            )));
        }
        if s.grasp.len() != self.anchors {
            return Err(bad(format!(
                "{} grasp labels for K = {}",
                s.grasp.len(),
                self.anchors
            )));
        }
        if s.trajectory
            .iter()
            .flatten()
            .chain(&s.goal)
            .any(|v| !v.is_finite())
        {
            return Err(bad("a trajectory or goal value is not finite".into()));
        }
        self.samples.push(s);
        Ok(())
    }

    /// The samples Simulate kept (the training set of full PSI).
    pub fn kept(&self) -> Dataset {
        Dataset {
            samples: self.samples.iter().filter(|s| s.kept).cloned().collect(),
            ..self.clone_empty()
        }
    }

    fn clone_empty(&self) -> Dataset {
        Dataset::new(self.width, self.height, self.anchors, self.robot.clone())
    }

    /// The samples at `indices`, in that order.
    pub fn subset(&self, indices: &[usize]) -> Dataset {
        Dataset {
            samples: indices.iter().map(|&i| self.samples[i].clone()).collect(),
            ..self.clone_empty()
        }
    }

    fn info(&self) -> DatasetInfo {
        DatasetInfo {
            version: 1,
            width: self.width,
            height: self.height,
            anchors: self.anchors,
            robot: self.robot.clone(),
            episodes: self.samples.iter().map(|s| s.episode.clone()).collect(),
            tasks: self.samples.iter().map(|s| s.task.clone()).collect(),
            sources: self.samples.iter().map(|s| s.source.clone()).collect(),
        }
    }

    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.samples.len();
        let (w, h, k) = (self.width, self.height, self.anchors);
        let image: Vec<u8> = self
            .samples
            .iter()
            .flat_map(|s| s.image.iter().copied())
            .collect();
        let mask: Vec<u8> = self
            .samples
            .iter()
            .flat_map(|s| s.mask.iter().copied())
            .collect();
        let goal = f32_bytes(self.samples.iter().flat_map(|s| s.goal));
        let traj = f32_bytes(
            self.samples
                .iter()
                .flat_map(|s| s.trajectory.into_iter().flatten()),
        );
        let grasp = f32_bytes(self.samples.iter().flat_map(|s| s.grasp.iter().copied()));
        let kept: Vec<u8> = self.samples.iter().map(|s| s.kept as u8).collect();
        let tensors = [
            ("image", Raw(Dtype::U8, vec![n, h, w, 3], &image)),
            ("mask", Raw(Dtype::U8, vec![n, h, w], &mask)),
            ("goal", Raw(Dtype::F32, vec![n, 2], &goal)),
            ("trajectory", Raw(Dtype::F32, vec![n, WAYPOINTS, 6], &traj)),
            ("grasp", Raw(Dtype::F32, vec![n, k], &grasp)),
            ("kept", Raw(Dtype::U8, vec![n], &kept)),
        ];
        let meta: std::collections::HashMap<String, String> = [(
            "psi.dataset".to_string(),
            serde_json::to_string(&self.info()).unwrap_or_default(),
        )]
        .into();
        // Serializing in-memory tensors whose shapes match their buffers cannot fail.
        safetensors::serialize(tensors.iter().map(|(n, r)| (*n, r)), Some(meta))
            .expect("safetensors serialization")
    }

    /// Write the dataset file (atomically: a partial file never replaces a good one).
    pub fn save(&self, path: &Path) -> Result<(), DatasetError> {
        let io = |source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = path.with_extension("safetensors.partial");
        std::fs::write(&tmp, self.to_bytes()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Dataset, DatasetError> {
        let max = psi_operator::limits::max_file_bytes();
        if let Ok(m) = std::fs::metadata(path)
            && m.len() > max
        {
            return Err(DatasetError::Format {
                path: path.to_path_buf(),
                reason: format!("{} bytes, more than PSI_MAX_FILE_BYTES ({max})", m.len()),
            });
        }
        let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Dataset::parse(&bytes).map_err(|reason| DatasetError::Format {
            path: path.to_path_buf(),
            reason,
        })
    }

    /// A dataset from the bytes of a dataset file (or a `Samples` message body).
    pub fn from_bytes(bytes: &[u8]) -> Result<Dataset, DatasetError> {
        Dataset::parse(bytes).map_err(DatasetError::Malformed)
    }

    fn parse(bytes: &[u8]) -> Result<Dataset, String> {
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| e.to_string())?;
        let info = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("psi.dataset"))
            .ok_or("no `psi.dataset` metadata")?;
        let info: DatasetInfo =
            serde_json::from_str(info).map_err(|e| format!("`psi.dataset` metadata: {e}"))?;
        if info.version != 1 {
            return Err(format!(
                "dataset version {} (this psi reads 1)",
                info.version
            ));
        }
        let st = SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
        let n = info.episodes.len();
        if info.tasks.len() != n || info.sources.len() != n {
            return Err("metadata lists differ in length".into());
        }
        let (w, h, k) = (info.width, info.height, info.anchors);
        let get = |name: &str, dtype: Dtype, shape: Vec<usize>| -> Result<Vec<u8>, String> {
            let t = st
                .tensor(name)
                .map_err(|e| format!("tensor `{name}`: {e}"))?;
            if t.dtype() != dtype || t.shape() != shape.as_slice() {
                return Err(format!(
                    "tensor `{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                    t.dtype(),
                    t.shape()
                ));
            }
            Ok(t.data().to_vec())
        };
        let floats = |b: Vec<u8>| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let image = get("image", Dtype::U8, vec![n, h, w, 3])?;
        let mask = get("mask", Dtype::U8, vec![n, h, w])?;
        let goal = floats(get("goal", Dtype::F32, vec![n, 2])?);
        let traj = floats(get("trajectory", Dtype::F32, vec![n, WAYPOINTS, 6])?);
        let grasp = floats(get("grasp", Dtype::F32, vec![n, k])?);
        let kept = get("kept", Dtype::U8, vec![n])?;
        let mut ds = Dataset::new(w, h, k, info.robot.clone());
        for i in 0..n {
            let t = &traj[i * WAYPOINTS * 6..(i + 1) * WAYPOINTS * 6];
            ds.push(TrainingSample {
                episode: info.episodes[i].clone(),
                task: info.tasks[i].clone(),
                source: info.sources[i].clone(),
                image: image[i * w * h * 3..(i + 1) * w * h * 3].to_vec(),
                mask: mask[i * w * h..(i + 1) * w * h].to_vec(),
                goal: [goal[2 * i], goal[2 * i + 1]],
                trajectory: std::array::from_fn(|j| std::array::from_fn(|c| t[j * 6 + c])),
                grasp: grasp[i * k..(i + 1) * k].to_vec(),
                kept: kept[i] != 0,
            })
            .map_err(|e| e.to_string())?;
        }
        Ok(ds)
    }

    /// A 64-bit FNV-1a digest of the file's bytes, as hex: the data version a checkpoint
    /// records.
    pub fn digest(&self) -> String {
        let mut h: u64 = 0xcbf29ce484222325;
        for b in self.to_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
        format!("{h:016x}")
    }

    /// Samples per task, for reports.
    pub fn tasks(&self) -> BTreeMap<String, usize> {
        let mut m = BTreeMap::new();
        for s in &self.samples {
            *m.entry(s.task.clone().unwrap_or_else(|| "-".into()))
                .or_insert(0) += 1;
        }
        m
    }
}

/// A demonstration's per-frame object poses (robot base frame) → the 16 waypoints (see the
/// module doc for the convention). Rotation is interpolated by slerp, translation linearly.
pub fn waypoints(poses: &[Pose]) -> Option<[[f32; 6]; WAYPOINTS]> {
    let isos: Vec<Isometry3<f64>> = poses.iter().map(Pose::to_isometry).collect();
    let first = isos.first()?;
    let last = (isos.len() - 1) as f64;
    Some(std::array::from_fn(|i| {
        let s = (i + 1) as f64 / WAYPOINTS as f64 * last;
        let a = (s.floor() as usize).min(isos.len() - 1);
        let b = (a + 1).min(isos.len() - 1);
        let f = s - a as f64;
        let rot = isos[a].rotation.slerp(&isos[b].rotation, f);
        let p = isos[a]
            .translation
            .vector
            .lerp(&isos[b].translation.vector, f);
        let dr = (rot * first.rotation.inverse()).scaled_axis();
        let dp = p - first.translation.vector;
        [
            dr.x as f32,
            dr.y as f32,
            dr.z as f32,
            dp.x as f32,
            dp.y as f32,
            dp.z as f32,
        ]
    }))
}

/// Waypoints back to base-frame object poses, given the object's pose at frame 0 (`start`,
/// whose translation is u): pose_i = (ΔR_i R_0, u + Δp_i).
pub fn poses_from_waypoints(waypoints: &[[f32; 6]; WAYPOINTS], start: &Pose) -> Vec<Pose> {
    psi_msgs::policy::poses_from_waypoints(waypoints, &start.to_isometry())
        .iter()
        .map(Pose::from_isometry)
        .collect()
}

/// Resize an RGB image (bilinear) and a mask (nearest; any non-zero pixel is object) to
/// `width × height`.
pub fn resize_observation(
    rgb: &[u8],
    mask: &[u8],
    src_w: u32,
    src_h: u32,
    width: usize,
    height: usize,
) -> Option<(Vec<u8>, Vec<u8>)> {
    use image::imageops::{FilterType, resize};
    let rgb = image::RgbImage::from_raw(src_w, src_h, rgb.to_vec())?;
    let mask = image::GrayImage::from_raw(
        src_w,
        src_h,
        mask.iter().map(|&m| (m != 0) as u8 * 255).collect(),
    )?;
    let rgb = resize(&rgb, width as u32, height as u32, FilterType::Triangle).into_raw();
    // Area-weighted, then thresholded at half: a thin object does not vanish as it would
    // under nearest-neighbour sampling at a large downscale.
    let mask = resize(&mask, width as u32, height as u32, FilterType::Triangle)
        .into_raw()
        .into_iter()
        .map(|m| (m >= 64) as u8)
        .collect();
    Some((rgb, mask))
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;

    fn pose(angle_z: f64, t: [f64; 3]) -> Pose {
        Pose::from_isometry(&Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_euler_angles(0.3, 0.0, angle_z),
        ))
    }

    #[test]
    fn waypoints_are_relative_to_frame_zero_and_invert() {
        // A turn about z and a straight move, sampled at 31 frames.
        let poses: Vec<Pose> = (0..31)
            .map(|f| pose(f as f64 * 0.05, [0.4 + f as f64 * 0.01, 0.1, 0.05]))
            .collect();
        let w = waypoints(&poses).unwrap();
        // The last waypoint is the last frame: 1.5 rad about the base z axis, 0.3 m along x.
        assert!(
            (w[15][2] - 1.5).abs() < 1e-5 && w[15][0].abs() < 1e-5,
            "{:?}",
            w[15]
        );
        assert!((w[15][3] - 0.3).abs() < 1e-6);
        // Waypoint 7 is at 8/16 of 30 frames = frame 15.
        assert!((w[7][3] - 0.15).abs() < 1e-6);
        let back = poses_from_waypoints(&w, &poses[0]);
        let last = &poses[30];
        for k in 0..9 {
            assert!((back[15].rotation[k] - last.rotation[k]).abs() < 1e-5);
        }
        for k in 0..3 {
            assert!((back[15].translation[k] - last.translation[k]).abs() < 1e-6);
        }
    }

    fn sample(i: usize) -> TrainingSample {
        TrainingSample {
            episode: format!("e{i}"),
            task: Some("pour".into()),
            source: "ground-truth".into(),
            image: (0..4 * 3 * 3).map(|v| (v * 7 + i) as u8).collect(),
            mask: (0..4 * 3).map(|v| (v % 2) as u8).collect(),
            goal: [0.25, 0.5 + i as f32 * 0.1],
            trajectory: std::array::from_fn(|j| {
                std::array::from_fn(|c| (j * 6 + c + i) as f32 * 0.01)
            }),
            grasp: vec![1.0, 0.0, 1.0],
            kept: i.is_multiple_of(2),
        }
    }

    #[test]
    fn the_file_round_trips_and_bad_files_are_named() {
        let mut ds = Dataset::new(4, 3, 3, Some("xarm7".into()));
        for i in 0..3 {
            ds.push(sample(i)).unwrap();
        }
        let back = Dataset::from_bytes(&ds.to_bytes()).unwrap();
        assert_eq!(back, ds);
        assert_eq!(back.digest(), ds.digest());
        assert_eq!(ds.kept().samples.len(), 2);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.safetensors");
        std::fs::write(&p, b"not a dataset").unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("d.safetensors") && e.contains("not a PSI dataset"),
            "{e}"
        );
        let mut wrong = sample(0);
        wrong.grasp.pop();
        assert!(
            ds.push(wrong)
                .unwrap_err()
                .to_string()
                .contains("2 grasp labels for K = 3")
        );
    }

    #[test]
    fn a_thin_mask_survives_resizing() {
        // A 2-pixel-wide vertical bar in a 64×48 mask, resized by 4.
        let (w, h) = (64u32, 48u32);
        let rgb = vec![100u8; (w * h * 3) as usize];
        let mask: Vec<u8> = (0..w * h).map(|i| ((i % w) / 2 == 15) as u8).collect();
        let (_, m) = resize_observation(&rgb, &mask, w, h, 16, 12).unwrap();
        assert!(m.iter().filter(|&&v| v == 1).count() >= 12, "{m:?}");
    }
}
