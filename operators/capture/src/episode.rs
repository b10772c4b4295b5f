//! Synthetic demonstrations written as BOP-style episode folders (DESIGN §4):
//!
//! ```text
//! <episode>/rgb/000000.png          color, 8-bit RGB
//!          /depth/000000.png        depth, 16-bit, millimetres × depth_scale (1.0)
//!          /mask_visib/000000_000000.png   the manipulated object's visible mask
//!          /scene_camera.json       per frame: cam_K (row-major), depth_scale, cam_R_w2c, cam_t_w2c (mm)
//!          /scene_gt.json           per frame: [{obj_id, cam_R_m2c, cam_t_m2c (mm)}]
//!          /psi.json                task, object, fps, goal point, camera-to-base transform
//! ```
//!
//! The world frame is the robot base, so `cam_R_w2c`/`cam_t_w2c` is the base-to-camera
//! transform; `psi.json` also gives its inverse, the camera-to-base transform, in metres.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use nalgebra::{Isometry3, Point3, Vector3};
use serde_json::json;

use crate::motion::{trajectory, FPS};
use crate::scene::{camera_pose, Scene, Task};
use crate::{DepthNoise, Frame, Intrinsics, Material, Mesh, Object, Renderer};

/// Episode generation failed (a file could not be written).
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("cannot write `{path}`: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// What to render.
#[derive(Clone, Debug)]
pub struct EpisodeOptions {
    pub width: u32,
    pub height: u32,
    pub noise: DepthNoise,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        EpisodeOptions { width: 640, height: 480, noise: DepthNoise::default() }
    }
}

/// What was written.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpisodeSummary {
    pub dir: PathBuf,
    pub task: Task,
    pub seed: u64,
    pub frames: usize,
    /// The goal point: the object's final centre projected into the image (pixels).
    pub goal_px: [f32; 2],
}

const OBJECT_LABEL: u16 = 2;

fn write_png(path: &Path, data: &[u8], w: u32, h: u32, color: ExtendedColorType) -> Result<(), CaptureError> {
    let fail = |e: String| CaptureError::Write { path: path.to_path_buf(), reason: e };
    let f = File::create(path).map_err(|e| fail(e.to_string()))?;
    // Fast compression: episode writing is bounded by PNG encoding, not by rendering.
    PngEncoder::new_with_quality(BufWriter::new(f), CompressionType::Fast, FilterType::Sub).write_image(data, w, h, color).map_err(|e| fail(e.to_string()))
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), CaptureError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default();
    std::fs::write(path, text).map_err(|e| CaptureError::Write { path: path.to_path_buf(), reason: e.to_string() })
}

fn row_major(r: &nalgebra::Rotation3<f32>) -> Vec<f64> {
    let m = r.matrix();
    (0..3).flat_map(|i| (0..3).map(move |j| m[(i, j)] as f64)).collect()
}

/// The human hand and forearm holding the object (object frame), on the human's side.
fn hand_parts(height: f32) -> Vec<(Mesh, Isometry3<f32>, Material)> {
    let skin = Material::Solid([222, 170, 138]);
    let palm = Isometry3::translation(0.05, 0.0, 0.55 * height);
    let forearm = palm * Isometry3::from_parts(nalgebra::Translation3::new(0.02, 0.0, 0.0), nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.2));
    vec![(Mesh::cuboid(Vector3::new(0.02, 0.045, 0.05)), palm, skin), (Mesh::cylinder(0.032, 0.32, 24), forearm, skin)]
}

