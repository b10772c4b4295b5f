//! The capture stage's sources, `capture.synthetic` and `capture.folder`.
//!
//! Both stream the same outputs, episode after episode:
//!
//! | output | type | per |
//! |---|---|---|
//! | `episode` | `psi.msgs.EpisodeInfo` (JSON) | episode, before its frames |
//! | `color` | `foxglove.RawImage`, `rgb8` | frame |
//! | `depth` | `foxglove.RawImage`, `16UC1`, millimetres | frame |
//! | `mask` | `foxglove.RawImage`, `mono8`, 255 on the object | frame that has one |
//! | `calibration` | `foxglove.CameraCalibration` | frame |
//! | `ground_truth` | `psi.msgs.GroundTruth` (JSON) | episode that has one, after its frames |
//!
//! Images are stamped with their frame's time in the episode (`EpisodeInfo::frame_stamp_ns`),
//! episodes back to back from `first_stamp_s`; [`crate::assemble::EpisodeAssembler`] groups
//! them again on the consumer's side. Frames are camera-frame images with `frame_id`
//! `camera`, so Foxglove shows them as they are.

use std::path::PathBuf;

use psi_msgs::sensor::{CameraCalibration, RawImage, schemas};
use psi_msgs::{EpisodeInfo, GroundTruth};
use psi_operator::{BoxError, BuildInfo, Context, Instance, OperatorDef, PortSpec, Shape, Source};
use serde::Deserialize;

use crate::DepthNoise;
use crate::folder::EpisodeFolder;
use crate::scene::Task;
use crate::synth::{EpisodeOptions, ObjectMesh, RgbdFrame, SyntheticEpisode};

/// The outputs every capture source has (the table above).
pub fn outputs() -> Vec<PortSpec> {
    vec![
        PortSpec::of::<EpisodeInfo>(
            "episode",
            "per episode, before its frames: task, camera, goal point, camera-to-base",
        ),
        PortSpec::of::<RawImage>("color", "rgb8 frames"),
        PortSpec::of::<RawImage>("depth", "16UC1 depth frames, millimetres (0 = no return)"),
        PortSpec::of::<RawImage>("mask", "mono8 masks of the manipulated object (255 on it)"),
        PortSpec::of::<CameraCalibration>("calibration", "the camera's intrinsics, per frame"),
        PortSpec::of::<GroundTruth>(
            "ground_truth",
            "per episode, after its frames: the object's pose per frame (evaluation only)",
        ),
    ]
}

fn image(info: &EpisodeInfo, f: u32, encoding: &str, bytes_per_px: u32, data: Vec<u8>) -> RawImage {
    RawImage::from(schemas::RawImage {
        timestamp: Some(psi_msgs::sensor::timestamp(info.frame_stamp_ns(f))),
        frame_id: "camera".into(),
        width: info.camera.width,
        height: info.camera.height,
        encoding: encoding.into(),
        step: info.camera.width * bytes_per_px,
        data: data.into(),
    })
}

/// The calibration message of `info`'s camera at frame `f` (no distortion).
pub fn calibration(info: &EpisodeInfo, f: u32) -> CameraCalibration {
    let c = info.camera;
    CameraCalibration::from(schemas::CameraCalibration {
        timestamp: Some(psi_msgs::sensor::timestamp(info.frame_stamp_ns(f))),
        frame_id: "camera".into(),
        width: c.width,
        height: c.height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    })
}

/// Send frame `f` of the episode on `color`, `depth`, `mask` and `calibration`.
pub fn send_frame(
    ctx: &mut Context,
    info: &EpisodeInfo,
    f: u32,
    frame: &RgbdFrame,
) -> Result<(), BoxError> {
    ctx.send("color", &image(info, f, "rgb8", 3, frame.color.clone()))?;
    let depth: Vec<u8> = frame
        .depth_mm
        .iter()
        .flat_map(|d| d.to_le_bytes())
        .collect();
    ctx.send("depth", &image(info, f, "16UC1", 2, depth))?;
    if let Some(mask) = &frame.mask {
        ctx.send("mask", &image(info, f, "mono8", 1, mask.clone()))?;
    }
    ctx.send("calibration", &calibration(info, f))?;
    Ok(())
}

