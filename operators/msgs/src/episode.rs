//! Episode-level messages: what a capture source says about each demonstration, beside its
//! frames.
//!
//! A capture source streams, per episode, one [`EpisodeInfo`] and then the frames (color,
//! depth, masks as Foxglove images, calibration). Frames are matched to their episode by
//! timestamp: frame `f` of an episode is stamped [`EpisodeInfo::frame_stamp_ns`]`(f)`, and the
//! episodes of one stream occupy consecutive, disjoint time ranges. That keeps the images
//! plain Foxglove messages (any viewer shows them) while a consumer can still group them, in
//! whatever order the streams arrive.
//!
//! Ground truth (synthetic episodes, annotated datasets) travels on its own stream as
//! [`GroundTruth`], so it can never leak into the inputs of training.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics of the camera, in pixels (BOP's `cam_K`: fx, fy, cx, cy), in the
/// world's pixel convention (OpenCV, BOP, ROS `CameraInfo`): pixel `(i, j)` is centred on
/// `(i, j)`, so a centred 640×480 camera has `cx = 319.5`, `cy = 239.5`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl CameraModel {
    /// The same camera for its image resized to `width`×`height`. Pixel edges scale with the
    /// image, centres do not: `f' = f·s`, `c' = (c + ½)·s − ½`.
    pub fn scaled(&self, width: u32, height: u32) -> CameraModel {
        let (sx, sy) = (
            width as f64 / self.width.max(1) as f64,
            height as f64 / self.height.max(1) as f64,
        );
        CameraModel {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }

    /// The pixel coordinates of a camera-frame point (`u = fx·x/z + cx`); `None` behind the
    /// camera.
    pub fn project(&self, q: [f64; 3]) -> Option<[f64; 2]> {
        (q[2] > 1e-6).then(|| {
            [
                self.fx * q[0] / q[2] + self.cx,
                self.fy * q[1] / q[2] + self.cy,
            ]
        })
    }
}

/// One demonstration: its task, camera and goal, as the capture stage knows them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeInfo {
    /// Position of the episode in its stream (0, 1, …).
    pub episode: u32,
    /// The episode's name (its folder's name, or `<task>-<seed>` for synthetic ones).
    pub name: String,
    /// `pick-place`, `pour`, `stir` or `draw`; `None` for a bare BOP folder.
    pub task: Option<String>,
    /// The manipulated object's name (`bottle`, …).
    pub object: Option<String>,
    /// A mesh file of the object, when one is known (model-based tracking uses it).
    pub mesh: Option<String>,
    pub fps: f64,
    pub frames: u32,
    /// The stamp of frame 0; frame `f` is stamped `first_stamp_ns + f / fps`.
    pub first_stamp_ns: u64,
    pub camera: CameraModel,
    /// The goal point in the first image, pixels (the projected final object centre for
    /// pick-and-place).
    pub goal_point_px: Option<[f64; 2]>,
    /// The camera's pose in the robot base frame, a 4×4 homogeneous matrix, row by row, metres.
    pub camera_to_base: Option<[[f64; 4]; 4]>,
    /// The frames that come with an object mask (all of them for synthetic episodes; a
    /// recording may have only the first), so a consumer knows when an episode is complete.
    pub mask_frames: Vec<u32>,
    /// Which hard case the generator made of this episode (`fast-motion`, `occlusion`).
    #[serde(default)]
    pub hard_case: Option<String>,
    /// What makes the episode unlike the training ones, when something does (capture's
    /// `variant`: another object, another camera); the evaluation keeps such episodes out of
    /// training and its splits and runs its generalisation rows on them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
}

crate::json_payload!(EpisodeInfo, "psi.msgs.EpisodeInfo");

/// The most frames an episode may say it has (an hour at 30 fps).
pub const MAX_EPISODE_FRAMES: u32 = 108_000;
/// The largest image side a camera may say it has, in pixels, by default
/// (`PSI_MAX_IMAGE_SIDE` changes it: [`psi_operator::limits::max_image_side`]).
pub const MAX_IMAGE_SIDE: u32 = 8192;

