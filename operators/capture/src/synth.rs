//! Synthetic human demonstrations, frame by frame in memory: the scene of an episode, the
//! human's motion, the hand that holds the object, motion blur, and depth noise.
//!
//! [`SyntheticEpisode`] is what both the episode-folder writer (`psi demo generate`) and the
//! streaming source (`capture.synthetic`) draw from, so a streamed episode and a written one
//! are the same pixels.
//!
//! # Hard cases
//! Tracking fails on real videos for a few reasons the generator reproduces, each at a rate:
//! * symmetric objects (bottle, can): always, by construction — their rotation about the axis
//!   is unobservable;
//! * **fast motion** ([`HardCase::FastMotion`]): the transport segment takes a quarter of its
//!   time; frames whose object moves more than `blur_px` pixels per frame are rendered as the
//!   average of three instants of the exposure, and depth is missing wherever the object was
//!   not at the same place through the exposure (a stereo matcher finds no match on a smear);
//! * **heavy occlusion** ([`HardCase::Occlusion`]): the hand closes around the object on the
//!   camera's side, leaving a sliver visible.
//!
//! `hard_rate` is the fraction of episodes made hard (half fast, half occluded), spread evenly
//! over consecutive seeds ([`hard_case_of`]). The paper discarded 3–6 of 50 trajectories per
//! task because tracking failed; the default, 0.08, is 4 in 50 (seeds 6, 18, 31, 43), and one
//! of the laptop job's 12 training episodes per task (seed 6).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use psi_msgs::{CameraModel, EpisodeInfo, GroundTruth, Pose};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::motion::{FPS, trajectory};
use crate::scene::{Scene, Task, camera_pose};
use crate::{DepthNoise, Frame, Layer, Material, Mesh, Object, Pinhole, Rect, Renderer};

pub use psi_geometry::RgbdFrame;

/// A way tracking is made to fail (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HardCase {
    FastMotion,
    Occlusion,
}

impl HardCase {
    pub fn name(self) -> &'static str {
        match self {
            HardCase::FastMotion => "fast-motion",
            HardCase::Occlusion => "occlusion",
        }
    }
}

/// A user's mesh that replaces the task's object.
#[derive(Clone, Debug)]
pub struct ObjectMesh {
    /// Where it came from (recorded in the episode's metadata for model-based tracking).
    pub path: String,
    pub mesh: Mesh,
}

/// What to render.
#[derive(Clone, Debug)]
pub struct EpisodeOptions {
    pub width: u32,
    pub height: u32,
    pub noise: DepthNoise,
    /// Fraction of episodes made hard (half fast motion, half heavy occlusion), one seed in
    /// every 1/rate ([`hard_case_of`]).
    pub hard_rate: f32,
    /// Make every episode this hard case (tests, previews), whatever `hard_rate` says.
    pub force_hard: Option<HardCase>,
    /// Object motion (pixels per frame, at the object's centre) above which a frame blurs.
    pub blur_px: f32,
    /// Pretraining clips: pick-and-place of objects of many shapes and sizes.
    pub pretraining: bool,
    pub object_mesh: Option<ObjectMesh>,
    /// Show each task's held-out object ([`Task::held_out_object`]) instead of its own.
    pub held_out_object: bool,
    /// The camera's pose in the robot base frame (default: [`camera_pose`]).
    pub camera_to_base: Option<Isometry3<f32>>,
    /// A label for episodes made otherwise than the training ones (another object, another
    /// camera): it ends the episode's name (`pour-000020-objects`) and is its
    /// `EpisodeInfo::variant`, so they stream beside the training episodes of the same seeds.
    pub variant: Option<String>,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        EpisodeOptions {
            width: 640,
            height: 480,
            noise: DepthNoise::default(),
            hard_rate: 0.08,
            force_hard: None,
            blur_px: 6.0,
            pretraining: false,
            object_mesh: None,
            held_out_object: false,
            camera_to_base: None,
            variant: None,
        }
    }
}