/// `capture.synthetic`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    /// The tasks to demonstrate, in order.
    pub tasks: Vec<Task>,
    /// Episodes per task; episode `i` of a task has seed `seed + i` (as `psi demo generate`).
    pub episodes: u32,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    /// Fraction of episodes made hard (fast motion or heavy occlusion).
    pub hard_rate: f32,
    /// Pretraining clips (pick-and-place of many object shapes) instead of `tasks`.
    pub pretraining: bool,
    /// A mesh file (OBJ, STL, PLY) that replaces the task's object.
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub object_mesh: Option<PathBuf>,
    /// Multiplies the mesh's coordinates (0.001 for a file in millimetres).
    pub mesh_scale: f32,
    /// `held-out`: each task's held-out object (a square bottle, a cup, a spatula, a pen)
    /// in place of the one the policies train on (bottle, can, ladle, marker).
    pub objects: ObjectSet,
    /// Where the camera is, in the robot base frame (default: on the robot's side, eye
    /// (0.12, −0.38, 0.50) m looking at (0.50, 0.05, 0.04) m).
    pub camera: Option<CameraPlacement>,
    /// A label for episodes unlike the training ones (`objects`, `camera`): it ends each
    /// episode's name (`pour-000020-objects`) and is its `variant`, so the episodes can
    /// stream beside the training episodes of the same seeds.
    pub variant: Option<String>,
    pub noise: DepthNoise,
    /// The stamp of the first episode's first frame, seconds.
    pub first_stamp_s: f64,
    /// Episodes rendered at once, one per thread (0: one per core). They stream in order
    /// whatever the count, with the same pixels; each thread holds at most one finished
    /// episode waiting its turn (~280 MB at 640×480).
    pub threads: usize,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            tasks: vec![Task::PickPlace],
            episodes: 2,
            seed: 0,
            width: 640,
            height: 480,
            hard_rate: 0.08,
            pretraining: false,
            object_mesh: None,
            mesh_scale: 1.0,
            objects: ObjectSet::Training,
            camera: None,
            variant: None,
            noise: DepthNoise::default(),
            first_stamp_s: 0.0,
            threads: 0,
        }
    }
}

/// Which objects the task episodes show.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectSet {
    /// The paper's: bottle, can, ladle, marker.
    #[default]
    Training,
    /// Another shape and size per task, which no training episode shows.
    HeldOut,
}

/// A camera placement: its centre and the point it looks at, metres, robot base frame (the
/// image's x stays parallel to the table).
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraPlacement {
    pub eye: [f32; 3],
    pub target: [f32; 3],
}

impl CameraPlacement {
    /// Checked: finite, the eye above the table and apart from the target, not looking
    /// straight down (the image's x axis is taken from the view direction × z).
    pub fn pose(&self) -> Result<nalgebra::Isometry3<f32>, String> {
        let (eye, target) = (
            nalgebra::Point3::from(self.eye),
            nalgebra::Point3::from(self.target),
        );
        if !self.eye.iter().chain(&self.target).all(|v| v.is_finite()) {
            return Err("`camera`: eye and target must be finite".into());
        }
        if eye.z <= 0.0 {
            return Err(format!(
                "`camera`: the eye must be above the table (z > 0), not at z = {}",
                eye.z
            ));
        }
        let view = target - eye;
        if view.norm() < 0.05 || view.normalize().z.abs() > 0.99 {
            return Err(
                "`camera`: the target must be at least 5 cm from the eye, and not straight \
                 below or above it"
                    .into(),
            );
        }
        Ok(crate::render::look_at(eye, target))
    }
}

/// `capture.synthetic`: synthetic human demonstrations, rendered as they stream.
pub struct Synthetic;

