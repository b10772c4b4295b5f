//! A D455-like depth noise model, applied to a rendered depth image.
//!
//! * Axial noise growing with depth²: σ(z) = `sigma_at_0_7m` · (z / 0.7 m)², ≈ 2 mm at 0.7 m
//!   (Intel's D455 RMS error spec is < 2 % at 4 m; at arm's length it is millimetres).
//! * Quantisation to `quantum_m` (the 16-bit image stores millimetres).
//! * Edges (a jump of more than `edge_jump_m` to a 4-neighbour): a pixel becomes a hole with
//!   probability `edge_hole`, or a *flying pixel* halfway between the two surfaces with
//!   probability `edge_flying`, as stereo matching does at silhouettes.
//! * Random dropout of `dropout` of all pixels (specular or textureless patches).

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand::Rng as _;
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
        // xoshiro256++: fast, and the same stream on every platform (SmallRng is not).
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        out.clear();
        out.resize(depth.len(), 0);
        let w = width.max(1);
        let height = depth.len() / w;
        let k = self.sigma_at_0_7m / (0.7 * 0.7);
        let edges = self.edge_jump_m.is_finite();
        let table = normal_table();
        let dropout = self.dropout * 65536.0;
        let inv_quantum = 1.0 / self.quantum_m;
        let (edge_jump, hole, flying) = (self.edge_jump_m, self.edge_hole, self.edge_hole + self.edge_flying);
        let (mut bits, mut spare_bits) = (0u64, 0u32);
        for y in 0..height {
            let row = &depth[y * w..(y + 1) * w];
            let up = if y > 0 { &depth[(y - 1) * w..y * w] } else { row };
            let down = if y + 1 < height { &depth[(y + 1) * w..(y + 2) * w] } else { row };
            let out_row = &mut out[y * w..(y + 1) * w];
            for (x, (o, &z)) in out_row.iter_mut().zip(row).enumerate() {
                if z <= 0.0 {
                    continue;
                }
                let mut zn = z;
                if edges {
                    // The largest jump to a 4-neighbour (a missing return is a jump of z),
                    // computed without branches; edges are rare.
                    let n4 = [row[x.saturating_sub(1)], row[(x + 1).min(w - 1)], up[x], down[x]];
                    let jump = n4.iter().fold(0.0f32, |m, d| m.max((d - z).abs()));
                    if jump > edge_jump {
                        let other = n4.into_iter().find(|d| (d - z).abs() == jump).unwrap_or(z);
                        let r: f32 = rng.random();
                        if r < hole {
                            continue;
                        }
                        if r < flying && other > 0.0 {
                            zn = 0.5 * (z + other);
                        }
                    }
                }
                // One 64-bit draw per two pixels: per pixel, 16 bits decide dropout and 12
                // pick the normal deviate.
                if spare_bits < 32 {
                    bits = rng.next_u64();
                    spare_bits = 64;
                }
                let mine = bits as u32;
                bits >>= 32;
                spare_bits -= 32;
                if ((mine & 0xffff) as f32) < dropout {
                    continue;
                }
                zn += table[((mine >> 16) & 0xfff) as usize] * k * zn * zn;
                // Round half up by truncation (depths are positive; `as` saturates): no libm call.
                *o = (zn * inv_quantum + 0.5) as u16;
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
    const A: [f64; 6] = [-3.969683028665376e1, 2.209460984245205e2, -2.759285104469687e2, 1.383577518672690e2, -3.066479806614716e1, 2.506628277459239];
    const B: [f64; 5] = [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [-7.784894002430293e-3, -3.223964580411365e-1, -2.400758277161838, -2.549732539343734, 4.374664141464968, 2.938163982698783];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let tail = |q: f64| (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0);
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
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
