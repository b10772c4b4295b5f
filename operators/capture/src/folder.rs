//! Episode folders on disk, BOP-style (DESIGN §4), written and read:
//!
//! ```text
//! <episode>/rgb/000000.png          color, 8-bit RGB (or .jpg)
//!          /depth/000000.png        depth, 16-bit; millimetres = stored value × depth_scale
//!          /mask_visib/000000_000000.png   the object's visible mask (<frame>_<instance>)
//!          /scene_camera.json       per frame: cam_K (row-major 3×3), depth_scale,
//!                                   cam_R_w2c, cam_t_w2c (mm; world = the robot base)
//!          /scene_gt.json           per frame: [{obj_id, cam_R_m2c, cam_t_m2c (mm)}] (optional)
//!          /psi.json                task, object, fps, goal point, camera-to-base (optional)
//! ```
//!
//! BOP's semantics hold, so public BOP datasets and real recordings load the same way. A folder
//! with only the BOP files (no `psi.json`) is a valid episode: the task is then unknown, the
//! frame rate 30 fps, and the camera-to-base transform comes from `cam_R_w2c`/`cam_t_w2c`
//! when present. Masks are optional per frame (perception needs the first frame's, or a
//! prompt). [`EpisodeFolder::open`] validates the whole folder up front and names the file and
//! the field at fault; frames are decoded lazily with [`EpisodeFolder::read_frame`].
//!
//! Pixel centres are at integers, as in BOP and OpenCV (`psi.json`: `"pixel_centres":
//! "integer"`); psi folders written before that field existed put them at integer + ½ and are
//! read ½ px lower, so they keep their geometry.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use psi_msgs::{CameraModel, EpisodeInfo, GroundTruth, Pose};
use serde::Deserialize;
use serde_json::json;

use crate::scene::Task;
use crate::synth::RgbdFrame;

/// What can go wrong with an episode folder; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error("cannot write `{path}`: {reason}")]
    Write { path: PathBuf, reason: String },
    #[error("`{path}` is missing{why}")]
    Missing { path: PathBuf, why: String },
    #[error("{path}:{line}:{column}: {reason}")]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        reason: String,
    },
    #[error("`{path}`: field `{field}`: {reason}")]
    Field {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("`{path}`: {reason}")]
    Image { path: PathBuf, reason: String },
}