impl OperatorDef for Synthetic {
    const NAME: &'static str = "capture.synthetic";
    const SUMMARY: &'static str =
        "synthetic human demonstrations rendered to RGB-D (frames, episode metadata, ground truth)";
    const SHAPE: Shape = Shape::Source;
    type Config = SyntheticConfig;
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn check(c: &SyntheticConfig) -> Result<(), String> {
        if c.tasks.is_empty() && !c.pretraining {
            return Err("`tasks` is empty".into());
        }
        if !(16..=4096).contains(&c.width) || !(16..=4096).contains(&c.height) {
            return Err(format!(
                "`width` and `height` must be within 16..=4096, not {}×{}",
                c.width, c.height
            ));
        }
        if !(0.0..=1.0).contains(&c.hard_rate) {
            return Err(format!(
                "`hard_rate` must be within [0, 1], not {}",
                c.hard_rate
            ));
        }
        if !(c.first_stamp_s >= 0.0) {
            return Err("`first_stamp_s` must be ≥ 0".into());
        }
        if let Some(p) = &c.object_mesh {
            crate::meshio::load(p, c.mesh_scale).map_err(|e| e.to_string())?;
        }
        if let Some(cam) = &c.camera {
            cam.pose()?;
        }
        if let Some(v) = &c.variant
            && (v.is_empty()
                || !v
                    .chars()
                    .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '-'))
        {
            return Err(format!(
                "`variant`: `{v}` must be lower-case letters, digits and `-` (it ends episode names)"
            ));
        }
        Ok(())
    }
    fn build(c: &SyntheticConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        let object_mesh = match &c.object_mesh {
            Some(p) => Some(ObjectMesh {
                path: p.display().to_string(),
                mesh: crate::meshio::load(p, c.mesh_scale)?,
            }),
            None => None,
        };
        let options = EpisodeOptions {
            width: c.width,
            height: c.height,
            noise: c.noise.clone(),
            hard_rate: c.hard_rate,
            pretraining: c.pretraining,
            object_mesh,
            held_out_object: c.objects == ObjectSet::HeldOut,
            camera_to_base: c.camera.as_ref().map(CameraPlacement::pose).transpose()?,
            variant: c.variant.clone(),
            ..Default::default()
        };
        Ok(Instance::Source(Box::new(SyntheticSource {
            config: c.clone(),
            options,
        })))
    }
}

struct SyntheticSource {
    config: SyntheticConfig,
    options: EpisodeOptions,
}

impl Source for SyntheticSource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let c = &self.config;
        let tasks = if c.pretraining {
            vec![Task::PickPlace]
        } else {
            c.tasks.clone()
        };
        let jobs: Vec<(Task, u64)> = tasks
            .iter()
            .flat_map(|&t| (0..c.episodes as u64).map(move |i| (t, c.seed + i)))
            .collect();
        let threads = if c.threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            c.threads
        };
        let mut stamp = (c.first_stamp_s * 1e9) as u64;
        let mut emit = |ctx: &mut Context,
                        index: usize,
                        mut e: SyntheticEpisode,
                        frames: Option<Vec<RgbdFrame>>|
         -> Result<bool, BoxError> {
            let info = e.info(index as u32, stamp);
            ctx.send("episode", &info)?;
            let mut frame = RgbdFrame::default();
            for f in 0..e.frames() {
                if ctx.stopping() {
                    return Ok(false);
                }
                let frame = match &frames {
                    Some(all) => &all[f],
                    None => {
                        e.render(f, &mut frame);
                        &frame
                    }
                };
                send_frame(ctx, &info, f as u32, frame)?;
            }
            ctx.send("ground_truth", &e.ground_truth(index as u32))?;
            stamp = info.end_stamp_ns();
            ctx.progress(index as u64 + 1, jobs.len() as u64);
            Ok(true)
        };
        if threads <= 1 || jobs.len() <= 1 {
            // Frame by frame as they are sent: no episode is held in memory.
            for (index, &(task, seed)) in jobs.iter().enumerate() {
                if !emit(
                    ctx,
                    index,
                    SyntheticEpisode::new(task, seed, &self.options),
                    None,
                )? {
                    return Ok(());
                }
            }
            return Ok(());
        }
        let ahead = Ahead::new(threads);
        let options = &self.options;
        std::thread::scope(|scope| {
            for _ in 0..threads.min(jobs.len()) {
                let live = ahead.worker();
                scope.spawn(|| {
                    let _live = live;
                    while let Some(i) = ahead.next_job(jobs.len()) {
                        let (task, seed) = jobs[i];
                        let mut e = SyntheticEpisode::new(task, seed, options);
                        let frames: Vec<RgbdFrame> = (0..e.frames())
                            .map(|f| {
                                let mut out = RgbdFrame::default();
                                e.render(f, &mut out);
                                out
                            })
                            .collect();
                        ahead.finished(i, (e, frames));
                    }
                });
            }
            let result = (|| {
                for index in 0..jobs.len() {
                    let Some((e, frames)) = ahead.take(index, || ctx.stopping())? else {
                        return Ok(());
                    };
                    if !emit(ctx, index, e, Some(frames))? {
                        return Ok(());
                    }
                }
                Ok(())
            })();
            ahead.stop();
            result
        })
    }
}

