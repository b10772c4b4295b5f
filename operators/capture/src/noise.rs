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
                // One 64-bit draw per pixel: 16 bits decide dropout, 16 pick the normal deviate.
                let bits = rng.next_u64();
                if ((bits & 0xffff) as f32) < dropout {
                    continue;
                }
                zn += table[((bits >> 16) & 0xffff) as usize] * k * zn * zn;
                // Round half up by truncation (depths are positive; `as` saturates): no libm call.
                *o = (zn * inv_quantum + 0.5) as u16;
            }
        }
    }
}

/// 65 536 standard normal deviates (drawn once from a fixed seed): indexing it with 16 random
/// bits is a normal draw at a fraction of the cost of sampling one per pixel.
fn normal_table() -> &'static [f32; 65536] {
    static TABLE: std::sync::OnceLock<Box<[f32; 65536]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0x005e_ed0f_d455);
        let mut t = Box::new([0f32; 65536]);
        for v in t.iter_mut() {
            *v = StandardNormal.sample(&mut rng);
        }
        t
    })
}