impl EpisodeInfo {
    /// Whether the numbers are ones a camera and an episode can have: a frame rate in
    /// (0, 1000] fps, 1 to [`MAX_EPISODE_FRAMES`] frames, image sides 1 to [`MAX_IMAGE_SIDE`],
    /// finite intrinsics, a first stamp before the year 2500. Checked before anything is
    /// sized from them (they may come from any peer or file).
    pub fn check(&self) -> Result<(), String> {
        let c = &self.camera;
        if !(self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(format!(
                "episode `{}`: {} fps (expected (0, 1000])",
                self.name, self.fps
            ));
        }
        if !(1..=MAX_EPISODE_FRAMES).contains(&self.frames) {
            return Err(format!(
                "episode `{}`: {} frames (expected 1 to {MAX_EPISODE_FRAMES})",
                self.name, self.frames
            ));
        }
        let side = psi_operator::limits::max_image_side();
        if !(1..=side).contains(&u64::from(c.width)) || !(1..=side).contains(&u64::from(c.height)) {
            return Err(format!(
                "episode `{}`: a {}×{} camera (sides 1 to {side}, PSI_MAX_IMAGE_SIDE)",
                self.name, c.width, c.height
            ));
        }
        if ![c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite()) || c.fx <= 0.0 || c.fy <= 0.0 {
            return Err(format!("episode `{}`: camera intrinsics {c:?}", self.name));
        }
        if self.first_stamp_ns > 16_725_225_600_000_000_000 {
            return Err(format!(
                "episode `{}`: first stamp {} ns is after the year 2500",
                self.name, self.first_stamp_ns
            ));
        }
        Ok(())
    }

    /// The stamp of frame `f`.
    pub fn frame_stamp_ns(&self, f: u32) -> u64 {
        self.first_stamp_ns
            .saturating_add((f as f64 * 1e9 / self.fps).round() as u64)
    }

    /// The frame of this episode stamped `ns`, if any (stamps within half a frame match).
    pub fn frame_at(&self, ns: u64) -> Option<u32> {
        if ns.saturating_add((5e8 / self.fps) as u64) <= self.first_stamp_ns {
            return None;
        }
        let f = ((ns as f64 - self.first_stamp_ns as f64) * self.fps / 1e9).round();
        (f >= 0.0 && f < self.frames as f64).then_some(f as u32)
    }

    /// The stamp just after this episode's last frame: where the next episode may start.
    pub fn end_stamp_ns(&self) -> u64 {
        self.frame_stamp_ns(self.frames)
    }

    /// Where a point of the robot base frame appears in this episode's image, in pixel
    /// coordinates ([`CameraModel::project`]); `None` without a camera-to-base transform or
    /// for a point behind the camera.
    pub fn project_base_point(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let q = self.camera_to_base_isometry()?.inverse() * nalgebra::Point3::from(p);
        self.camera.project([q.x, q.y, q.z])
    }

    /// The goal point: the episode's own, or for pick-and-place, the paper's definition — the
    /// object's final centre (`final_centre`, base frame, e.g. the tracked trajectory's last
    /// pose) seen in the first image.
    pub fn goal_or_final_centre(&self, final_centre: Option<[f64; 3]>) -> Result<[f64; 2], String> {
        if let Some(g) = self.goal_point_px {
            return Ok(g);
        }
        let task = self.task.as_deref().unwrap_or("unknown");
        if task != "pick-place" {
            return Err(format!(
                "episode `{}` ({task}) has no goal point: give one (`goal_point_px`); only \
                 pick-and-place takes the object's final centre",
                self.name
            ));
        }
        final_centre
            .and_then(|p| self.project_base_point(p))
            .ok_or_else(|| {
                format!(
                    "episode `{}` has no goal point, and no tracked final centre with a \
                     camera-to-base transform to take it from",
                    self.name
                )
            })
    }

    /// The camera's pose in the robot base frame, if the episode has one (the rotation
    /// re-orthonormalised).
    pub fn camera_to_base_isometry(&self) -> Option<nalgebra::Isometry3<f64>> {
        let c = self.camera_to_base?;
        let m = nalgebra::Matrix4::from_fn(|i, j| c[i][j]);
        let r = nalgebra::Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
        Some(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        ))
    }
}

/// A rigid transform: rotation (row-major 3×3) and translation in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    pub rotation: [f64; 9],
    pub translation: [f64; 3],
}