/// The hard case episode `seed` is made at `rate`, if any: one seed in every 1/`rate`, spread
/// evenly over consecutive seeds and alternating fast motion and occlusion, so that any run of
/// n consecutive seeds holds n·`rate` hard episodes, give or take one.
///
/// Why not a coin per seed: at the laptop job's scale the coin decides the experiment. Seeds
/// 0–19 drew no hard episode at all at 0.08 (1.6 expected), so nothing was lost to tracking and
/// Simulate's filter had nothing to filter.
pub fn hard_case_of(seed: u64, rate: f32) -> Option<HardCase> {
    if rate.is_nan() || rate <= 0.0 {
        return None;
    }
    let rate = f64::from(rate.min(1.0));
    // How many hard episodes the seeds below `s` hold (the half centres the first one).
    let before = |s: u64| (s as f64 * rate + 0.5).floor() as u64;
    let n = before(seed + 1);
    (n > before(seed)).then_some(if n % 2 == 1 {
        HardCase::Occlusion
    } else {
        HardCase::FastMotion
    })
}

/// The name of a synthetic episode (and of its folder): `<task>-<seed>`, `pretrain-<seed>`.
pub fn episode_name(task: Task, seed: u64, pretraining: bool) -> String {
    if pretraining {
        format!("pretrain-{seed:06}")
    } else {
        format!("{}-{seed:06}", task.name())
    }
}

/// The mask label of the manipulated object in rendered frames.
const OBJECT: u16 = 2;
const HAND: u16 = 3;

/// One synthetic demonstration, ready to render frame by frame.
pub struct SyntheticEpisode {
    pub task: Task,
    pub seed: u64,
    pub scene: Scene,
    /// The object's pose in the world (robot base) frame, per frame.
    pub poses: Vec<Isometry3<f32>>,
    pub hard: Option<HardCase>,
    hand: Vec<(Mesh, Isometry3<f32>, Material)>,
    intrinsics: Pinhole,
    camera_to_base: Isometry3<f32>,
    noise: DepthNoise,
    blur_px: f32,
    mesh_path: Option<String>,
    pretraining: bool,
    variant: Option<String>,
    renderer: Renderer,
    /// The table, target and distractors, drawn at the first frame (they do not move).
    still: Option<Layer>,
    scratch: [Frame; 3],
}

impl SyntheticEpisode {
    pub fn new(task: Task, seed: u64, options: &EpisodeOptions) -> SyntheticEpisode {
        let mut scene = if options.pretraining {
            Scene::sample_pretraining(seed)
        } else {
            Scene::sample(task, seed)
        };
        let task = scene.task;
        if options.held_out_object && !options.pretraining {
            scene = scene.with_builtin_object(task.held_out_object());
        }
        if let Some(m) = &options.object_mesh {
            let name = std::path::Path::new(&m.path)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("mesh")
                .to_string();
            scene = scene.with_object_mesh(&name, m.mesh.clone());
        }
        let hard = options.force_hard.or(hard_case_of(seed, options.hard_rate));
        let poses = trajectory(&scene, seed, hard == Some(HardCase::FastMotion));
        let camera_to_base = options.camera_to_base.unwrap_or_else(camera_pose);
        let hand = hand_parts(&scene, &camera_to_base, hard == Some(HardCase::Occlusion));
        let intrinsics = Pinhole::d455(options.width, options.height);
        let frame = || Frame::new(intrinsics.width, intrinsics.height);
        SyntheticEpisode {
            task,
            seed,
            scene,
            poses,
            hard,
            hand,
            intrinsics,
            camera_to_base,
            noise: options.noise.clone(),
            blur_px: options.blur_px,
            mesh_path: options.object_mesh.as_ref().map(|m| m.path.clone()),
            pretraining: options.pretraining,
            variant: options.variant.clone(),
            renderer: Renderer::new(intrinsics),
            still: None,
            scratch: [frame(), frame(), frame()],
        }
    }

    pub fn frames(&self) -> usize {
        self.poses.len()
    }

    pub fn name(&self) -> String {
        let name = episode_name(self.task, self.seed, self.pretraining);
        match &self.variant {
            Some(v) => format!("{name}-{v}"),
            None => name,
        }
    }

    pub fn intrinsics(&self) -> Pinhole {
        self.intrinsics
    }

