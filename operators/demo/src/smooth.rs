use psi_msgs::PositionTrack;
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, PortSpec, Shape,
};
use serde::Deserialize;

#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SmoothConfig {
    /// Spectral density of the white-acceleration process noise, as its square root
    /// (m/s²·√s): how hard the object may accelerate between frames.
    pub accel_noise: f64,
    /// Observation noise, meters.
    pub meas_noise_m: f64,
    /// Observations further than this many σ from the prediction are ignored as outliers.
    pub gate_sigma: f64,
}

impl Default for SmoothConfig {
    fn default() -> Self {
        SmoothConfig {
            accel_noise: 0.6,
            meas_noise_m: 0.004,
            gate_sigma: 2.5,
        }
    }
}

/// `demo.smooth`: Kalman filter + RTS smoother per track.
pub struct Smooth;

impl OperatorDef for Smooth {
    const NAME: &'static str = "demo.smooth";
    const SUMMARY: &'static str =
        "constant-velocity Kalman/RTS smoother with outlier gating, per track";
    const SHAPE: Shape = Shape::Operator;
    type Config = SmoothConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PositionTrack>("tracks", "observed tracks")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PositionTrack>("tracks", "smoothed tracks")]
    }
    fn check(c: &SmoothConfig) -> Result<(), String> {
        if !(c.accel_noise > 0.0 && c.meas_noise_m > 0.0 && c.gate_sigma > 0.0) {
            return Err("`accel_noise`, `meas_noise_m` and `gate_sigma` must be positive".into());
        }
        Ok(())
    }
    fn build(c: &SmoothConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(SmoothOp { config: c.clone() })))
    }
}

struct SmoothOp {
    config: SmoothConfig,
}

impl Operator for SmoothOp {
    fn on_message(&mut self, _: &str, msg: &Message, ctx: &mut Context) -> Result<(), BoxError> {
        let track: PositionTrack = msg.decode()?;
        let smoothed = smooth_track(&track, &self.config)?;
        ctx.send("tracks", &smoothed)?;
        ctx.progress_add(1, 0);
        Ok(())
    }
}

/// Smooth one track (each axis independently; the model is the same for all three).
pub fn smooth_track(track: &PositionTrack, c: &SmoothConfig) -> Result<PositionTrack, BoxError> {
    let n = track.positions.len();
    if n == 0 || track.stamps_s.len() != n {
        return Err(format!(
            "track of episode {} has {} positions and {} stamps",
            track.episode,
            n,
            track.stamps_s.len()
        )
        .into());
    }
    let mut out = track.clone();
    out.method = "smoothed".into();
    // The gate uses all three axes at once: an outlier frame is dropped on every axis.
    let axes: Vec<Vec<f64>> = (0..3)
        .map(|i| track.positions.iter().map(|p| p[i]).collect())
        .collect();
    // Forward pass: predict, gate on the joint innovation, update.
    let r = c.meas_noise_m * c.meas_noise_m;
    let q = c.accel_noise * c.accel_noise;
    // Start from the median of the first frames, so an outlier in frame 0 cannot anchor the track.
    let mut states: Vec<Kf> = axes
        .iter()
        .map(|a| Kf::new(median(&a[..a.len().min(5)]), r))
        .collect();
    let mut history: Vec<Vec<(Kf, Kf)>> = (0..3).map(|_| Vec::with_capacity(n)).collect(); // (predicted, filtered)
    for k in 0..n {
        let dt = if k == 0 {
            0.0
        } else {
            track.stamps_s[k] - track.stamps_s[k - 1]
        };
        let predicted: Vec<Kf> = states.iter().map(|s| s.predict(dt, q)).collect();
        let d2: f64 = (0..3)
            .map(|i| predicted[i].innovation_sq(axes[i][k], r))
            .sum();
        // A χ² gate with 3 degrees of freedom, scaled like a per-axis σ gate.
        let ok = d2 <= 3.0 * c.gate_sigma * c.gate_sigma;
        for i in 0..3 {
            let f = if ok {
                predicted[i].update(axes[i][k], r)
            } else {
                predicted[i]
            };
            history[i].push((predicted[i], f));
            states[i] = f;
        }
    }
    // Backward (RTS) pass.
    for i in 0..3 {
        let h = &history[i];
        let mut smoothed = vec![h[n - 1].1; n];
        for k in (0..n - 1).rev() {
            let dt = track.stamps_s[k + 1] - track.stamps_s[k];
            smoothed[k] = Kf::rts(h[k].1, h[k + 1].0, smoothed[k + 1], dt);
        }
        for k in 0..n {
            out.positions[k][i] = smoothed[k].x[0];
        }
    }
    Ok(out)
}