fn write_png(
    path: &Path,
    data: &[u8],
    w: u32,
    h: u32,
    color: ExtendedColorType,
) -> Result<(), FolderError> {
    let fail = |e: String| FolderError::Write {
        path: path.to_path_buf(),
        reason: e,
    };
    let f = File::create(path).map_err(|e| fail(e.to_string()))?;
    // Fast compression: episode writing is bounded by PNG encoding, not by rendering.
    PngEncoder::new_with_quality(BufWriter::new(f), CompressionType::Fast, FilterType::Sub)
        .write_image(data, w, h, color)
        .map_err(|e| fail(e.to_string()))
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), FolderError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default();
    std::fs::write(path, text).map_err(|e| FolderError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

fn frame_name(id: u32) -> String {
    format!("{id:06}")
}

/// Writes one episode folder, frame by frame.
pub struct EpisodeWriter {
    dir: PathBuf,
    info: EpisodeInfo,
    cameras: serde_json::Map<String, serde_json::Value>,
    written: u32,
}

impl EpisodeWriter {
    /// Create `dir` (and its sub-folders) for the episode `info` describes.
    pub fn create(dir: &Path, info: &EpisodeInfo) -> Result<EpisodeWriter, FolderError> {
        for sub in ["rgb", "depth", "mask_visib"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| FolderError::Write {
                path: d.clone(),
                reason: e.to_string(),
            })?;
        }
        Ok(EpisodeWriter {
            dir: dir.to_path_buf(),
            info: info.clone(),
            cameras: serde_json::Map::new(),
            written: 0,
        })
    }

    /// Write the next frame.
    pub fn write_frame(&mut self, frame: &RgbdFrame) -> Result<(), FolderError> {
        let id = self.written;
        let name = frame_name(id);
        let (w, h) = (frame.width, frame.height);
        write_png(
            &self.dir.join("rgb").join(format!("{name}.png")),
            &frame.color,
            w,
            h,
            ExtendedColorType::Rgb8,
        )?;
        // image takes 16-bit samples in native byte order (PNG itself stores big-endian).
        let ne: Vec<u8> = frame
            .depth_mm
            .iter()
            .flat_map(|d| d.to_ne_bytes())
            .collect();
        write_png(
            &self.dir.join("depth").join(format!("{name}.png")),
            &ne,
            w,
            h,
            ExtendedColorType::L16,
        )?;
        if let Some(mask) = &frame.mask {
            write_png(
                &self
                    .dir
                    .join("mask_visib")
                    .join(format!("{name}_000000.png")),
                mask,
                w,
                h,
                ExtendedColorType::L8,
            )?;
        }
        let c = self.info.camera;
        let mut entry =
            json!({"cam_K": [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0], "depth_scale": 1.0});
        if let Some(c2b) = &self.info.camera_to_base {
            let w2c = invert_rigid(c2b);
            entry["cam_R_w2c"] = json!(w2c.rotation);
            entry["cam_t_w2c"] = json!(w2c.translation.map(|v| v * 1000.0));
        }
        self.cameras.insert(id.to_string(), entry);
        self.written += 1;
        Ok(())
    }

    /// Write the metadata files (`scene_camera.json`, `scene_gt.json` with `truth`, `psi.json`).
    pub fn finish(
        self,
        truth: Option<&GroundTruth>,
        seed: Option<u64>,
    ) -> Result<PathBuf, FolderError> {
        write_json(
            &self.dir.join("scene_camera.json"),
            &serde_json::Value::Object(self.cameras),
        )?;
        if let Some(gt) = truth {
            let mut frames = serde_json::Map::new();
            for (f, pose) in gt.object_to_camera.iter().enumerate() {
                let list = match pose {
                    Some(p) => {
                        json!([{"obj_id": 1, "cam_R_m2c": p.rotation, "cam_t_m2c": p.translation.map(|v| v * 1000.0)}])
                    }
                    None => json!([]),
                };
                frames.insert(f.to_string(), list);
            }
            write_json(
                &self.dir.join("scene_gt.json"),
                &serde_json::Value::Object(frames),
            )?;
        }
        let i = &self.info;
        let mut meta = json!({
            "task": i.task,
            "object": i.object,
            "fps": i.fps,
            "frames": self.written,
            "goal_point_px": i.goal_point_px,
            "camera_to_base": i.camera_to_base,
            "generator": concat!("psi-capture ", env!("CARGO_PKG_VERSION")),
            "pixel_centres": "integer",
        });
        let obstacles = truth
            .filter(|t| !t.obstacles.is_empty())
            .map(|t| json!(t.obstacles));
        for (key, value) in [
            ("mesh", i.mesh.as_ref().map(|m| json!(m))),
            ("hard_case", i.hard_case.as_ref().map(|h| json!(h))),
            ("variant", i.variant.as_ref().map(|v| json!(v))),
            ("seed", seed.map(|s| json!(s))),
            ("obstacles", obstacles),
        ] {
            if let Some(v) = value {
                meta[key] = v;
            }
        }
        write_json(&self.dir.join("psi.json"), &meta)?;
        Ok(self.dir)
    }
}

/// The inverse of a rigid 4×4 transform, as (row-major rotation, translation).
fn invert_rigid(m: &[[f64; 4]; 4]) -> Pose {
    let rotation: [f64; 9] = std::array::from_fn(|k| m[k % 3][k / 3]);
    let t = [m[0][3], m[1][3], m[2][3]];
    let translation =
        std::array::from_fn(|i| -(0..3).map(|j| rotation[i * 3 + j] * t[j]).sum::<f64>());
    Pose {
        rotation,
        translation,
    }
}