    /// The object's centre (mid-height on its axis) at frame `f`, in the camera frame.
    fn centre_in_camera(&self, pose: &Isometry3<f32>) -> Point3<f32> {
        self.camera_to_base.inverse() * pose * Point3::new(0.0, 0.0, self.scene.object_height / 2.0)
    }

    /// The goal point in the image: the object's final centre for pick-and-place; the
    /// target's centre (bowl, pot, board) for the other tasks.
    pub fn goal_point_px(&self) -> [f32; 2] {
        let p = match self.task {
            Task::PickPlace => {
                self.centre_in_camera(self.poses.last().unwrap_or(&self.scene.object.pose))
            }
            _ => {
                let t = &self.scene.target;
                let (lo, hi) = t.parts[0].0.bounds();
                self.camera_to_base.inverse() * t.pose * t.parts[0].1 * nalgebra::center(&lo, &hi)
            }
        };
        let (u, v) = self.intrinsics.project(&p);
        [u, v]
    }

    /// The episode's metadata, as streamed and as written to `psi.json`.
    pub fn info(&self, episode: u32, first_stamp_ns: u64) -> EpisodeInfo {
        let k = self.intrinsics;
        let c2b = self.camera_to_base.to_homogeneous();
        let goal = self.goal_point_px();
        EpisodeInfo {
            episode,
            name: self.name(),
            task: Some(self.task.name().into()),
            object: Some(self.scene.object.name.clone()),
            mesh: self.mesh_path.clone(),
            fps: FPS as f64,
            frames: self.frames() as u32,
            first_stamp_ns,
            camera: CameraModel {
                width: k.width,
                height: k.height,
                fx: k.fx as f64,
                fy: k.fy as f64,
                cx: k.cx as f64,
                cy: k.cy as f64,
            },
            goal_point_px: Some([goal[0] as f64, goal[1] as f64]),
            camera_to_base: Some(std::array::from_fn(|i| {
                std::array::from_fn(|j| c2b[(i, j)] as f64)
            })),
            mask_frames: (0..self.frames() as u32).collect(),
            hard_case: self.hard.map(|h| h.name().to_string()),
            variant: self.variant.clone(),
        }
    }

    /// The object's pose in the camera frame, every frame.
    pub fn ground_truth(&self, episode: u32) -> GroundTruth {
        let b2c = self.camera_to_base.inverse();
        let object_to_camera = self
            .poses
            .iter()
            .map(|p| {
                let m = b2c * p;
                let r = m.rotation.to_rotation_matrix();
                Some(Pose {
                    rotation: std::array::from_fn(|k| r[(k / 3, k % 3)] as f64),
                    translation: std::array::from_fn(|k| m.translation.vector[k] as f64),
                })
            })
            .collect();
        GroundTruth {
            episode,
            name: self.name(),
            object_to_camera,
            obstacles: self.obstacles(),
        }
    }

    /// The target and the distractors as boxes (their meshes' bounds) in the base frame.
    pub fn obstacles(&self) -> Vec<psi_msgs::SceneObstacle> {
        let s = &self.scene;
        std::iter::once((&s.target, true))
            .chain(s.distractors.iter().map(|d| (d, false)))
            .map(|(body, target)| {
                // Bounds of all parts, in the body frame.
                let (mut lo, mut hi) = (
                    Point3::new(f32::MAX, f32::MAX, f32::MAX),
                    Point3::new(f32::MIN, f32::MIN, f32::MIN),
                );
                for (mesh, pose, _) in &body.parts {
                    for v in &mesh.vertices {
                        let p = pose * v;
                        lo = lo.inf(&p);
                        hi = hi.sup(&p);
                    }
                }
                let centre = body.pose * nalgebra::center(&lo, &hi);
                let r = body.pose.rotation.to_rotation_matrix();
                psi_msgs::SceneObstacle {
                    name: body.name.clone(),
                    pose: Pose {
                        rotation: std::array::from_fn(|k| r[(k / 3, k % 3)] as f64),
                        translation: [centre.x as f64, centre.y as f64, centre.z as f64],
                    },
                    half_extents_m: std::array::from_fn(|k| ((hi[k] - lo[k]) / 2.0) as f64),
                    target,
                }
            })
            .collect()
    }

