//! `psi perceive eval`: the trackers' accuracy on synthetic episodes, against their ground
//! truth (capture renders the episodes; perceive tracks them).

use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use psi_capture::scene::Task;
use psi_capture::{EpisodeOptions, RgbdFrame, SyntheticEpisode};
use psi_msgs::FrameStatus;

use psi_geometry::Pinhole;
use psi_perceive::accuracy::{self, TrajectoryError};
use psi_perceive::track::{self, FrameData, Track, TrackSettings};
pub use psi_perceive::{MaskSource, Method, mask_centroid};

/// One episode's tracking, measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpisodeAccuracy {
    pub task: String,
    pub name: String,
    pub hard_case: Option<String>,
    pub method: String,
    pub masks: String,
    pub frames: usize,
    pub skipped: usize,
    pub rejected: usize,
    pub median_center_mm: f64,
    pub median_rotation_deg: f64,
    pub ate_mm: f64,
    pub rpe_translation_mm: f64,
    pub rpe_rotation_deg: f64,
    pub max_center_mm: f64,
    pub gross: bool,
    /// Seconds spent tracking (rendering excluded), and where they went.
    pub track_s: f64,
    pub preprocess_s: f64,
    pub register_s: f64,
    pub loop_edges_s: f64,
    pub pose_graph_s: f64,
    /// Median object points per frame.
    pub points: f64,
    pub loop_edges: usize,
    pub pruned_edges: usize,
}

/// Render a synthetic episode in memory.
pub fn render_episode(
    task: Task,
    seed: u64,
    options: &EpisodeOptions,
) -> (SyntheticEpisode, Vec<RgbdFrame>) {
    let mut ep = SyntheticEpisode::new(task, seed, options);
    let frames = ep.render_all();
    (ep, frames)
}

/// The symmetry axis of the synthetic objects that have one (object frame).
pub fn symmetry_axis(object: &str) -> Option<Vector3<f64>> {
    matches!(object, "bottle" | "can" | "marker").then(Vector3::z)
}

/// Track a rendered episode with `method` and measure it against its ground truth.
pub fn measure(
    ep: &SyntheticEpisode,
    frames: &[RgbdFrame],
    method: Method,
    masks: MaskSource,
    settings: &TrackSettings,
) -> Result<(Track, EpisodeAccuracy), String> {
    let k = ep.intrinsics();
    let camera = Pinhole {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let first_mask: Option<Vec<u8>> = match masks {
        MaskSource::Given | MaskSource::First => None,
        MaskSource::Prompt => {
            let given = frames[0]
                .mask
                .as_deref()
                .ok_or("frame 0 has no mask to place the prompt")?;
            let pixel = mask_centroid(given, k.width).ok_or("frame 0's mask is empty")?;
            Some(
                psi_perceive::mask::from_prompt(&frames[0].depth_mm, &camera, pixel, ep.seed)
                    .map_err(|e| e.to_string())?,
            )
        }
    };
    let data: Vec<FrameData> = frames
        .iter()
        .enumerate()
        .map(|(f, fr)| FrameData {
            depth_mm: &fr.depth_mm,
            mask: match (masks, f) {
                (MaskSource::Given, _) | (MaskSource::First, 0) => fr.mask.as_deref(),
                (MaskSource::Prompt, 0) => first_mask.as_deref(),
                _ => None,
            },
        })
        .collect();
    let started = Instant::now();
    let tr = match method {
        Method::Icp => track::track(&data, &camera, settings).map_err(|e| e.to_string())?,
        Method::Model => {
            let parts: Vec<_> = ep
                .scene
                .object
                .parts
                .iter()
                .map(|(m, p, _)| (m.clone(), *p))
                .collect();
            let model = psi_perceive::model::ObjectModel::from_parts(
                &parts,
                psi_perceive::model::ObjectModel::DEFAULT_POINTS,
            )
            .map_err(|e| e.to_string())?;
            psi_perceive::model::track(&data, &camera, &model, settings)
                .map_err(|e| e.to_string())?
        }
    };
    let track_s = started.elapsed().as_secs_f64();
    let gt: Vec<Isometry3<f64>> = ep
        .ground_truth(0)
        .object_to_camera
        .iter()
        .map(|p| {
            p.as_ref()
                .map(psi_perceive::output::iso)
                .unwrap_or_else(Isometry3::identity)
        })
        .collect();
    let err: TrajectoryError = accuracy::compare(
        &tr.motions,
        &gt,
        &tr.center,
        symmetry_axis(&ep.scene.object.name),
    );
    let acc = EpisodeAccuracy {
        task: ep.task.name().into(),
        name: ep.name(),
        hard_case: ep.hard.map(|h| h.name().to_string()),
        method: method.name().into(),
        masks: masks.name().into(),
        frames: tr.frames.len(),
        skipped: tr
            .frames
            .iter()
            .filter(|f| f.status == FrameStatus::Skipped)
            .count(),
        rejected: tr
            .frames
            .iter()
            .filter(|f| f.status == FrameStatus::RejectedJump)
            .count(),
        median_center_mm: accuracy::median(&err.center_m) * 1e3,
        median_rotation_deg: accuracy::median(&err.rotation_deg),
        ate_mm: err.ate_m * 1e3,
        rpe_translation_mm: err.rpe_translation_m * 1e3,
        rpe_rotation_deg: err.rpe_rotation_deg,
        max_center_mm: err.center_m.iter().cloned().fold(0.0, f64::max) * 1e3,
        gross: err.gross,
        track_s,
        preprocess_s: tr.timings.preprocess_s,
        register_s: tr.timings.register_s,
        loop_edges_s: tr.timings.loop_edges_s,
        pose_graph_s: tr.timings.pose_graph_s,
        points: accuracy::median(
            &tr.frames
                .iter()
                .map(|f| f.points as f64)
                .collect::<Vec<_>>(),
        ),
        loop_edges: tr.loop_edges,
        pruned_edges: tr.pruned_edges,
    };
    Ok((tr, acc))
}
