//! A D455-like depth noise model, applied to a rendered depth image.
//!
//! * Axial noise growing with depth²: σ(z) = `sigma_at_0_7m` · (z / 0.7 m)², ≈ 2 mm at 0.7 m
//!   (Intel's D455 RMS error spec is < 2 % at 4 m; at arm's length it is millimetres).
//! * Quantisation to `quantum_m` (the 16-bit image stores millimetres).
//! * Edges (a jump of more than `edge_jump_m` to a 4-neighbour): a pixel becomes a hole with
//!   probability `edge_hole`, or a *flying pixel* halfway between the two surfaces with
//!   probability `edge_flying`, as stereo matching does at silhouettes.
//! * Random dropout of `dropout` of all pixels (specular or textureless patches).

use rand::Rng as _;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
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
        DepthNoise {
            sigma_at_0_7m: 0.002,
            quantum_m: 0.001,
            edge_jump_m: 0.03,
            edge_hole: 0.35,
            edge_flying: 0.25,
            dropout: 0.002,
        }
    }
}

impl DepthNoise {
    /// No noise at all (quantisation only): for tests against analytic depth.
    pub fn off() -> DepthNoise {
        DepthNoise {
            sigma_at_0_7m: 0.0,
            quantum_m: 0.001,
            edge_jump_m: f32::INFINITY,
            edge_hole: 0.0,
            edge_flying: 0.0,
            dropout: 0.0,
        }
    }

    /// Noisy depth in units of `quantum_m` (millimetres by default) from metric depth
    /// (0 = no return), deterministic for a seed.
    ///
    /// Row by row in passes, so that the common case runs without branches: 32 random bits
    /// per pixel from one stream (16 decide dropout, 12 pick the normal deviate), their
    /// normal deviates, the noisy value of every pixel, then the edges (rare, found 16 pixels
    /// at a time) with draws from a second stream.
    pub fn apply(&self, depth: &[f32], width: usize, seed: u64, out: &mut Vec<u16>) {
        // xoshiro256++: fast, and the same stream on every platform (SmallRng is not).
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut edge_rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6a09_e667_f3bc_c909);
        out.clear();
        out.resize(depth.len(), 0);
        let w = width.max(1);
        let height = depth.len() / w;
        let k = self.sigma_at_0_7m / (0.7 * 0.7);
        let edges = self.edge_jump_m.is_finite();
        let table = normal_table();
        let dropout = (self.dropout * 65536.0).clamp(0.0, 65536.0) as u32;
        let inv_quantum = 1.0 / self.quantum_m;
        let (edge_jump, hole, flying) = (
            self.edge_jump_m,
            self.edge_hole,
            self.edge_hole + self.edge_flying,
        );
        // Round half up by truncation (depths are positive; `as` saturates): no libm call.
        // Both conditions evaluated (`&`, not `&&`) and selected, not branched on: it vectorises.
        let noisy = |z: f32, deviate: f32, bits: u32| {
            let zn = z + deviate * k * z * z;
            let q = (zn * inv_quantum + 0.5) as u16;
            let kept = (z > 0.0) & ((bits & 0xffff) >= dropout);
            if kept { q } else { 0 }
        };
        let mut bits = vec![0u32; w];
        let mut deviate = vec![0f32; w];
        let mut jump = vec![0f32; w];
        for y in 0..height {
            let row = &depth[y * w..(y + 1) * w];
            let out_row = &mut out[y * w..(y + 1) * w];
            for pair in bits.chunks_mut(2) {
                let r = rng.next_u64();
                pair[0] = r as u32;
                if let Some(b) = pair.get_mut(1) {
                    *b = (r >> 32) as u32;
                }
            }
            // The table lookups alone, so that the arithmetic below vectorises.
            for (d, &b) in deviate.iter_mut().zip(&bits) {
                *d = table[((b >> 16) & 0xfff) as usize];
            }
            for (((o, &z), &b), &d) in out_row.iter_mut().zip(row).zip(&bits).zip(&deviate) {
                *o = noisy(z, d, b);
            }
            if !edges {
                continue;
            }
            // The largest jump to a 4-neighbour (a missing return is a jump of z); a pixel
            // without a return has none.
            let up = if y > 0 {
                &depth[(y - 1) * w..y * w]
            } else {
                row
            };
            let down = if y + 1 < height {
                &depth[(y + 1) * w..(y + 2) * w]
            } else {
                row
            };
            if w > 2 {
                let inner = 1..w - 1;
                let neighbours = row[..w - 2]
                    .iter()
                    .zip(&row[2..])
                    .zip(&up[inner.clone()])
                    .zip(&down[inner.clone()]);
                for ((j, &z), (((&l, &r), &u), &d)) in jump[inner.clone()]
                    .iter_mut()
                    .zip(&row[inner])
                    .zip(neighbours)
                {
                    let m = (l - z)
                        .abs()
                        .max((r - z).abs())
                        .max((u - z).abs())
                        .max((d - z).abs());
                    *j = if z > 0.0 { m } else { 0.0 };
                }
            }
            for x in [0, w - 1] {
                let z = row[x];
                let n4 = [
                    row[x.saturating_sub(1)],
                    row[(x + 1).min(w - 1)],
                    up[x],
                    down[x],
                ];
                jump[x] = if z > 0.0 {
                    n4.iter().fold(0.0f32, |m, d| m.max((d - z).abs()))
                } else {
                    0.0
                };
            }
            // Edges are rare: skip 16 pixels at a time where none is one.
            for x in (0..w)
                .step_by(16)
                .filter(|&c| {
                    jump[c..(c + 16).min(w)]
                        .iter()
                        .fold(false, |e, &j| e | (j > edge_jump))
                })
                .flat_map(|c| c..(c + 16).min(w))
            {
                if jump[x] <= edge_jump {
                    continue;
                }
                let z = row[x];
                let n4 = [
                    row[x.saturating_sub(1)],
                    row[(x + 1).min(w - 1)],
                    up[x],
                    down[x],
                ];
                let other = n4
                    .into_iter()
                    .find(|d| (d - z).abs() == jump[x])
                    .unwrap_or(z);
                let r: f32 = edge_rng.random();
                if r < hole {
                    out_row[x] = 0;
                } else if r < flying && other > 0.0 {
                    out_row[x] = noisy(0.5 * (z + other), deviate[x], bits[x]);
                }
            }
        }
    }
}

/// 4096 standard normal deviates at evenly spaced quantiles (the table fits in L1 cache):
/// indexing it with 12 random bits is a normal draw at a fraction of the cost of sampling one
/// per pixel, and finer than the 1 mm quantisation that follows at any depth in reach.
fn normal_table() -> &'static [f32; 4096] {
    static TABLE: std::sync::OnceLock<Box<[f32; 4096]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = Box::new([0f32; 4096]);
        for (i, v) in t.iter_mut().enumerate() {
            *v = inverse_normal_cdf((i as f64 + 0.5) / 4096.0) as f32;
        }
        t
    })
}

/// The standard normal quantile function (Acklam's rational approximation, relative error
/// below 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_normal_table_has_unit_variance_and_zero_mean() {
        let t = super::normal_table();
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
        let var = t.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / t.len() as f64;
        assert!(mean.abs() < 1e-6, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }
}
