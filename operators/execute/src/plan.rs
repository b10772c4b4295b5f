//! From the policy's prediction to what the arm runs (paper §3.5): the predicted object
//! trajectory back in the robot base frame around u, and the end-effector targets = object
//! pose × the grasp transform. Also the object's first-frame point cloud the grasp
//! generators look at.

use nalgebra::{Isometry3, Point3};
use psi_msgs::{CameraModel, EpisodeInfo, PolicyPrediction, SceneObstacle};
use serde::{Deserialize, Serialize};

use crate::grasps::GraspCandidate;

/// One grasp and the object motion to perform with it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MotionPlan {
    pub name: String,
    pub task: Option<String>,
    /// Object poses (base frame), frame 0 first, at `fps`.
    pub object: Vec<Isometry3<f64>>,
    pub fps: f64,
    pub grasp: GraspCandidate,
    /// The object's collision size (an upright cylinder in its frame).
    pub object_radius_m: f64,
    pub object_height_m: f64,
    /// Known obstacles (base frame); a real arm's world needs none here.
    pub obstacles: Vec<SceneObstacle>,
}

impl MotionPlan {
    /// The plan of a prediction: the object starts at u with the base's axes (the
    /// convention of the trajectories the policy learnt from), and the 16 waypoints are
    /// spread evenly over `duration_s`.
    pub fn from_prediction(
        p: &PolicyPrediction,
        centre: &Point3<f64>,
        duration_s: f64,
        grasp: GraspCandidate,
    ) -> MotionPlan {
        let start = Isometry3::translation(centre.x, centre.y, centre.z);
        let object = p.object_poses(&start);
        let fps = p.waypoints.len().max(1) as f64 / duration_s.max(1e-3);
        MotionPlan {
            name: p.name.clone(),
            task: p.task.clone(),
            object,
            fps,
            grasp,
            object_radius_m: 0.03,
            object_height_m: 0.12,
            obstacles: Vec::new(),
        }
    }

    pub fn duration_s(&self) -> f64 {
        self.object.len().saturating_sub(1) as f64 / self.fps
    }

    /// The grasp transform G = object₀⁻¹ · TCP at the grasp (fixed once grasped).
    pub fn grasp_transform(&self) -> Isometry3<f64> {
        self.object[0].inverse() * self.grasp.grasp
    }

    /// The end-effector (TCP) targets, one per object pose: object pose × G.
    pub fn tcp_targets(&self) -> Vec<Isometry3<f64>> {
        let g = self.grasp_transform();
        self.object.iter().map(|o| o * g).collect()
    }
}

/// The camera's pose in the base frame of an episode, if it has one.
pub fn camera_to_base(info: &EpisodeInfo) -> Option<Isometry3<f64>> {
    info.camera_to_base_isometry()
}

/// The object's points (base frame) from a depth image in millimetres (`16UC1`, little
/// endian) and a mask of the same size; pixels without depth are skipped.
pub fn object_cloud(
    info: &EpisodeInfo,
    depth_le: &[u8],
    mask: &[u8],
    width: u32,
    height: u32,
) -> Result<Vec<Point3<f64>>, String> {
    let (w, h) = (width as usize, height as usize);
    if depth_le.len() != w * h * 2 || mask.len() != w * h {
        return Err(format!(
            "episode `{}`: a {w}×{h} depth of {} bytes and mask of {} bytes",
            info.name,
            depth_le.len(),
            mask.len()
        ));
    }
    let c2b = camera_to_base(info)
        .ok_or_else(|| format!("episode `{}` has no camera-to-base transform", info.name))?;
    // The intrinsics are for the camera's own resolution; scale them to this image's.
    let CameraModel { fx, fy, cx, cy, .. } = info.camera.scaled(width, height);
    let mut out = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if mask[i] == 0 {
                continue;
            }
            let z = u16::from_le_bytes([depth_le[2 * i], depth_le[2 * i + 1]]) as f64 / 1000.0;
            if z <= 0.0 {
                continue;
            }
            let p = Point3::new((u as f64 - cx) / fx * z, (v as f64 - cy) / fy * z, z);
            out.push(c2b * p);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    #[test]
    fn tcp_targets_carry_the_grasp_along_the_object_motion() {
        let pred = PolicyPrediction {
            episode: 0,
            name: "e".into(),
            task: None,
            waypoints: (1..=16)
                .map(|i| [0.0, 0.0, 0.05 * i as f32, 0.01 * i as f32, 0.0, 0.02])
                .collect(),
            grasp_probabilities: vec![0.5; 8],
            policy: None,
        };
        let u = Point3::new(0.5, 0.0, 0.1);
        let grasp = Isometry3::new(Vector3::new(0.45, 0.0, 0.12), Vector3::new(0.0, 1.2, 0.0));
        let plan = MotionPlan::from_prediction(
            &pred,
            &u,
            4.0,
            GraspCandidate {
                grasp,
                pregrasp: grasp,
                source: "t".into(),
            },
        );
        assert_eq!(plan.object.len(), 17);
        assert!((plan.duration_s() - 4.0).abs() < 1e-9);
        let t = plan.tcp_targets();
        assert!((t[0].translation.vector - grasp.translation.vector).norm() < 1e-12);
        // The TCP stays fixed in the object frame.
        for (o, t) in plan.object.iter().zip(&t) {
            let rel = o.inverse() * t;
            let g = plan.grasp_transform();
            assert!((rel.translation.vector - g.translation.vector).norm() < 1e-9);
            assert!(rel.rotation.angle_to(&g.rotation) < 1e-9);
        }
        assert!((plan.object[16].translation.vector - Vector3::new(0.66, 0.0, 0.12)).norm() < 1e-6);
    }
}