impl Pose {
    /// As a nalgebra isometry (the rotation re-orthonormalised through a quaternion).
    pub fn to_isometry(&self) -> nalgebra::Isometry3<f64> {
        use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
        let r = Rotation3::from_matrix(&Matrix3::from_row_slice(&self.rotation));
        Isometry3::from_parts(
            Translation3::new(
                self.translation[0],
                self.translation[1],
                self.translation[2],
            ),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// From a nalgebra isometry.
    pub fn from_isometry(p: &nalgebra::Isometry3<f64>) -> Pose {
        let r = p.rotation.to_rotation_matrix();
        Pose {
            rotation: std::array::from_fn(|k| r[(k / 3, k % 3)]),
            translation: std::array::from_fn(|k| p.translation.vector[k]),
        }
    }
}

/// A static object of the scene, as a box, in the robot base frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneObstacle {
    pub name: String,
    /// The box's centre and orientation (robot base frame).
    pub pose: Pose,
    pub half_extents_m: [f64; 3],
    /// The task's target (goal disc, bowl, pot, board): the held object may touch it (it is
    /// put on, poured over, dipped into, drawn on); the arm may not.
    #[serde(default)]
    pub target: bool,
}

/// The ground truth of one episode: the manipulated object's pose in the camera frame per
/// frame (`None` where the source has none), and the scene's other objects where known.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GroundTruth {
    pub episode: u32,
    pub name: String,
    pub object_to_camera: Vec<Option<Pose>>,
    #[serde(default)]
    pub obstacles: Vec<SceneObstacle>,
}

crate::json_payload!(GroundTruth, "psi.msgs.GroundTruth");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_map_back_to_their_index_by_stamp() {
        let info = EpisodeInfo {
            episode: 0,
            name: "e".into(),
            task: None,
            object: None,
            mesh: None,
            fps: 30.0,
            frames: 90,
            first_stamp_ns: 5_000_000_000,
            camera: CameraModel {
                width: 640,
                height: 480,
                fx: 390.0,
                fy: 390.0,
                cx: 320.0,
                cy: 240.0,
            },
            goal_point_px: None,
            camera_to_base: None,
            mask_frames: vec![0],
            hard_case: None,
            variant: None,
        };
        for f in [0, 1, 29, 89] {
            assert_eq!(info.frame_at(info.frame_stamp_ns(f)), Some(f));
        }
        assert_eq!(info.frame_at(info.end_stamp_ns()), None);
        assert_eq!(info.frame_at(4_000_000_000), None);
    }

    #[test]
    fn a_pick_and_place_goal_is_the_final_centre_seen_in_the_first_image() {
        // A camera 1 m above the base origin looking straight down (x right, y back).
        let mut info = EpisodeInfo {
            episode: 0,
            name: "bag".into(),
            task: Some("pick-place".into()),
            object: None,
            mesh: None,
            fps: 30.0,
            frames: 10,
            first_stamp_ns: 0,
            camera: CameraModel {
                width: 640,
                height: 480,
                fx: 400.0,
                fy: 400.0,
                cx: 320.5,
                cy: 240.5,
            },
            goal_point_px: None,
            camera_to_base: Some([
                [1.0, 0.0, 0.0, 0.0],
                [0.0, -1.0, 0.0, 0.0],
                [0.0, 0.0, -1.0, 1.0],
                [0.0, 0.0, 0.0, 1.0],
            ]),
            mask_frames: vec![],
            hard_case: None,
            variant: None,
        };
        // 0.1 m along base x, 0.2 m along base y, on the table: 1 m from the camera.
        let g = info.goal_or_final_centre(Some([0.1, 0.2, 0.0])).unwrap();
        assert!(
            (g[0] - 360.5).abs() < 1e-9 && (g[1] - 160.5).abs() < 1e-9,
            "{g:?}"
        );
        assert!(info.goal_or_final_centre(None).is_err());
        info.goal_point_px = Some([1.0, 2.0]);
        assert_eq!(info.goal_or_final_centre(None), Ok([1.0, 2.0]));
        info.goal_point_px = None;
        info.task = Some("pour".into());
        let e = info
            .goal_or_final_centre(Some([0.1, 0.2, 0.0]))
            .unwrap_err();
        assert!(e.contains("pour") && e.contains("goal_point_px"), "{e}");
    }
}
