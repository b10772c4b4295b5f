use psi_msgs::PositionTrack;
use psi_operator::{BoxError, BuildInfo, Context, Instance, OperatorDef, PortSpec, Shape, Source};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;

#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TracksConfig {
    /// Number of episodes (one track each).
    pub episodes: u32,
    /// Frames per episode.
    pub frames: u32,
    pub fps: f64,
    /// Standard deviation of the observation noise per axis, meters.
    pub noise_m: f64,
    /// Fraction of frames with a gross error (σ = 5 cm).
    pub outlier_rate: f64,
    pub seed: u64,
}

impl Default for TracksConfig {
    fn default() -> Self {
        TracksConfig {
            episodes: 8,
            frames: 120,
            fps: 30.0,
            noise_m: 0.004,
            outlier_rate: 0.03,
            seed: 7,
        }
    }
}

/// `demo.tracks`: synthetic observed object tracks with ground truth.
pub struct Tracks;

impl OperatorDef for Tracks {
    const NAME: &'static str = "demo.tracks";
    const SUMMARY: &'static str =
        "synthetic pick-and-place object tracks, noisy, with ground truth";
    const SHAPE: Shape = Shape::Source;
    type Config = TracksConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<PositionTrack>(
            "tracks",
            "one observed track per episode",
        )]
    }
    fn check(c: &TracksConfig) -> Result<(), String> {
        if c.frames < 2 {
            return Err("`frames` must be at least 2".into());
        }
        if !(c.fps > 0.0) {
            return Err("`fps` must be positive".into());
        }
        if !(c.noise_m >= 0.0) || !(0.0..=1.0).contains(&c.outlier_rate) {
            return Err("`noise_m` must be ≥ 0 and `outlier_rate` within [0, 1]".into());
        }
        Ok(())
    }
    fn build(c: &TracksConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Source(Box::new(TracksSource {
            config: c.clone(),
        })))
    }
}

struct TracksSource {
    config: TracksConfig,
}

impl Source for TracksSource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let n = self.config.episodes as u64;
        for e in 0..self.config.episodes {
            if ctx.stopping() {
                break;
            }
            ctx.send("tracks", &synthesize(&self.config, e))?;
            ctx.progress(e as u64 + 1, n);
        }
        Ok(())
    }
}

fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// The observed track of episode `episode`: deterministic in (seed, episode).
pub fn synthesize(c: &TracksConfig, episode: u32) -> PositionTrack {
    let mut rng =
        ChaCha8Rng::seed_from_u64(c.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ episode as u64);
    let start = [
        rng.random_range(-0.25..0.25),
        rng.random_range(0.35..0.55),
        0.05,
    ];
    let goal = [
        rng.random_range(-0.25..0.25),
        rng.random_range(0.35..0.55),
        0.05,
    ];
    let lift = rng.random_range(0.10..0.25);
    let lifted = |p: [f64; 3]| [p[0], p[1], p[2] + lift];
    let noise = Normal::new(0.0, c.noise_m.max(0.0)).expect("finite std");
    let gross = Normal::new(0.0, 0.05).expect("finite std");
    let mut track = PositionTrack {
        episode,
        method: "observed".into(),
        stamps_s: Vec::with_capacity(c.frames as usize),
        positions: Vec::with_capacity(c.frames as usize),
        truth: Vec::with_capacity(c.frames as usize),
    };
    for f in 0..c.frames {
        let u = f as f64 / (c.frames - 1) as f64;
        let (a, b, s) = if u < 0.25 {
            (start, lifted(start), min_jerk(u / 0.25))
        } else if u < 0.75 {
            (lifted(start), lifted(goal), min_jerk((u - 0.25) / 0.5))
        } else {
            (lifted(goal), goal, min_jerk((u - 0.75) / 0.25))
        };
        let truth: [f64; 3] = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s);
        let outlier = rng.random::<f64>() < c.outlier_rate;
        let observed: [f64; 3] = std::array::from_fn(|i| {
            truth[i] + noise.sample(&mut rng) + if outlier { gross.sample(&mut rng) } else { 0.0 }
        });
        track.stamps_s.push(f as f64 / c.fps);
        track.positions.push(observed);
        track.truth.push(truth);
    }
    track
}