    /// The object's pose at (fractional) frame `t`.
    fn pose_at(&self, t: f32) -> Isometry3<f32> {
        let last = self.poses.len().saturating_sub(1);
        let t = t.clamp(0.0, last as f32);
        let (i, s) = (t.floor() as usize, t.fract());
        let (a, b) = (self.poses[i], self.poses[(i + 1).min(last)]);
        Isometry3::from_parts(
            Translation3::from(a.translation.vector.lerp(&b.translation.vector, s)),
            a.rotation.slerp(&b.rotation, s),
        )
    }

    /// Draw the object and the hand at (fractional) frame `t` over the still part of the
    /// scene into scratch frame `slot`; returns the rectangle they may cover.
    fn render_at(&mut self, t: f32, slot: usize) -> Rect {
        let b2c = self.camera_to_base.inverse();
        let object = self.pose_at(t);
        let s = &self.scene;
        type Parts = [(Mesh, Isometry3<f32>, Material)];
        fn add<'a>(
            view: &mut Vec<Object<'a>>,
            b2c: &Isometry3<f32>,
            body: Isometry3<f32>,
            parts: &'a Parts,
            label: u16,
        ) {
            for (mesh, pose, material) in parts {
                view.push(Object {
                    mesh,
                    pose: b2c * body * pose,
                    material: *material,
                    label,
                });
            }
        }
        let still = self.still.get_or_insert_with(|| {
            let mut view: Vec<Object> = Vec::with_capacity(32);
            add(&mut view, &b2c, s.table.pose, &s.table.parts, 1);
            add(&mut view, &b2c, s.target.pose, &s.target.parts, 4);
            for (i, d) in s.distractors.iter().enumerate() {
                add(&mut view, &b2c, d.pose, &d.parts, 5 + i as u16);
            }
            self.renderer.layer(&view)
        });
        let mut view: Vec<Object> = Vec::with_capacity(8);
        add(&mut view, &b2c, object, &s.object.parts, OBJECT);
        add(&mut view, &b2c, object, &self.hand, HAND);
        self.renderer
            .render_over(still, &view, &mut self.scratch[slot])
    }

    /// The object's image motion at frame `f`, pixels per frame (central difference).
    fn image_speed(&self, f: usize) -> f32 {
        let k = self.intrinsics;
        let at =
            |i: usize| k.project(&self.centre_in_camera(&self.poses[i.min(self.poses.len() - 1)]));
        let (a, b) = (at(f.saturating_sub(1)), at(f + 1));
        let steps = ((f + 1).min(self.poses.len() - 1) - f.saturating_sub(1)).max(1) as f32;
        ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt() / steps
    }

    /// Render every frame, in order (an episode in memory, for tests and evaluations).
    pub fn render_all(&mut self) -> Vec<RgbdFrame> {
        (0..self.frames())
            .map(|f| {
                let mut out = RgbdFrame::default();
                self.render(f, &mut out);
                out
            })
            .collect()
    }

    /// Render frame `f` into `out` (its buffers are reused).
    pub fn render(&mut self, f: usize, out: &mut RgbdFrame) {
        let k = self.intrinsics;
        let mut moved = self.render_at(f as f32, 0);
        // The blur threshold is set for 640-pixel-wide images; image motion scales with size.
        let threshold = self.blur_px * k.width as f32 / 640.0;
        let speed = self.image_speed(f);
        if speed > threshold {
            // Three instants of a ~2/3-frame exposure.
            moved = moved
                .union(self.render_at(f as f32 - 0.33, 1))
                .union(self.render_at(f as f32 + 0.33, 2));
            // Beyond the smear, the stereo matcher loses more of the object the faster it
            // moves: each remaining object pixel is dropped with this probability.
            let lost = ((speed / threshold - 1.0) / 2.0).clamp(0.0, 0.9);
            let mut rng =
                Xoshiro256PlusPlus::seed_from_u64(self.seed ^ (f as u64).wrapping_mul(0x9e37_79b9));
            let [mid, a, b] = &mut self.scratch;
            // Outside what moved, the three instants are the same still scene.
            let w = k.width as usize;
            for i in (moved.y0..moved.y1).flat_map(|y| y * w + moved.x0..y * w + moved.x1) {
                for c in 0..3 {
                    let j = i * 3 + c;
                    mid.color[j] =
                        ((mid.color[j] as u16 + a.color[j] as u16 + b.color[j] as u16) / 3) as u8;
                }
                let on = [mid.label[i], a.label[i], b.label[i]].map(|l| l == OBJECT);
                if on.iter().any(|&o| o) && (!on.iter().all(|&o| o) || rng.random::<f32>() < lost) {
                    mid.depth[i] = 0.0;
                }
            }
        }
        let frame = &self.scratch[0];
        out.width = k.width;
        out.height = k.height;
        out.color.clear();
        out.color.extend_from_slice(&frame.color);
        self.noise.apply(
            &frame.depth,
            k.width as usize,
            self.seed.wrapping_mul(100_003).wrapping_add(f as u64),
            &mut out.depth_mm,
        );
        let mask = out.mask.get_or_insert_with(Vec::new);
        mask.clear();
        mask.extend(
            frame
                .label
                .iter()
                .map(|&l| if l == OBJECT { 255 } else { 0 }),
        );
    }
}

