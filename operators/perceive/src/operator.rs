//! The Perceive step as dataflow operators.
//!
//! * `perceive.icp` — model-free tracking (GICP between frames, pose graph).
//! * `perceive.model` — model-based tracking (the frame chain held to the object's mesh).
//!
//! Both take a capture source's `episode`, `color`, `depth` and `mask` streams, regroup them
//! into episodes (whatever order they arrive in), track each, and emit its `tracks`
//! (`psi.msgs.ObjectTrack`: every frame's pose, status and fit) and `trajectories`
//! (`psi.msgs.ObjectTrajectory` in the robot base frame, with the object's size and the
//! obstacles seen in the first frame: what `simulate.label` takes). A work pool hands each
//! message to any free worker, which would split an episode's frames between trackers, so
//! neither runs as one (the graph is refused at build time): run one tracker per capture
//! source.

use std::path::PathBuf;

use psi_geometry::assemble::{Episode, EpisodeAssembler};
use psi_msgs::sensor::RawImage;
use psi_msgs::{EpisodeInfo, ObjectTrack, ObjectTrajectory};
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, PortSpec, Shape,
};
use serde::Deserialize;

use crate::cloud;
use crate::method::Method;
use crate::model::ObjectModel;
use crate::output;
use crate::track::{self, FrameData, TrackSettings};
use psi_geometry::Pinhole;

/// The trackers' config (both operators); defaults are the paper's parameters.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrackConfig {
    /// The camera's pose in the robot base frame (4×4, rows): replaces the episodes' own.
    pub camera_to_base: Option<[[f64; 4]; 4]>,
    /// Frames with fewer object points are skipped.
    pub min_points: usize,
    /// Frames with more object points are thinned to this many, evenly over the mask (0: all
    /// kept). At 640×480 a bottle gives ~5,000 points and a 2 cm marker a few hundred: a cap
    /// costs the large objects' tracking time, not the thin ones' points.
    pub max_points: usize,
    /// Mask erosion before tracking, pixels (2 = 5×5).
    pub erode_radius: u8,
    /// GICP's correspondence distances, coarse to fine, metres.
    pub distances_m: Vec<f64>,
    /// Steps moving the centre or turning further per frame are rejected.
    pub max_step_translation_m: f64,
    pub max_step_rotation_rad: f64,
    /// Pose-graph registration edges (model-free: to frames this far ahead).
    pub loop_offsets: Vec<usize>,
    /// Every n-th tracked frame starts registration edges.
    pub loop_stride: usize,
    /// `perceive.model`: a model edge from every n-th tracked frame.
    pub model_edge_stride: usize,
    /// `perceive.model`: the object's mesh (OBJ/STL/PLY) for every episode, instead of the
    /// one the episode names or the built-in model of its object.
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub mesh: Option<PathBuf>,
    /// The mesh file's unit in metres (0.001 for millimetres).
    pub mesh_scale: f32,
    /// Surface samples of the model.
    pub model_points: usize,
    /// GICP's motion prior per inlier (0: none; see [`crate::gicp`]).
    pub motion_prior: f64,
    /// Frame 0's object mask grown from this pixel `[u, v]` of the first image, for every
    /// episode (a recording comes without masks): the depth-continuous region more than
    /// 1.5 cm above the table plane under it. The episode's own masks are then ignored and
    /// later frames' masks are carried by the tracked motion.
    pub prompt_px: Option<[u32; 2]>,
    /// The same per episode, by name (over `prompt_px`).
    pub prompts: std::collections::BTreeMap<String, [u32; 2]>,
}

impl Default for TrackConfig {
    fn default() -> TrackConfig {
        let t = TrackSettings::default();
        TrackConfig {
            camera_to_base: None,
            min_points: t.min_points,
            max_points: t.max_points,
            erode_radius: t.erode_radius,
            distances_m: t.distances_m,
            max_step_translation_m: t.max_step_translation_m,
            max_step_rotation_rad: t.max_step_rotation_rad,
            loop_offsets: t.loop_offsets,
            loop_stride: t.loop_stride,
            model_edge_stride: t.model_edge_stride,
            mesh: None,
            mesh_scale: 1.0,
            model_points: ObjectModel::DEFAULT_POINTS,
            motion_prior: t.gicp.motion_prior,
            prompt_px: None,
            prompts: Default::default(),
        }
    }
}