#[derive(Deserialize)]
#[allow(non_snake_case)] // BOP's field names
struct CameraEntry {
    #[serde(rename = "cam_K")]
    cam_k: Vec<f64>,
    #[serde(default = "one")]
    depth_scale: f64,
    cam_R_w2c: Option<Vec<f64>>,
    cam_t_w2c: Option<Vec<f64>>,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[allow(non_snake_case)] // BOP's field names
struct GtEntry {
    cam_R_m2c: Vec<f64>,
    cam_t_m2c: Vec<f64>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct PsiJson {
    task: Option<String>,
    object: Option<String>,
    mesh: Option<String>,
    fps: Option<f64>,
    goal_point_px: Option<Vec<f64>>,
    camera_to_base: Option<Vec<Vec<f64>>>,
    hard_case: Option<String>,
    variant: Option<String>,
    frames: Option<u64>,
    /// The scene's other objects as boxes in the robot base frame (ground truth).
    obstacles: Option<Vec<psi_msgs::SceneObstacle>>,
    /// Which entry of `scene_gt.json`'s per-frame lists, and which `mask_visib` instance, is
    /// the manipulated object (default 0).
    object_instance: Option<u32>,
    /// `integer` (BOP's and OpenCV's convention). psi folders written before 2026-12-23
    /// have a `generator` and no such field: their cam_K and goal point put pixel centres at
    /// integer + ½, and are read ½ px lower.
    pixel_centres: Option<String>,
    generator: Option<String>,
}

/// An episode folder, validated; frames are read on demand.
#[derive(Clone, Debug)]
pub struct EpisodeFolder {
    pub dir: PathBuf,
    /// Frame ids as the folder numbers them, in order.
    pub ids: Vec<u32>,
    /// The episode's metadata (`episode` 0, `first_stamp_ns` 0 until a source places it).
    pub info: EpisodeInfo,
    pub ground_truth: Option<GroundTruth>,
    depth_scale: Vec<f64>,
    rgb: Vec<PathBuf>,
    instance: u32,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, FolderError> {
    let text = std::fs::read_to_string(path).map_err(|e| FolderError::Missing {
        path: path.to_path_buf(),
        why: format!(" or unreadable ({e})"),
    })?;
    serde_json::from_str(&text).map_err(|e| FolderError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        reason: e.to_string(),
    })
}

fn numbers(path: &Path, field: String, v: &[f64], n: usize) -> Result<(), FolderError> {
    if v.len() != n {
        return Err(FolderError::Field {
            path: path.to_path_buf(),
            field,
            reason: format!("expected {n} numbers, found {}", v.len()),
        });
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(FolderError::Field {
            path: path.to_path_buf(),
            field,
            reason: "numbers must be finite".into(),
        });
    }
    Ok(())
}

/// Checks that a row-major 3×3 matrix is a rotation (orthonormal, determinant +1).
fn check_rotation(path: &Path, field: String, r: &[f64]) -> Result<(), FolderError> {
    let m = nalgebra::Matrix3::from_row_slice(r);
    let err = (m * m.transpose() - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if err > 1e-3 || m.determinant() < 0.0 {
        return Err(FolderError::Field {
            path: path.to_path_buf(),
            field,
            reason: format!(
                "not a rotation matrix (‖RRᵀ − I‖ = {err:.2e}, det = {:.3})",
                m.determinant()
            ),
        });
    }
    Ok(())
}

impl EpisodeFolder {
    /// Open and validate the episode folder `dir`.
    pub fn open(dir: &Path) -> Result<EpisodeFolder, FolderError> {
        if !dir.is_dir() {
            return Err(FolderError::Missing {
                path: dir.to_path_buf(),
                why: " (not an episode folder)".into(),
            });
        }
        let cam_path = dir.join("scene_camera.json");
        let cameras: BTreeMap<String, CameraEntry> = read_json(&cam_path)?;
        let mut frames: Vec<(u32, CameraEntry)> = Vec::with_capacity(cameras.len());
        for (key, entry) in cameras {
            let id = key.parse::<u32>().map_err(|_| FolderError::Field {
                path: cam_path.clone(),
                field: key.clone(),
                reason: "frame ids must be non-negative integers".into(),
            })?;
            numbers(&cam_path, format!("{key}.cam_K"), &entry.cam_k, 9)?;
            if !(entry.depth_scale > 0.0 && entry.depth_scale.is_finite()) {
                return Err(FolderError::Field {
                    path: cam_path.clone(),
                    field: format!("{key}.depth_scale"),
                    reason: format!("must be a positive number, not {}", entry.depth_scale),
                });
            }
            if let Some(r) = &entry.cam_R_w2c {
                numbers(&cam_path, format!("{key}.cam_R_w2c"), r, 9)?;
                check_rotation(&cam_path, format!("{key}.cam_R_w2c"), r)?;
            }
            if let Some(t) = &entry.cam_t_w2c {
                numbers(&cam_path, format!("{key}.cam_t_w2c"), t, 3)?;
            }
            frames.push((id, entry));
        }
        frames.sort_by_key(|(id, _)| *id);
        let Some((_, first)) = frames.first() else {
            return Err(FolderError::Field {
                path: cam_path,
                field: "(top level)".into(),
                reason: "no frames".into(),
            });
        };
        let k = &first.cam_k;
        let psi_path = dir.join("psi.json");
        let psi: PsiJson = if psi_path.exists() {
            read_json(&psi_path)?
        } else {
            PsiJson::default()
        };
        let field = |f: &str, reason: String| FolderError::Field {
            path: psi_path.clone(),
            field: f.into(),
            reason,
        };
        if let Some(t) = &psi.task {
            t.parse::<Task>()
                .map_err(|e| field("task", e.to_string()))?;
        }
        let fps = psi.fps.unwrap_or(30.0);
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(field(
                "fps",
                format!("must be a positive number, not {fps}"),
            ));
        }
        // Older psi folders' pixel centres are at integer + ½ (`PsiJson::pixel_centres`).
        let legacy = match psi.pixel_centres.as_deref() {
            Some("integer") => 0.0,
            None if psi
                .generator
                .as_deref()
                .is_some_and(|g| g.starts_with("psi")) =>
            {
                0.5
            }
            None => 0.0,
            Some(other) => {
                return Err(field(
                    "pixel_centres",
                    format!("`{other}` is not a pixel convention psi knows (`integer`)"),
                ));
            }
        };
        let goal = match &psi.goal_point_px {
            Some(g) if g.len() == 2 && g.iter().all(|v| v.is_finite()) => {
                Some([g[0] - legacy, g[1] - legacy])
            }
            Some(g) => {
                return Err(field(
                    "goal_point_px",
                    format!("expected 2 finite numbers (u, v), found {}", g.len()),
                ));
            }
            None => None,
        };
        let camera_to_base = match &psi.camera_to_base {
            Some(rows) => {
                if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
                    return Err(field(
                        "camera_to_base",
                        "expected a 4×4 matrix (4 rows of 4 numbers)".into(),
                    ));
                }
                let m: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| rows[i][j]));
                let r: Vec<f64> = (0..9).map(|k| m[k / 3][k % 3]).collect();
                check_rotation(&psi_path, "camera_to_base".into(), &r)?;
                if m[3] != [0.0, 0.0, 0.0, 1.0] {
                    return Err(field(
                        "camera_to_base",
                        format!("last row must be [0, 0, 0, 1], not {:?}", m[3]),
                    ));
                }
                Some(m)
            }
            // A bare BOP folder: the camera pose in the world, if it gives one.
            None => match (&first.cam_R_w2c, &first.cam_t_w2c) {
                (Some(r), Some(t)) => {
                    let w2c: [[f64; 4]; 4] = std::array::from_fn(|i| {
                        if i < 3 {
                            [r[i * 3], r[i * 3 + 1], r[i * 3 + 2], t[i] / 1000.0]
                        } else {
                            [0.0, 0.0, 0.0, 1.0]
                        }
                    });
                    let inv = invert_rigid(&w2c);
                    Some(std::array::from_fn(|i| {
                        if i < 3 {
                            [
                                inv.rotation[i * 3],
                                inv.rotation[i * 3 + 1],
                                inv.rotation[i * 3 + 2],
                                inv.translation[i],
                            ]
                        } else {
                            [0.0, 0.0, 0.0, 1.0]
                        }
                    }))
                }
                _ => None,
            },
        };
        if let Some(h) = &psi.hard_case
            && h != "fast-motion"
            && h != "occlusion"
        {
            return Err(field(
                "hard_case",
                format!("unknown hard case `{h}` (fast-motion, occlusion)"),
            ));
        }
        if let Some(n) = psi.frames
            && n != frames.len() as u64
        {
            return Err(field(
                "frames",
                format!(
                    "says {n} frames, but scene_camera.json lists {}",
                    frames.len()
                ),
            ));
        }
        let instance = psi.object_instance.unwrap_or(0);
        // Every frame's color and depth must be there; masks may not be.
        let (mut rgb, mut mask_frames) = (Vec::new(), Vec::new());
        for (n, (id, _)) in frames.iter().enumerate() {
            let name = frame_name(*id);
            let png = dir.join("rgb").join(format!("{name}.png"));
            let jpg = dir.join("rgb").join(format!("{name}.jpg"));
            rgb.push(if png.exists() {
                png
            } else if jpg.exists() {
                jpg
            } else {
                return Err(FolderError::Missing {
                    path: png,
                    why: format!(" (frame {id} is listed in scene_camera.json)"),
                });
            });
            let depth = dir.join("depth").join(format!("{name}.png"));
            if !depth.exists() {
                return Err(FolderError::Missing {
                    path: depth,
                    why: format!(" (frame {id} is listed in scene_camera.json)"),
                });
            }
            if dir
                .join("mask_visib")
                .join(format!("{name}_{instance:06}.png"))
                .exists()
            {
                mask_frames.push(n as u32);
            }
        }
        let (width, height) = image::image_dimensions(&rgb[0]).map_err(|e| FolderError::Image {
            path: rgb[0].clone(),
            reason: e.to_string(),
        })?;
        let gt_path = dir.join("scene_gt.json");
        let ground_truth = if gt_path.exists() {
            let gt: BTreeMap<String, Vec<GtEntry>> = read_json(&gt_path)?;
            let mut poses = Vec::with_capacity(frames.len());
            for (id, _) in &frames {
                let key = id.to_string();
                let pose = match gt.get(&key).and_then(|list| list.get(instance as usize)) {
                    Some(e) => {
                        numbers(
                            &gt_path,
                            format!("{key}[{instance}].cam_R_m2c"),
                            &e.cam_R_m2c,
                            9,
                        )?;
                        check_rotation(
                            &gt_path,
                            format!("{key}[{instance}].cam_R_m2c"),
                            &e.cam_R_m2c,
                        )?;
                        numbers(
                            &gt_path,
                            format!("{key}[{instance}].cam_t_m2c"),
                            &e.cam_t_m2c,
                            3,
                        )?;
                        Some(Pose {
                            rotation: std::array::from_fn(|k| e.cam_R_m2c[k]),
                            translation: std::array::from_fn(|k| e.cam_t_m2c[k] / 1000.0),
                        })
                    }
                    None => None,
                };
                poses.push(pose);
            }
            let name = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            Some(GroundTruth {
                episode: 0,
                name,
                object_to_camera: poses,
                obstacles: psi.obstacles.clone().unwrap_or_default(),
            })
        } else {
            None
        };
        let info = EpisodeInfo {
            episode: 0,
            name: dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            task: psi.task,
            object: psi.object,
            // A relative mesh path in psi.json names a file beside the episode, wherever psi
            // is started from.
            mesh: psi.mesh.map(|m| {
                let m = Path::new(&m);
                if m.is_absolute() {
                    m.to_path_buf()
                } else {
                    dir.join(m)
                }
                .display()
                .to_string()
            }),
            fps,
            frames: frames.len() as u32,
            first_stamp_ns: 0,
            camera: CameraModel {
                width,
                height,
                fx: k[0],
                fy: k[4],
                cx: k[2] - legacy,
                cy: k[5] - legacy,
            },
            goal_point_px: goal,
            camera_to_base,
            mask_frames,
            hard_case: psi.hard_case,
            variant: psi.variant,
        };
        Ok(EpisodeFolder {
            dir: dir.to_path_buf(),
            ids: frames.iter().map(|(id, _)| *id).collect(),
            depth_scale: frames.iter().map(|(_, c)| c.depth_scale).collect(),
            info,
            ground_truth,
            rgb,
            instance,
        })
    }

    /// The episode folders under `path`: `path` itself if it is one (has `scene_camera.json`),
    /// else its sub-folders that are, in name order.
    pub fn discover(path: &Path) -> Result<Vec<PathBuf>, FolderError> {
        if path.join("scene_camera.json").exists() {
            return Ok(vec![path.to_path_buf()]);
        }
        let entries = std::fs::read_dir(path).map_err(|e| FolderError::Missing {
            path: path.to_path_buf(),
            why: format!(" or unreadable ({e})"),
        })?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.join("scene_camera.json").exists())
            .collect();
        dirs.sort();
        if dirs.is_empty() {
            return Err(FolderError::Missing {
                path: path.join("scene_camera.json"),
                why: " (neither this folder nor any sub-folder is an episode)".into(),
            });
        }
        Ok(dirs)
    }

    /// Decode frame `n` (0-based position, not the folder's id): color as RGB8, depth in mm,
    /// the object's mask if the folder has one.
    pub fn read_frame(&self, n: usize) -> Result<RgbdFrame, FolderError> {
        let (w, h) = (self.info.camera.width, self.info.camera.height);
        let name = frame_name(self.ids[n]);
        let open = |path: &Path| {
            image::open(path).map_err(|e| FolderError::Image {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })
        };
        let size = |path: &Path, img: &image::DynamicImage| {
            if (img.width(), img.height()) != (w, h) {
                return Err(FolderError::Image {
                    path: path.to_path_buf(),
                    reason: format!(
                        "{}×{} pixels, but the episode's frames are {w}×{h}",
                        img.width(),
                        img.height()
                    ),
                });
            }
            Ok(())
        };
        let rgb_path = &self.rgb[n];
        let rgb = open(rgb_path)?;
        size(rgb_path, &rgb)?;
        let depth_path = self.dir.join("depth").join(format!("{name}.png"));
        let depth = open(&depth_path)?;
        size(&depth_path, &depth)?;
        let image::DynamicImage::ImageLuma16(depth) = depth else {
            return Err(FolderError::Image {
                path: depth_path,
                reason: format!(
                    "depth must be a 16-bit grayscale PNG, found {:?}",
                    depth.color()
                ),
            });
        };
        let scale = self.depth_scale[n];
        let depth_mm: Vec<u16> = if scale == 1.0 {
            depth.into_raw()
        } else {
            depth
                .into_raw()
                .into_iter()
                .map(|d| (d as f64 * scale).round().min(65535.0) as u16)
                .collect()
        };
        let mask_path = self
            .dir
            .join("mask_visib")
            .join(format!("{name}_{:06}.png", self.instance));
        let mask = if self.info.mask_frames.contains(&(n as u32)) {
            let m = open(&mask_path)?;
            size(&mask_path, &m)?;
            Some(
                m.into_luma8()
                    .into_raw()
                    .into_iter()
                    .map(|v| if v > 0 { 255 } else { 0 })
                    .collect(),
            )
        } else {
            None
        };
        Ok(RgbdFrame {
            width: w,
            height: h,
            color: rgb.into_rgb8().into_raw(),
            depth_mm,
            mask,
        })
    }
}
