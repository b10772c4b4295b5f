//! A D455-like depth noise model, applied to a rendered depth image.
//!
//! * Axial noise growing with depth²: σ(z) = `sigma_at_0_7m` · (z / 0.7 m)², ≈ 2 mm at 0.7 m
//!   (Intel's D455 RMS error spec is < 2 % at 4 m; at arm's length it is millimetres).
//! * Quantisation to `quantum_m` (the 16-bit image stores millimetres).
//! * Edges (a jump of more than `edge_jump_m` to a 4-neighbour): a pixel becomes a hole with
//!   probability `edge_hole`, or a *flying pixel* halfway between the two surfaces with
//!   probability `edge_flying`, as stereo matching does at silhouettes.
//! * Random dropout of `dropout` of all pixels (specular or textureless patches).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthNoise {
    pub sigma_at_0_7m: f32,
    pub quantum_m: f32,
    pub edge_jump_m: f32,
    pub edge_hole: f32,
    pub edge_flying: f32,
    pub dropout: f32,
}

impl Default for DepthNoise {
    fn default() -> Self {
        DepthNoise { sigma_at_0_7m: 0.002, quantum_m: 0.001, edge_jump_m: 0.03, edge_hole: 0.35, edge_flying: 0.25, dropout: 0.002 }
    }
}

impl DepthNoise {
    /// No noise at all (quantisation only): for tests against analytic depth.
    pub fn off() -> DepthNoise {
        DepthNoise { sigma_at_0_7m: 0.0, quantum_m: 0.001, edge_jump_m: f32::INFINITY, edge_hole: 0.0, edge_flying: 0.0, dropout: 0.0 }
    }

    /// Noisy depth in units of `quantum_m` (millimetres by default) from metric depth
    /// (0 = no return), deterministic for a seed.
    pub fn apply(&self, depth: &[f32], width: usize, seed: u64, out: &mut Vec<u16>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        out.clear();
        out.resize(depth.len(), 0);
        let height = depth.len() / width.max(1);
        let k = self.sigma_at_0_7m / (0.7 * 0.7);
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let z = depth[i];
                if z <= 0.0 {
                    continue;
                }
                let mut zn = z;
                if self.edge_jump_m.is_finite() {
                    // The farthest-differing 4-neighbour, if it is across an edge.
                    let mut other = z;
                    for j in [i.wrapping_sub(1), i + 1, i.wrapping_sub(width), i + width] {
                        if let Some(&d) = depth.get(j)
                            && (d - z).abs() > (other - z).abs()
                        {
                            other = d;
                        }
                    }
                    if (other - z).abs() > self.edge_jump_m || (other == 0.0 && z > 0.0 && other != z) {
                        let r: f32 = rng.random();
                        if r < self.edge_hole {
                            continue;
                        }
                        if r < self.edge_hole + self.edge_flying && other > 0.0 {
                            zn = 0.5 * (z + other);
                        }
                    }
                }
                if self.dropout > 0.0 && rng.random::<f32>() < self.dropout {
                    continue;
                }
                if k > 0.0 {
                    let n: f32 = StandardNormal.sample(&mut rng);
                    zn += n * k * zn * zn;
                }
                out[i] = (zn / self.quantum_m).round().clamp(0.0, u16::MAX as f32) as u16;
            }
        }
    }
}
