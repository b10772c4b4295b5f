//! Forward kinematics and the geometric Jacobian.

use nalgebra::{Isometry3, Matrix6xX, Point3, Translation3, UnitQuaternion, Vector3};

use crate::model::{Frame, Robot};

/// The joint frames of a configuration (base frame), one per movable joint, after rotation.
#[derive(Clone, Debug)]
pub struct Kinematics {
    pub joints: Vec<Isometry3<f64>>,
}

impl Robot {
    /// Every joint's frame in the base frame at configuration `q`.
    pub fn forward(&self, q: &[f64]) -> Kinematics {
        let mut joints: Vec<Isometry3<f64>> = Vec::with_capacity(self.joints.len());
        let mut at = Isometry3::identity();
        for (j, &qi) in self.joints.iter().zip(q) {
            at = at * j.origin * UnitQuaternion::from_axis_angle(&j.axis, qi);
            joints.push(at);
        }
        Kinematics { joints }
    }

    /// A frame's pose in the base frame, from the joint frames.
    pub fn frame_pose(&self, k: &Kinematics, frame: &Frame) -> Isometry3<f64> {
        match frame.joint {
            Some(i) => k.joints[i] * frame.offset,
            None => frame.offset,
        }
    }

    /// The flange's pose in the base frame at `q`.
    pub fn flange_pose(&self, q: &[f64]) -> Isometry3<f64> {
        self.frame_pose(&self.forward(q), &self.flange)
    }

    /// The TCP's pose in the base frame at `q`.
    pub fn tcp_pose(&self, q: &[f64]) -> Isometry3<f64> {
        self.frame_pose(&self.forward(q), &self.tcp)
    }

    /// Each link's pose in the base frame.
    pub fn link_poses(&self, k: &Kinematics) -> Vec<Isometry3<f64>> {
        self.links
            .iter()
            .map(|l| {
                self.frame_pose(
                    k,
                    &Frame {
                        joint: l.joint,
                        offset: l.offset,
                    },
                )
            })
            .collect()
    }

    /// The geometric Jacobian at the point `p` (base frame) moving with the last joint: rows
    /// are linear velocity (3) then angular velocity (3), both in the base frame.
    pub fn jacobian_at(&self, k: &Kinematics, p: &Point3<f64>) -> Matrix6xX<f64> {
        let mut jac = Matrix6xX::zeros(self.joints.len());
        for (i, (j, frame)) in self.joints.iter().zip(&k.joints).enumerate() {
            let z = frame.rotation * j.axis.into_inner();
            let o = frame.translation.vector;
            let v = z.cross(&(p.coords - o));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        jac
    }

    /// The TCP pose and its Jacobian at `q`.
    pub fn tcp_jacobian(&self, q: &[f64]) -> (Isometry3<f64>, Matrix6xX<f64>) {
        let k = self.forward(q);
        let tcp = self.frame_pose(&k, &self.tcp);
        let jac = self.jacobian_at(&k, &Point3::from(tcp.translation.vector));
        (tcp, jac)
    }
}

/// The 6-vector taking pose `from` to pose `to`: translation difference, then the rotation
/// vector of `to · from⁻¹` (both in the base frame).
pub fn pose_error(from: &Isometry3<f64>, to: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let dp = to.translation.vector - from.translation.vector;
    let dr = (to.rotation * from.rotation.inverse()).scaled_axis();
    (dp, dr)
}

/// A pose from position and a (w, x, y, z) quaternion.
pub fn pose_from(p: [f64; 3], wxyz: [f64; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            wxyz[0], wxyz[1], wxyz[2], wxyz[3],
        )),
    )
}