/// Render episode `seed` of `task` into `dir` (created).
pub fn generate(task: Task, seed: u64, options: &EpisodeOptions, dir: &Path) -> Result<EpisodeSummary, CaptureError> {
    let mkdir = |d: PathBuf| std::fs::create_dir_all(&d).map_err(|e| CaptureError::Write { path: d.clone(), reason: e.to_string() });
    for sub in ["rgb", "depth", "mask_visib"] {
        mkdir(dir.join(sub))?;
    }
    let scene = Scene::sample(task, seed);
    let poses = trajectory(&scene, seed);
    let k = Intrinsics::d455(options.width, options.height);
    let renderer = Renderer::new(k);
    let cam_to_base = camera_pose();
    let base_to_cam = cam_to_base.inverse();
    let hand = hand_parts(scene.object_height);
    let mut frame = Frame::new(k.width, k.height);
    let mut depth = Vec::new();
    let mut mask = vec![0u8; (k.width * k.height) as usize];
    let (mut cameras, mut gts) = (serde_json::Map::new(), serde_json::Map::new());
    let cam_k = vec![k.fx as f64, 0.0, k.cx as f64, 0.0, k.fy as f64, k.cy as f64, 0.0, 0.0, 1.0];
    // Every mesh part once, posed in its body; the body's pose, or `None` for the object and
    // the hand, which move.
    type Parts = [(Mesh, Isometry3<f32>, Material)];
    let mut bodies: Vec<(Option<Isometry3<f32>>, &Parts, u16)> = vec![
        (Some(scene.table.pose), &scene.table.parts, 1),
        (None, &scene.object.parts, OBJECT_LABEL),
        (None, &hand, 3),
        (Some(scene.target.pose), &scene.target.parts, 4),
    ];
    for (i, d) in scene.distractors.iter().enumerate() {
        bodies.push((Some(d.pose), &d.parts, 5 + i as u16));
    }
    let parts: Vec<(Option<Isometry3<f32>>, Object)> = bodies
        .iter()
        .flat_map(|(body, ps, label)| ps.iter().map(move |(mesh, pose, material)| (*body, Object { mesh, pose: *pose, material: *material, label: *label })))
        .collect();
    for (f, pose) in poses.iter().enumerate() {
        let view: Vec<Object> = parts.iter().map(|(body, o)| Object { pose: base_to_cam * body.unwrap_or(*pose) * o.pose, ..*o }).collect();
        renderer.render_into(&view, &mut frame);
        options.noise.apply(&frame.depth, k.width as usize, seed.wrapping_mul(100_003).wrapping_add(f as u64), &mut depth);
        for (m, l) in mask.iter_mut().zip(&frame.label) {
            *m = if *l == OBJECT_LABEL { 255 } else { 0 };
        }
        let name = format!("{f:06}");
        write_png(&dir.join("rgb").join(format!("{name}.png")), &frame.color, k.width, k.height, ExtendedColorType::Rgb8)?;
        // image takes 16-bit samples in native byte order (PNG itself stores big-endian).
        let be: Vec<u8> = depth.iter().flat_map(|d| d.to_ne_bytes()).collect();
        write_png(&dir.join("depth").join(format!("{name}.png")), &be, k.width, k.height, ExtendedColorType::L16)?;
        write_png(&dir.join("mask_visib").join(format!("{name}_000000.png")), &mask, k.width, k.height, ExtendedColorType::L8)?;
        let w2c = base_to_cam;
        cameras.insert(
            f.to_string(),
            json!({"cam_K": cam_k, "depth_scale": 1.0, "cam_R_w2c": row_major(&w2c.rotation.to_rotation_matrix()), "cam_t_w2c": (w2c.translation.vector * 1000.0).iter().map(|v| *v as f64).collect::<Vec<_>>()}),
        );
        let m2c = base_to_cam * pose;
        gts.insert(
            f.to_string(),
            json!([{"obj_id": 1, "cam_R_m2c": row_major(&m2c.rotation.to_rotation_matrix()), "cam_t_m2c": (m2c.translation.vector * 1000.0).iter().map(|v| *v as f64).collect::<Vec<_>>()}]),
        );
    }
    write_json(&dir.join("scene_camera.json"), &serde_json::Value::Object(cameras))?;
    write_json(&dir.join("scene_gt.json"), &serde_json::Value::Object(gts))?;
    // The goal point: the final object centre (mid-height on its axis), projected.
    let last = poses.last().copied().unwrap_or(scene.object.pose);
    let centre = base_to_cam * last * Point3::new(0.0, 0.0, scene.object_height / 2.0);
    let (gu, gv) = k.project(&centre);
    let c2b = cam_to_base.to_homogeneous();
    write_json(
        &dir.join("psi.json"),
        &json!({
            "task": task,
            "object": task.object(),
            "seed": seed,
            "fps": FPS,
            "frames": poses.len(),
            "goal_point_px": [gu, gv],
            "camera_to_base": (0..4).map(|i| (0..4).map(|j| c2b[(i, j)] as f64).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "generator": concat!("psi-capture ", env!("CARGO_PKG_VERSION")),
        }),
    )?;
    Ok(EpisodeSummary { dir: dir.to_path_buf(), task, seed, frames: poses.len(), goal_px: [gu, gv] })
}