/// Position/velocity state with its 2×2 covariance.
#[derive(Clone, Copy, Debug)]
struct Kf {
    x: [f64; 2],
    p: [[f64; 2]; 2],
}

impl Kf {
    fn new(z: f64, r: f64) -> Kf {
        Kf {
            x: [z, 0.0],
            p: [[r, 0.0], [0.0, 1.0]],
        }
    }

    fn predict(&self, dt: f64, q: f64) -> Kf {
        let [x, v] = self.x;
        let p = self.p;
        // F P Fᵀ + Q, F = [[1, dt], [0, 1]], Q from white acceleration.
        let p00 = p[0][0] + dt * (p[1][0] + p[0][1]) + dt * dt * p[1][1] + q * dt.powi(3) / 3.0;
        let p01 = p[0][1] + dt * p[1][1] + q * dt * dt / 2.0;
        let p11 = p[1][1] + q * dt;
        Kf {
            x: [x + dt * v, v],
            p: [[p00, p01], [p01, p11]],
        }
    }

    fn innovation_sq(&self, z: f64, r: f64) -> f64 {
        let y = z - self.x[0];
        y * y / (self.p[0][0] + r)
    }

    fn update(&self, z: f64, r: f64) -> Kf {
        let s = self.p[0][0] + r;
        let k = [self.p[0][0] / s, self.p[1][0] / s];
        let y = z - self.x[0];
        let p = self.p;
        Kf {
            x: [self.x[0] + k[0] * y, self.x[1] + k[1] * y],
            p: [
                [(1.0 - k[0]) * p[0][0], (1.0 - k[0]) * p[0][1]],
                [p[1][0] - k[1] * p[0][0], p[1][1] - k[1] * p[0][1]],
            ],
        }
    }

    /// One RTS step: filtered at k, predicted at k+1, smoothed at k+1 → smoothed at k.
    fn rts(f: Kf, pred: Kf, next: Kf, dt: f64) -> Kf {
        // C = P_f Fᵀ P_pred⁻¹
        let pf = f.p;
        let pft = [
            [pf[0][0] + dt * pf[0][1], pf[0][1]],
            [pf[1][0] + dt * pf[1][1], pf[1][1]],
        ];
        let pp = pred.p;
        let det = pp[0][0] * pp[1][1] - pp[0][1] * pp[1][0];
        let inv = [
            [pp[1][1] / det, -pp[0][1] / det],
            [-pp[1][0] / det, pp[0][0] / det],
        ];
        let c = mul(pft, inv);
        let dx = [next.x[0] - pred.x[0], next.x[1] - pred.x[1]];
        let x = [
            f.x[0] + c[0][0] * dx[0] + c[0][1] * dx[1],
            f.x[1] + c[1][0] * dx[0] + c[1][1] * dx[1],
        ];
        let dp = [
            [next.p[0][0] - pp[0][0], next.p[0][1] - pp[0][1]],
            [next.p[1][0] - pp[1][0], next.p[1][1] - pp[1][1]],
        ];
        let cdp = mul(mul(c, dp), [[c[0][0], c[1][0]], [c[0][1], c[1][1]]]);
        Kf {
            x,
            p: [
                [pf[0][0] + cdp[0][0], pf[0][1] + cdp[0][1]],
                [pf[1][0] + cdp[1][0], pf[1][1] + cdp[1][1]],
            ],
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn mul(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [
        [
            a[0][0] * b[0][0] + a[0][1] * b[1][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1],
        ],
        [
            a[1][0] * b[0][0] + a[1][1] * b[1][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1],
        ],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracks::{TracksConfig, synthesize};

    #[test]
    fn smoothing_beats_the_raw_observations() {
        let c = TracksConfig::default();
        for e in 0..4 {
            let t = synthesize(&c, e);
            let s = smooth_track(&t, &SmoothConfig::default()).unwrap();
            let (raw, sm) = (t.rmse().unwrap(), s.rmse().unwrap());
            eprintln!("episode {e}: raw {raw} smoothed {sm}");
            assert!(sm < 0.6 * raw, "episode {e}: raw {raw} smoothed {sm}");
        }
    }

    #[test]
    fn empty_track_is_an_error() {
        let mut t = synthesize(&TracksConfig::default(), 0);
        t.positions.clear();
        assert!(smooth_track(&t, &SmoothConfig::default()).is_err());
    }
}
