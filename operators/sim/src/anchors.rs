//! Anchor grasps (paper §3.3): K grasps around the object centre u, from the four cardinal
//! directions of the robot base at each elevation (K = 4 × 2 = 8 at 10° and 50°).

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The grid of anchor grasps.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AnchorGrid {
    /// Approach directions around the vertical, evenly spaced from the base's +x (4:
    /// the cardinal directions).
    pub directions: usize,
    /// Elevations of the approach above the horizontal, degrees.
    pub elevations_deg: Vec<f64>,
    /// Pre-grasp stand-off along the approach, metres.
    pub pregrasp_m: f64,
}

impl Default for AnchorGrid {
    fn default() -> Self {
        AnchorGrid {
            directions: 4,
            elevations_deg: vec![10.0, 50.0],
            pregrasp_m: 0.10,
        }
    }
}

/// One anchor grasp: where the TCP goes, in the robot base frame at the trajectory's first
/// frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnchorGrasp {
    pub index: usize,
    pub azimuth_rad: f64,
    pub elevation_rad: f64,
    /// TCP pose at the grasp: at u, z (approach) pointing into the object, y (the fingers'
    /// closing axis, as the vendors' TCP frames have it) horizontal.
    pub grasp: Isometry3<f64>,
    /// The same, backed off along the approach.
    pub pregrasp: Isometry3<f64>,
}

impl AnchorGrid {
    pub fn len(&self) -> usize {
        self.directions * self.elevations_deg.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The anchor grasps around `u` (base frame), ordered elevation-major.
    pub fn grasps(&self, u: &Point3<f64>) -> Vec<AnchorGrasp> {
        let mut out = Vec::with_capacity(self.len());
        for &el_deg in &self.elevations_deg {
            let el = el_deg.to_radians();
            for d in 0..self.directions {
                let az = d as f64 / self.directions as f64 * std::f64::consts::TAU;
                // The gripper sits on the side `from` of the object and moves along `approach`.
                let from = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let z = -from;
                let y = Vector3::z()
                    .cross(&z)
                    .try_normalize(1e-9)
                    .unwrap_or(Vector3::y());
                let x = y.cross(&z);
                let rotation =
                    UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[
                        x, y, z,
                    ]));
                let grasp = Isometry3::from_parts(Translation3::from(u.coords), rotation);
                let pregrasp = Isometry3::from_parts(
                    Translation3::from(u.coords + from * self.pregrasp_m),
                    rotation,
                );
                out.push(AnchorGrasp {
                    index: out.len(),
                    azimuth_rad: az,
                    elevation_rad: el,
                    grasp,
                    pregrasp,
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_anchors_point_at_the_centre_from_four_sides_and_two_elevations() {
        let u = Point3::new(0.5, 0.1, 0.08);
        let a = AnchorGrid::default().grasps(&u);
        assert_eq!(a.len(), 8);
        for g in &a {
            assert!((g.grasp.translation.vector - u.coords).norm() < 1e-12);
            let approach = g.grasp.rotation * Vector3::z();
            // Pre-grasp behind the grasp along the approach.
            let back = (g.grasp.translation.vector - g.pregrasp.translation.vector).normalize();
            assert!((back - approach).norm() < 1e-9);
            assert!(
                (approach.z + g.elevation_rad.sin()).abs() < 1e-9,
                "descends at the elevation"
            );
            let closing = g.grasp.rotation * Vector3::y();
            assert!(closing.z.abs() < 1e-9, "fingers close horizontally");
            let r = g.grasp.rotation.to_rotation_matrix();
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-9, "a rotation");
        }
        let el: Vec<f64> = a
            .iter()
            .map(|g| g.elevation_rad.to_degrees().round())
            .collect();
        assert_eq!(el, [10.0, 10.0, 10.0, 10.0, 50.0, 50.0, 50.0, 50.0]);
        let denser = AnchorGrid {
            directions: 8,
            elevations_deg: vec![10.0, 30.0, 50.0],
            ..Default::default()
        };
        assert_eq!(denser.grasps(&u).len(), 24);
    }
}