/// Episodes rendered ahead of the one streaming: threads take the next episode while fewer
/// than `limit` wait, and the source takes them in order.
struct Ahead {
    limit: usize,
    state: std::sync::Mutex<AheadState>,
    changed: std::sync::Condvar,
}

#[derive(Default)]
struct AheadState {
    next: usize,
    streamed: usize,
    done: std::collections::BTreeMap<usize, (SyntheticEpisode, Vec<RgbdFrame>)>,
    live: usize,
    stop: bool,
}

/// Counts a rendering thread live until it ends (a panic included).
struct Live<'a>(&'a Ahead);

impl Drop for Live<'_> {
    fn drop(&mut self) {
        self.0.lock().live -= 1;
        self.0.changed.notify_all();
    }
}

impl Ahead {
    fn new(limit: usize) -> Ahead {
        Ahead {
            limit,
            state: Default::default(),
            changed: Default::default(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, AheadState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn worker(&self) -> Live<'_> {
        self.lock().live += 1;
        Live(self)
    }

    /// The next episode to render, once there is room for it; `None` when all are taken or
    /// the source stopped.
    fn next_job(&self, jobs: usize) -> Option<usize> {
        let mut g = self.lock();
        loop {
            if g.stop || g.next >= jobs {
                return None;
            }
            if g.next < g.streamed + self.limit {
                g.next += 1;
                return Some(g.next - 1);
            }
            g = self.changed.wait(g).unwrap_or_else(|p| p.into_inner());
        }
    }

    fn finished(&self, index: usize, episode: (SyntheticEpisode, Vec<RgbdFrame>)) {
        self.lock().done.insert(index, episode);
        self.changed.notify_all();
    }

    /// Episode `index` once rendered; `None` if `stopping` says so; an error if every
    /// thread has ended without it.
    fn take(
        &self,
        index: usize,
        stopping: impl Fn() -> bool,
    ) -> Result<Option<(SyntheticEpisode, Vec<RgbdFrame>)>, BoxError> {
        let mut g = self.lock();
        loop {
            if let Some(e) = g.done.remove(&index) {
                g.streamed = index + 1;
                self.changed.notify_all();
                return Ok(Some(e));
            }
            if stopping() {
                return Ok(None);
            }
            if g.live == 0 {
                return Err(format!(
                    "episode {index} was never rendered: its rendering thread ended (panicked)"
                )
                .into());
            }
            g = self
                .changed
                .wait_timeout(g, std::time::Duration::from_millis(100))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn stop(&self) {
        self.lock().stop = true;
        self.changed.notify_all();
    }
}

/// `capture.folder`'s config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FolderConfig {
    /// An episode folder, or a folder of episode folders (read in name order).
    #[serde(deserialize_with = "psi_operator::paths::resolve")]
    pub path: PathBuf,
    /// Read at most this many episodes.
    #[serde(default)]
    pub limit: Option<u32>,
    /// The stamp of the first episode's first frame, seconds.
    #[serde(default)]
    pub first_stamp_s: f64,
}

/// `capture.folder`: episodes from BOP-style folders on disk.
pub struct Folder;

impl OperatorDef for Folder {
    const NAME: &'static str = "capture.folder";
    const SUMMARY: &'static str =
        "episodes from BOP-style folders on disk (real recordings, datasets, `psi demo generate`)";
    const SHAPE: Shape = Shape::Source;
    type Config = FolderConfig;
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn check(c: &FolderConfig) -> Result<(), String> {
        if !c.path.exists() {
            return Err(format!("`path`: `{}` does not exist", c.path.display()));
        }
        Ok(())
    }
    fn build(c: &FolderConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        // Validate every episode before the first frame goes out.
        let mut dirs = EpisodeFolder::discover(&c.path)?;
        if let Some(n) = c.limit {
            dirs.truncate(n as usize);
        }
        let episodes = dirs
            .iter()
            .map(|d| EpisodeFolder::open(d))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Instance::Source(Box::new(FolderSource {
            episodes,
            first_stamp_ns: (c.first_stamp_s.max(0.0) * 1e9) as u64,
        })))
    }
}

struct FolderSource {
    episodes: Vec<EpisodeFolder>,
    first_stamp_ns: u64,
}

impl Source for FolderSource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let mut stamp = self.first_stamp_ns;
        let total = self.episodes.len() as u64;
        for (index, folder) in self.episodes.iter().enumerate() {
            let info = EpisodeInfo {
                episode: index as u32,
                first_stamp_ns: stamp,
                ..folder.info.clone()
            };
            ctx.send("episode", &info)?;
            for f in 0..info.frames {
                if ctx.stopping() {
                    return Ok(());
                }
                let frame = folder.read_frame(f as usize)?;
                send_frame(ctx, &info, f, &frame)?;
            }
            if let Some(gt) = &folder.ground_truth {
                ctx.send(
                    "ground_truth",
                    &GroundTruth {
                        episode: index as u32,
                        ..gt.clone()
                    },
                )?;
            }
            stamp = info.end_stamp_ns();
            ctx.progress(index as u64 + 1, total);
        }
        Ok(())
    }
}

