//! Tracking accuracy against ground truth (synthetic episodes, annotated datasets).
//!
//! Both trajectories are compared in the tracker's convention: the motion since frame 0 of
//! the material point at u. The ground truth's motion is G_t G_0⁻¹ (G: object → camera).
//!
//! - centre error: ‖P_t u − G_t G_0⁻¹ u‖ per frame; ATE = its RMS over frames (for an object
//!   symmetric about an axis through its frame's origin, u's foot on that axis stands in for
//!   u: a turn about the axis moves u unobservably);
//! - rotation error: the angle of (P_t⁻¹ G_t G_0⁻¹)'s rotation, or for objects symmetric about
//!   their axis (bottle, can), the angle between the tracked and true axis directions, since
//!   the turn about the axis is unobservable;
//! - RPE: RMS of the frame-to-frame motion's errors (centre displacement, rotation angle);
//! - gross: a trajectory whose centre error ever exceeds `gross_center_m` (5 cm) or whose
//!   rotation error ever exceeds `gross_rotation_deg` (30°): one the Simulate step should
//!   discard.

use nalgebra::{Isometry3, Point3, Vector3};

/// Thresholds for a grossly wrong trajectory.
pub const GROSS_CENTER_M: f64 = 0.05;
pub const GROSS_ROTATION_DEG: f64 = 30.0;

/// One trajectory's errors.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TrajectoryError {
    pub frames: usize,
    /// Centre error per frame, metres.
    pub center_m: Vec<f64>,
    /// Rotation (or axis) error per frame, degrees.
    pub rotation_deg: Vec<f64>,
    pub ate_m: f64,
    pub rpe_translation_m: f64,
    pub rpe_rotation_deg: f64,
    pub gross: bool,
}

/// Compare tracked motions `p` (since frame 0) with ground-truth poses `g` (object →
/// camera), about the centre `u`. `axis` is the symmetry axis in the object frame, if any.
pub fn compare(
    p: &[Isometry3<f64>],
    g: &[Isometry3<f64>],
    u: &Point3<f64>,
    axis: Option<Vector3<f64>>,
) -> TrajectoryError {
    let n = p.len().min(g.len());
    let g0_inv = g[0].inverse();
    // On a symmetric object only the axis is observable: measure at u's foot on the axis.
    let u = &match axis {
        Some(a) => {
            let local = g0_inv * u;
            g[0] * Point3::from(a * local.coords.dot(&a))
        }
        None => *u,
    };
    let truth: Vec<Isometry3<f64>> = g.iter().take(n).map(|gt| gt * g0_inv).collect();
    let mut center_m = Vec::with_capacity(n);
    let mut rotation_deg = Vec::with_capacity(n);
    for t in 0..n {
        center_m.push((p[t] * u - truth[t] * u).norm());
        let angle = match axis {
            Some(a) => {
                let true_axis = g[t].rotation * a;
                let tracked_axis = p[t].rotation * (g[0].rotation * a);
                true_axis.angle(&tracked_axis)
            }
            None => (p[t].rotation.inverse() * truth[t].rotation).angle(),
        };
        rotation_deg.push(angle.to_degrees());
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let (mut rpe_t, mut rpe_r) = (Vec::new(), Vec::new());
    for t in 1..n {
        let c = truth[t - 1] * u;
        let dp = p[t] * p[t - 1].inverse();
        let dg = truth[t] * truth[t - 1].inverse();
        rpe_t.push((dp * c - dg * c).norm());
        rpe_r.push(match axis {
            Some(a) => {
                let a0 = g[t - 1].rotation * a;
                (dp.rotation * a0).angle(&(dg.rotation * a0)).to_degrees()
            }
            None => (dp.rotation.inverse() * dg.rotation).angle().to_degrees(),
        });
    }
    let gross = center_m.iter().any(|&e| e > GROSS_CENTER_M)
        || rotation_deg.iter().any(|&e| e > GROSS_ROTATION_DEG);
    TrajectoryError {
        frames: n,
        ate_m: rms(&center_m),
        rpe_translation_m: rms(&rpe_t),
        rpe_rotation_deg: rms(&rpe_r),
        center_m,
        rotation_deg,
        gross,
    }
}

/// The median of values (0 for none).
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len().is_multiple_of(2) {
        0.5 * (v[m - 1] + v[m])
    } else {
        v[m]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_track_has_no_error_and_an_offset_one_has_its_offset() {
        let g: Vec<Isometry3<f64>> = (0..10)
            .map(|i| {
                Isometry3::new(
                    Vector3::new(0.1, 0.02 * i as f64, 0.7),
                    Vector3::new(0.0, 0.0, 0.05 * i as f64),
                )
            })
            .collect();
        let p: Vec<Isometry3<f64>> = g.iter().map(|gt| gt * g[0].inverse()).collect();
        let u = Point3::new(0.1, 0.0, 0.75);
        let e = compare(&p, &g, &u, None);
        assert!(e.ate_m < 1e-12 && e.rpe_rotation_deg < 1e-9 && !e.gross);
        let shifted: Vec<Isometry3<f64>> = p
            .iter()
            .map(|m| Isometry3::translation(0.0, 0.0, 0.06) * m)
            .collect();
        let e = compare(&shifted, &g, &u, None);
        assert!((e.ate_m - 0.06).abs() < 1e-9 && e.gross);
        // Turning about the symmetry axis costs nothing when the axis is given.
        let spun: Vec<Isometry3<f64>> = g
            .iter()
            .map(|gt| gt * Isometry3::rotation(Vector3::z() * 0.7) * g[0].inverse())
            .collect();
        assert!(
            compare(&spun, &g, &u, Some(Vector3::z()))
                .rotation_deg
                .iter()
                .all(|&d| d < 1e-6)
        );
        assert!(compare(&spun, &g, &u, None).rotation_deg[5] > 30.0);
    }
}
