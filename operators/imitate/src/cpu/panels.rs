//! The product of a convolution with few output pixels, streaming its weights once.
//!
//! ResNet18's stages 3 and 4 at the policy's 64×48 input have 12 and 4 output pixels and
//! 0.6–2.4 M weights a convolution: their products are bound by reading the weights from
//! memory (84 MB an observation for the two trunks), not by arithmetic (4 to 12
//! multiply-adds per weight). `gemm` reads the weights in place but as six strided streams,
//! and its 8-row kernels cover 4 pixels with half their lanes; this kernel reads them as one
//! contiguous stream instead: the weights are stored once, at compile time, as panels of 16
//! output channels (`[C_out / 16][C_in·k·k][16]`), and each panel is multiplied by the
//! im2col columns (`[C_in·k·k][P]`, in cache) with 2 × P eight-lane accumulators, P ≤ 6 at a
//! time.
//!
//! x86-64 with AVX2 and FMA only, chosen at run time ([`available`]); elsewhere the
//! convolution keeps `gemm`.

/// Output channels per panel (two 8-lane AVX registers).
pub const WIDTH: usize = 16;

/// Sequential streams the kernel reads a panel in.
const STREAMS: usize = 4;

/// Whether this CPU runs the kernel.
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `[C_out, depth]` row-major → panels `[C_out / WIDTH][depth][WIDTH]` (`C_out` a multiple
/// of [`WIDTH`]).
pub fn pack(weight: &[f32], c_out: usize, depth: usize) -> Vec<f32> {
    debug_assert_eq!(c_out % WIDTH, 0);
    let mut panels = vec![0f32; c_out * depth];
    for o in 0..c_out {
        let (b, lane) = (o / WIDTH, o % WIDTH);
        for d in 0..depth {
            panels[(b * depth + d) * WIDTH + lane] = weight[o * depth + d];
        }
    }
    panels
}

/// `out[o·n + p] += Σ_d W[o][d] · columns[d·n + p]` for the `c_out` channels of `panels`
/// (from [`pack`]) and the `n` pixels of `columns` (`depth` rows of `n`).
///
/// Panics unless [`available`] and the slices have the sizes named.
pub fn multiply_add(
    panels: &[f32],
    c_out: usize,
    depth: usize,
    columns: &[f32],
    n: usize,
    out: &mut [f32],
) {
    assert!(
        available()
            && c_out.is_multiple_of(WIDTH)
            && panels.len() == c_out * depth
            && columns.len() >= depth * n
            && out.len() >= c_out * n,
        "panel product of {c_out}×{depth} by {depth}×{n}"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has AVX2 and FMA (checked above), and the sizes checked above are
    // the ones `avx2::multiply_add` and its blocks index within.
    unsafe {
        avx2::multiply_add(panels, c_out, depth, columns, n, out)
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{STREAMS, WIDTH};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn multiply_add(
        panels: &[f32],
        c_out: usize,
        depth: usize,
        columns: &[f32],
        n: usize,
        out: &mut [f32],
    ) {
        for b in 0..c_out / WIDTH {
            let panel = &panels[b * depth * WIDTH..(b + 1) * depth * WIDTH];
            let mut p0 = 0;
            while p0 < n {
                let np = (n - p0).min(6);
                // SAFETY: the caller's sizes; each arm reads columns `p0..p0 + np`.
                unsafe {
                    match np {
                        1 => block::<1>(panel, depth, columns, n, p0, out, b * WIDTH),
                        2 => block::<2>(panel, depth, columns, n, p0, out, b * WIDTH),
                        3 => block::<3>(panel, depth, columns, n, p0, out, b * WIDTH),
                        4 => block::<4>(panel, depth, columns, n, p0, out, b * WIDTH),
                        5 => block::<5>(panel, depth, columns, n, p0, out, b * WIDTH),
                        _ => block::<6>(panel, depth, columns, n, p0, out, b * WIDTH),
                    }
                }
                p0 += np;
            }
        }
    }

    /// One panel by pixels `p0..p0 + NP`, added into `out` (channels `o0..o0 + 16`).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block<const NP: usize>(
        panel: &[f32],
        depth: usize,
        columns: &[f32],
        n: usize,
        p0: usize,
        out: &mut [f32],
        o0: usize,
    ) {
        let mut lo = [_mm256_setzero_ps(); NP];
        let mut hi = [_mm256_setzero_ps(); NP];
        let w = panel.as_ptr();
        let x = columns.as_ptr().wrapping_add(p0);
        // Four streams through the panel at once, a quarter of its depth apart: one core
        // reads memory at ~1.7× the rate with four sequential streams in flight as with one.
        let quarter = depth / STREAMS;
        let step = |d: usize, lo: &mut [__m256; NP], hi: &mut [__m256; NP]| {
            // SAFETY: `d < depth`: `d·16 + 16 ≤ panel.len()`, `d·n + p0 + NP ≤ columns.len()`.
            unsafe {
                let w0 = _mm256_loadu_ps(w.add(d * WIDTH));
                let w1 = _mm256_loadu_ps(w.add(d * WIDTH + 8));
                for j in 0..NP {
                    let v = _mm256_broadcast_ss(&*x.add(d * n + j));
                    lo[j] = _mm256_fmadd_ps(w0, v, lo[j]);
                    hi[j] = _mm256_fmadd_ps(w1, v, hi[j]);
                }
            }
        };
        for d in 0..quarter {
            for s in 0..STREAMS {
                step(s * quarter + d, &mut lo, &mut hi);
            }
        }
        for d in STREAMS * quarter..depth {
            step(d, &mut lo, &mut hi);
        }
        let mut lanes = [0f32; WIDTH];
        for j in 0..NP {
            // SAFETY: `lanes` holds 16 floats.
            unsafe {
                _mm256_storeu_ps(lanes.as_mut_ptr(), lo[j]);
                _mm256_storeu_ps(lanes.as_mut_ptr().add(8), hi[j]);
            }
            for (c, v) in lanes.iter().enumerate() {
                out[(o0 + c) * n + p0 + j] += v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel's product is the plain triple loop's, for pixel counts on both sides of a
    /// six-pixel pass and more than one panel.
    #[test]
    fn the_panel_product_is_the_matrix_product() {
        if !available() {
            eprintln!("no AVX2 and FMA here: nothing to test");
            return;
        }
        let (c_out, depth) = (32, 37);
        let weight: Vec<f32> = (0..c_out * depth)
            .map(|i| ((i * 29 % 23) as f32 - 11.0) / 13.0)
            .collect();
        let panels = pack(&weight, c_out, depth);
        for n in [1, 4, 6, 7, 12, 13] {
            let columns: Vec<f32> = (0..depth * n)
                .map(|i| ((i * 17 % 31) as f32 - 15.0) / 9.0)
                .collect();
            let mut out: Vec<f32> = (0..c_out * n).map(|i| i as f32 * 0.01).collect();
            let mut want = out.clone();
            for o in 0..c_out {
                for p in 0..n {
                    let mut s = 0f64;
                    for d in 0..depth {
                        s += f64::from(weight[o * depth + d]) * f64::from(columns[d * n + p]);
                    }
                    want[o * n + p] += s as f32;
                }
            }
            multiply_add(&panels, c_out, depth, &columns, n, &mut out);
            for (i, (a, b)) in out.iter().zip(&want).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                    "n {n}, [{i}]: {a} vs {b}"
                );
            }
        }
    }
}
