//! How close predicted trajectories are to the demonstrated ones, beside the simplest
//! baseline: the mean training trajectory (what a policy that ignores its input would say).

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use crate::dataset::Dataset;
use crate::infer::Predictor;
use crate::net::WAYPOINTS;

/// Mean waypoint errors over a set of samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct WaypointError {
    /// Mean distance between predicted and demonstrated waypoint positions, metres.
    pub translation_m: f64,
    /// Mean angle between predicted and demonstrated waypoint rotations, degrees.
    pub rotation_deg: f64,
    /// The training loss's own measure: MSE over the 16 × 6 values.
    pub mse: f64,
}

/// The policy and the mean-trajectory baseline on held-out samples.
#[derive(Clone, Debug, Serialize)]
pub struct HeldOut {
    pub samples: usize,
    pub policy: WaypointError,
    pub mean_trajectory: WaypointError,
    /// Grasp labels predicted right (probability ≥ 0.5 ↔ success), share of all pairs.
    pub grasp_accuracy: f64,
}

fn rot(w: &[f32; 6]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::new(w[0] as f64, w[1] as f64, w[2] as f64))
}

/// Error of `pred` against `truth`, per waypoint averaged.
pub fn waypoint_error(
    pred: &[[f32; 6]; WAYPOINTS],
    truth: &[[f32; 6]; WAYPOINTS],
) -> WaypointError {
    let mut e = WaypointError::default();
    for (p, t) in pred.iter().zip(truth) {
        e.translation_m +=
            ((p[3] - t[3]).powi(2) + (p[4] - t[4]).powi(2) + (p[5] - t[5]).powi(2)).sqrt() as f64;
        e.rotation_deg += rot(p).angle_to(&rot(t)).to_degrees();
        e.mse += p
            .iter()
            .zip(t)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>();
    }
    let n = WAYPOINTS as f64;
    WaypointError {
        translation_m: e.translation_m / n,
        rotation_deg: e.rotation_deg / n,
        mse: e.mse / (n * 6.0),
    }
}

fn mean(errors: &[WaypointError]) -> WaypointError {
    let n = errors.len().max(1) as f64;
    WaypointError {
        translation_m: errors.iter().map(|e| e.translation_m).sum::<f64>() / n,
        rotation_deg: errors.iter().map(|e| e.rotation_deg).sum::<f64>() / n,
        mse: errors.iter().map(|e| e.mse).sum::<f64>() / n,
    }
}

/// The mean of the training trajectories, value by value.
pub fn mean_trajectory(train: &Dataset) -> [[f32; 6]; WAYPOINTS] {
    let n = train.samples.len().max(1) as f32;
    std::array::from_fn(|i| {
        std::array::from_fn(|k| {
            train
                .samples
                .iter()
                .map(|s| s.trajectory[i][k])
                .sum::<f32>()
                / n
        })
    })
}

/// Evaluate `predictor` on `test`, beside the mean trajectory of `train`.
pub fn held_out(
    predictor: &Predictor,
    train: &Dataset,
    test: &Dataset,
) -> Result<HeldOut, crate::ImitateError> {
    let baseline = mean_trajectory(train);
    let (mut pe, mut be) = (Vec::new(), Vec::new());
    let (mut right, mut pairs) = (0usize, 0usize);
    for s in &test.samples {
        let (w, h) = (test.width as u32, test.height as u32);
        let p = predictor.predict(
            &s.image,
            &s.mask,
            w,
            h,
            [s.goal[0] * w as f32, s.goal[1] * h as f32],
        )?;
        pe.push(waypoint_error(&p.waypoints, &s.trajectory));
        be.push(waypoint_error(&baseline, &s.trajectory));
        for (prob, label) in p.grasp_probabilities.iter().zip(&s.grasp) {
            right += ((*prob >= 0.5) == (*label >= 0.5)) as usize;
            pairs += 1;
        }
    }
    Ok(HeldOut {
        samples: test.samples.len(),
        policy: mean(&pe),
        mean_trajectory: mean(&be),
        grasp_accuracy: right as f64 / pairs.max(1) as f64,
    })
}