/// Register the capture operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<Synthetic>().register::<Folder>();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(yaml: &str) -> Result<SyntheticConfig, String> {
        let v = psi_operator::yaml::Value::parse(yaml).map_err(|e| e.to_string())?;
        v.deserialize().map_err(|e| e.to_string())
    }

    fn config(yaml: &str) -> SyntheticConfig {
        parse(yaml).unwrap()
    }

    #[test]
    fn a_variant_config_is_checked_before_anything_renders() {
        let ok = config(
            "{tasks: [pour], objects: held-out, variant: novel-2, \
             camera: {eye: [0.2, -0.45, 0.6], target: [0.5, 0.05, 0.04]}}",
        );
        assert_eq!(ok.objects, ObjectSet::HeldOut);
        assert!(Synthetic::check(&ok).is_ok());
        for (yaml, says) in [
            ("{variant: Novel}", "`variant`: `Novel`"),
            ("{variant: ''}", "`variant`"),
            (
                "{camera: {eye: [0.2, -0.4, -0.1], target: [0.5, 0.0, 0.0]}}",
                "above the table",
            ),
            (
                "{camera: {eye: [0.5, 0.0, 0.6], target: [0.5, 0.0, 0.0]}}",
                "straight",
            ),
            (
                "{camera: {eye: [0.5, 0.0, 0.6], target: [0.5, 0.01, 0.6]}}",
                "5 cm",
            ),
        ] {
            let e = Synthetic::check(&config(yaml)).unwrap_err();
            assert!(e.contains(says), "{yaml}: {e}");
        }
        let e = parse("{objects: novel}").unwrap_err();
        assert!(e.contains("held-out"), "{e}");
    }
}