impl TrackConfig {
    pub fn settings(&self) -> TrackSettings {
        TrackSettings {
            min_points: self.min_points,
            max_points: self.max_points,
            erode_radius: self.erode_radius,
            distances_m: self.distances_m.clone(),
            max_step_translation_m: self.max_step_translation_m,
            max_step_rotation_rad: self.max_step_rotation_rad,
            loop_offsets: self.loop_offsets.clone(),
            loop_stride: self.loop_stride,
            model_edge_stride: self.model_edge_stride,
            gicp: crate::gicp::GicpSettings {
                motion_prior: self.motion_prior,
                ..Default::default()
            },
            ..TrackSettings::default()
        }
    }

    fn validate(&self) -> Result<(), BoxError> {
        if self.max_points != 0 && self.max_points < self.min_points {
            return Err(format!("`max_points` ({}) must be 0 (no cap) or at least `min_points` ({}): every frame would be thinned below the floor and skipped", self.max_points, self.min_points).into());
        }
        if self.distances_m.is_empty() || self.distances_m.iter().any(|d| !(*d > 0.0)) {
            return Err(
                "`distances_m` must list positive correspondence distances, coarse to fine".into(),
            );
        }
        if !(self.mesh_scale > 0.0) {
            return Err("`mesh_scale` must be positive".into());
        }
        if !(self.motion_prior >= 0.0 && self.motion_prior.is_finite()) {
            return Err(format!(
                "`motion_prior` must be a finite weight ≥ 0, not {}",
                self.motion_prior
            )
            .into());
        }
        Ok(())
    }
}

/// The model of an episode's object: the config's mesh, the episode's, or the built-in one.
pub fn episode_model(info: &EpisodeInfo, config: &TrackConfig) -> Result<ObjectModel, BoxError> {
    let named = config
        .mesh
        .clone()
        .or_else(|| info.mesh.as_ref().map(PathBuf::from));
    let parts = match named {
        Some(path) => vec![(
            psi_geometry::meshio::load(&path, config.mesh_scale)
                .map_err(|e| format!("episode `{}`: {e}", info.name))?,
            nalgebra::Isometry3::identity(),
        )],
        None => {
            let object = info.object.as_deref().unwrap_or("");
            let (parts, _) = psi_geometry::objects::builtin(object).ok_or_else(|| format!("episode `{}` names no mesh and its object `{object}` has no built-in model: set the operator's `mesh`", info.name))?;
            parts.into_iter().map(|p| (p.mesh, p.pose)).collect()
        }
    };
    Ok(ObjectModel::from_parts(&parts, config.model_points)?)
}

/// Track one assembled episode: its track, and its base-frame trajectory where the
/// camera-to-base transform is known.
pub fn track_episode(
    ep: &Episode,
    method: Method,
    config: &TrackConfig,
) -> Result<(ObjectTrack, Option<ObjectTrajectory>), BoxError> {
    let mut info = ep.info.clone();
    if let Some(c2b) = config.camera_to_base {
        info.camera_to_base = Some(c2b);
    }
    let camera = Pinhole::from(&info.camera);
    let prompt = config.prompts.get(&info.name).or(config.prompt_px.as_ref());
    let prompted = match (prompt, ep.frames.first()) {
        (Some(&[u, v]), Some(first)) => Some(
            crate::mask::from_prompt(&first.depth_mm, &camera, (u, v), 1)
                .map_err(|e| format!("episode `{}`: frame 0: {e}", info.name))?,
        ),
        _ => None,
    };
    let frames: Vec<FrameData> = ep
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| FrameData {
            depth_mm: &f.depth_mm,
            mask: match (&prompted, i) {
                (Some(m), 0) => Some(m.as_slice()),
                (Some(_), _) => None,
                (None, _) => f.mask.as_deref(),
            },
        })
        .collect();
    let settings = config.settings();
    let result = match method {
        Method::Icp => track::track(&frames, &camera, &settings),
        Method::Model => track::track_with(
            &frames,
            &camera,
            &settings,
            Some(&episode_model(&info, config)?),
        ),
    };
    let tr = result.map_err(|e| format!("episode `{}`: {e}", info.name))?;
    let msg = output::object_track(&tr, &info, method);
    let Some(c2b) = output::camera_to_base(&info) else {
        return Ok((msg, None));
    };
    let first = &ep.frames[0];
    let mask = frames[0].mask.unwrap_or(&[]);
    let size = output::object_size(&output::to_base(
        &cloud::object_points(&first.depth_mm, mask, &camera, 1),
        &c2b,
    ));
    let obstacles =
        output::scene_obstacles(&first.depth_mm, mask, &camera, &c2b, info.goal_point_px);
    let trajectory = output::object_trajectory(&msg, size, obstacles)?;
    Ok((msg, Some(trajectory)))
}