/// The human hand and forearm holding the object (object frame), on the human's side (+x,
/// across the table). With `occlude`, fingers also wrap the object on the camera's side.
fn hand_parts(
    scene: &Scene,
    camera_to_base: &Isometry3<f32>,
    occlude: bool,
) -> Vec<(Mesh, Isometry3<f32>, Material)> {
    let skin = Material::Solid([222, 170, 138]);
    let height = scene.object_height;
    let (lo, hi) = scene.object.parts[0].0.bounds();
    let radius = ((hi.x - lo.x).max(hi.y - lo.y) / 2.0).max(0.01);
    // The palm on the human's side of an upright object (+x); on top of a lying one.
    let up_in_object = scene.object.pose.inverse_transform_vector(&Vector3::z());
    // A thin object (a marker) is pinched near its top by a smaller grip, as a pen is: the
    // hand must not hide all of it.
    let thin = radius < 0.02;
    let (grip_z, palm_half) = if thin {
        (0.8 * height, Vector3::new(0.015, 0.03, 0.2 * height))
    } else {
        (0.55 * height, Vector3::new(0.02, 0.045, 0.05))
    };
    let palm = if up_in_object.z.abs() > 0.5 {
        Isometry3::translation(radius + palm_half.x - 0.003, 0.0, grip_z)
    } else {
        let side = Vector3::new(up_in_object.x, up_in_object.y, 0.0).normalize()
            * (radius + palm_half.x - 0.003);
        Isometry3::translation(side.x, side.y, grip_z)
    };
    let forearm = palm
        * Isometry3::from_parts(
            Translation3::new(0.02, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.2),
        );
    let mut parts = vec![
        (Mesh::cuboid(palm_half), palm, skin),
        (Mesh::cylinder(0.032, 0.32, 24), forearm, skin),
    ];
    if occlude {
        // The direction to the camera, in the object's frame at the start, horizontal.
        let to_cam = scene.object.pose.inverse() * Point3::from(camera_to_base.translation.vector);
        let dir = Vector3::new(to_cam.x, to_cam.y, 0.0)
            .try_normalize(1e-6)
            .unwrap_or(Vector3::x());
        let yaw = dir.y.atan2(dir.x);
        let fingers = Isometry3::from_parts(
            Translation3::from(dir * (radius + 0.012) + Vector3::new(0.0, 0.0, 0.5 * height)),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        parts.push((
            Mesh::cuboid(Vector3::new(0.01, radius + 0.02, 0.4 * height)),
            fingers,
            skin,
        ));
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::{HardCase, hard_case_of};

    fn hard_in(seeds: std::ops::Range<u64>, rate: f32) -> Vec<u64> {
        seeds.filter(|&s| hard_case_of(s, rate).is_some()).collect()
    }

    #[test]
    fn every_run_of_seeds_holds_its_share_of_hard_episodes() {
        for rate in [0.05f32, 0.08, 0.1, 0.25, 0.5] {
            for start in 0..300u64 {
                for n in [12u64, 20, 50] {
                    let k = hard_in(start..start + n, rate).len() as f64;
                    let expected = n as f64 * f64::from(rate);
                    assert!(
                        (k - expected).abs() < 1.0 + 1e-9,
                        "rate {rate}, seeds {start}..{}: {k} hard, expected {expected}",
                        start + n
                    );
                }
            }
        }
        // The laptop job: one hard training episode (seeds 0–11) and one held out (12–19).
        assert_eq!(hard_in(0..20, 0.08), vec![6, 18]);
        assert_eq!(hard_in(0..50, 0.08), vec![6, 18, 31, 43]);
    }

    #[test]
    fn hard_episodes_alternate_between_the_two_cases() {
        let cases: Vec<HardCase> = (0..100).filter_map(|s| hard_case_of(s, 0.1)).collect();
        assert_eq!(cases.len(), 10);
        assert!(cases.windows(2).all(|w| w[0] != w[1]), "{cases:?}");
    }

    /// The object's mask pixels in frame 0, and the goal point.
    fn first_view(ep: &mut super::SyntheticEpisode) -> (usize, [f32; 2]) {
        let mut frame = psi_geometry::RgbdFrame::default();
        ep.render(0, &mut frame);
        let mask = frame.mask.unwrap_or_default();
        (mask.iter().filter(|&&m| m > 0).count(), ep.goal_point_px())
    }

    #[test]
    fn a_variant_shows_the_held_out_object_from_another_camera_under_its_own_name() {
        use crate::scene::Task;
        let moved = crate::render::look_at(
            nalgebra::Point3::new(0.2, -0.45, 0.6),
            nalgebra::Point3::new(0.5, 0.05, 0.04),
        );
        for task in Task::ALL {
            let plain = super::EpisodeOptions {
                width: 160,
                height: 120,
                hard_rate: 0.0,
                ..Default::default()
            };
            let variant = super::EpisodeOptions {
                held_out_object: true,
                camera_to_base: Some(moved),
                variant: Some("novel".into()),
                ..plain.clone()
            };
            let mut a = super::SyntheticEpisode::new(task, 20, &plain);
            let mut b = super::SyntheticEpisode::new(task, 20, &variant);
            let (ia, ib) = (a.info(0, 0), b.info(0, 0));
            assert_eq!(ib.name, format!("{}-novel", ia.name));
            assert_eq!((ia.variant, ib.variant.as_deref()), (None, Some("novel")));
            // Another object, which model-based tracking knows by name.
            assert_eq!(ib.object.as_deref(), Some(task.held_out_object()));
            assert_ne!(ia.object, ib.object);
            assert!(psi_geometry::objects::builtin(task.held_out_object()).is_some());
            // Seen from the moved camera, which the episode says it is at.
            let c2b = ib.camera_to_base.unwrap();
            let want = moved.to_homogeneous();
            for (i, row) in c2b.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert!((v - f64::from(want[(i, j)])).abs() < 1e-6, "{task:?}");
                }
            }
            // Both views show the object, and their goal points lie in the image and differ.
            let ((na, ga), (nb, gb)) = (first_view(&mut a), first_view(&mut b));
            assert!(na > 10 && nb > 10, "{task:?}: {na}, {nb} mask pixels");
            for g in [ga, gb] {
                assert!((0.0..160.0).contains(&g[0]) && (0.0..120.0).contains(&g[1]));
            }
            assert!(
                (ga[0] - gb[0]).abs() + (ga[1] - gb[1]).abs() > 2.0,
                "{task:?}"
            );
        }
    }

    #[test]
    fn rate_zero_makes_none_hard_and_rate_one_makes_all() {
        assert!(hard_in(0..1000, 0.0).is_empty());
        assert!(hard_in(0..1000, f32::NAN).is_empty());
        assert_eq!(hard_in(0..1000, 1.0).len(), 1000);
    }
}
