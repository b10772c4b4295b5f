//! The policy's output (Imitate → Execute), and the waypoint convention both sides share.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The policy's output for one observation (operator `imitate.policy`).
///
/// Waypoint i (0-based) is the object's pose at (i + 1)/16 of the motion, relative to frame 0
/// with the robot base's axes: `[rx, ry, rz, x, y, z]` = (rotation vector of R_i R_0ᵀ,
/// p_i − u). [`PolicyPrediction::object_poses`] turns it back into base-frame poses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PolicyPrediction {
    pub episode: u32,
    pub name: String,
    pub task: Option<String>,
    /// 16 × (rotation vector rad, translation m), relative to frame 0, base-frame axes.
    pub waypoints: Vec<[f32; 6]>,
    /// K grasp-success probabilities, one per anchor grasp.
    pub grasp_probabilities: Vec<f32>,
    /// The policy that predicted it, when several run in one graph (`imitate.predict`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<String>,
}

crate::json_payload!(PolicyPrediction, "psi.msgs.PolicyPrediction");

/// Waypoints back to base-frame object poses, given the object's pose at frame 0 (`start`,
/// whose translation is u): pose_i = (ΔR_i R_0, u + Δp_i). `start` itself is not included.
pub fn poses_from_waypoints(waypoints: &[[f32; 6]], start: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
    waypoints
        .iter()
        .map(|w| {
            let dr = UnitQuaternion::from_scaled_axis(Vector3::new(
                w[0] as f64,
                w[1] as f64,
                w[2] as f64,
            ));
            let p = start.translation.vector + Vector3::new(w[3] as f64, w[4] as f64, w[5] as f64);
            Isometry3::from_parts(Translation3::from(p), dr * start.rotation)
        })
        .collect()
}

impl PolicyPrediction {
    /// The predicted object poses (base frame), frame 0 (`start`) first.
    pub fn object_poses(&self, start: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let mut out = vec![*start];
        out.extend(poses_from_waypoints(&self.waypoints, start));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_are_relative_to_the_start_with_base_axes() {
        let start = Isometry3::new(Vector3::new(0.5, 0.1, 0.1), Vector3::new(0.0, 0.0, 0.3));
        let p = PolicyPrediction {
            episode: 0,
            name: "e".into(),
            task: None,
            waypoints: vec![[0.0, 0.2, 0.0, 0.1, 0.0, 0.05]],
            grasp_probabilities: vec![],
            policy: None,
        };
        let poses = p.object_poses(&start);
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[0], start);
        assert!((poses[1].translation.vector - Vector3::new(0.6, 0.1, 0.15)).norm() < 1e-6);
        let rel = poses[1].rotation * start.rotation.inverse();
        assert!((rel.scaled_axis() - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-6);
    }
}