fn inputs() -> Vec<PortSpec> {
    vec![
        PortSpec::of::<EpisodeInfo>("episode", "capture's episode metadata"),
        PortSpec::of::<RawImage>("color", "capture's rgb8 frames"),
        PortSpec::of::<RawImage>("depth", "capture's 16UC1 depth frames"),
        PortSpec::of::<RawImage>("mask", "capture's object masks (at least frame 0's)"),
    ]
}

fn outputs() -> Vec<PortSpec> {
    vec![
        PortSpec::of::<ObjectTrajectory>(
            "trajectories",
            "the object's trajectory per episode, robot base frame, centred on u",
        ),
        PortSpec::of::<ObjectTrack>(
            "tracks",
            "every frame's pose (camera and base frames), status and fit, per episode",
        ),
    ]
}

/// A tracker instance, after checking its config and that it is not a work pool (a pool
/// hands each frame to any worker, splitting episodes between trackers).
fn build(method: Method, c: &TrackConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
    c.validate()?;
    if b.workers > 1 {
        return Err(format!("`{}` cannot be a work pool (workers: {}): a pool hands each frame to any worker, splitting episodes between trackers; drop `workers`", b.node, b.workers).into());
    }
    Ok(Instance::Operator(Box::new(TrackOp {
        method,
        config: c.clone(),
        assembler: EpisodeAssembler::first_color_only(),
    })))
}

/// `perceive.icp`.
pub struct Icp;
/// `perceive.model`.
pub struct Model;

impl OperatorDef for Icp {
    const NAME: &'static str = "perceive.icp";
    const SUMMARY: &'static str =
        "model-free object tracking: GICP between frames, pose-graph refinement";
    const SHAPE: Shape = Shape::Operator;
    type Config = TrackConfig;
    fn inputs() -> Vec<PortSpec> {
        inputs()
    }
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn build(c: &TrackConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        build(Method::Icp, c, b)
    }
}

impl OperatorDef for Model {
    const NAME: &'static str = "perceive.model";
    const SUMMARY: &'static str =
        "model-based object tracking: the frame chain held to the object's mesh";
    const SHAPE: Shape = Shape::Operator;
    type Config = TrackConfig;
    fn inputs() -> Vec<PortSpec> {
        inputs()
    }
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn build(c: &TrackConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        build(Method::Model, c, b)
    }
}

struct TrackOp {
    method: Method,
    config: TrackConfig,
    assembler: EpisodeAssembler,
}

impl Operator for TrackOp {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        for ep in self.assembler.push(msg)? {
            let (track, trajectory) = track_episode(&ep, self.method, &self.config)?;
            ctx.send("tracks", &track)?;
            match trajectory {
                Some(t) => ctx.send("trajectories", &t)?,
                None => {
                    tracing::warn!(episode = %track.name, "no camera-to-base transform: no base-frame trajectory (set `camera_to_base`)")
                }
            }
        }
        Ok(())
    }

    fn on_finish(&mut self, _ctx: &mut Context) -> Result<(), BoxError> {
        let missing = self.assembler.incomplete();
        if missing.is_empty() {
            return Ok(());
        }
        let list: Vec<String> = missing
            .iter()
            .map(|(name, got, want)| format!("`{name}` ({got} of {want} frames)"))
            .collect();
        Err(format!(
            "the inputs ended with incomplete episodes: {}",
            list.join(", ")
        )
        .into())
    }
}

/// Register the Perceive operators.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<Icp>().register::<Model>();
}
