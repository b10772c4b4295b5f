//! Matrix products whose sums are taken in one order on every x86-64 CPU with FMA: the
//! products of the policy's convolutions ([`crate::taps`], [`crate::cpu`]) and linear layers
//! ([`crate::linear`]), so that the same dataset and seed train the same weights, bit for bit,
//! whichever CPU (or rayon pool) runs them.
//!
//! `gemm` picks its kernels at run time (AVX2 or AVX-512) and sizes its depth blocks from the
//! L1 cache, `kc = max(512, kc₀(L1 sets, ways, tile))` balanced to `⌈d / ⌈d / kc⌉⌉`. Within a
//! block, its matrix microkernels take each output's sum as one chain of fused multiply-adds
//! from zero, whatever their register tile; each block's sum is then added to the output. So a
//! product at most 512 deep is the same on every CPU and a deeper one is not: AVX2's tile
//! gives `kc = 1024` on a 48 KiB 12-way L1d and 512 on a 32 KiB 8-way one. Products with at
//! most 256 outputs, one row, one column or a depth of 2 take other paths (dot-product and
//! matrix–vector kernels) that split a sum across SIMD lanes, 8 with AVX2, 16 with AVX-512.
//!
//! [`product_into`] keeps every product on the microkernel path: it splits the depth itself
//! into blocks of at most [`MAX_BLOCK`] terms, `⌈d / ⌈d / 512⌉⌉` each (gemm's own split where
//! its `kc` is 512), and pads a product with few outputs, one row or one column with zeros to
//! more than 256 outputs (a depth of 1 or 2 it sums itself). Each output is then
//!
//! ```text
//! y = (…((y₀ + s₁) + s₂) + …) + s_n      s_b = fma(a_k, b_k, … fma(a_j, b_j, 0))  over block b
//! ```
//!
//! with `y₀` the output as it was (or `y = s₁ + …` without `accumulate`): the same bits on
//! AVX2 and AVX-512, with any cache, on any number of threads (gemm's threads share out the
//! outputs, never a sum). The tests compute it one output at a time and hold
//! [`product_into`] to it bit for bit, and the workspace's `tests/imitate.rs` trains a policy
//! again on an emulated CPU without AVX-512 (qemu-user, another L1d) and compares the files.
//! CPUs without FMA run gemm's scalar kernels, whose products round twice, so they train other
//! weights.

/// The deepest sum gemm takes in one block on every CPU (its `kc` is never below this).
pub const MAX_BLOCK: usize = 512;

/// Outputs up to which gemm takes its dot-product kernels (`m · n ≤ 16 · 16`).
const FEW_OUTPUTS: usize = 16 * 16;

/// A matrix read from a buffer: element `(i, j)` at `offset + i·row + j·col`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub(crate) data: &'a [f32],
    pub(crate) offset: usize,
    pub(crate) row: usize,
    pub(crate) col: usize,
}

impl<'a> View<'a> {
    pub(crate) fn new(data: &'a [f32], offset: usize, row: usize, col: usize) -> View<'a> {
        View {
            data,
            offset,
            row,
            col,
        }
    }

    /// The matrix starting `offset` further into the buffer, with the same strides.
    pub(crate) fn at(self, offset: usize) -> View<'a> {
        View {
            offset: self.offset + offset,
            ..self
        }
    }

    /// The transpose (the same elements, rows and columns swapped).
    pub(crate) fn transposed(self) -> View<'a> {
        View {
            row: self.col,
            col: self.row,
            ..self
        }
    }

    /// Whether a `rows × cols` matrix lies inside the buffer.
    pub(crate) fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0
            || cols == 0
            || self.offset + (rows - 1) * self.row + (cols - 1) * self.col < self.data.len()
    }

    fn get(&self, i: usize, j: usize) -> f32 {
        self.data[self.offset + i * self.row + j * self.col]
    }
}

/// The depth blocks of a product `d` deep: `⌈d / ⌈d / 512⌉⌉` terms each, the last one the
/// rest.
pub fn blocks(d: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    let size = d.div_ceil(d.div_ceil(MAX_BLOCK).max(1)).max(1);
    (0..d)
        .step_by(size)
        .map(move |start| start..(start + size).min(d))
}

/// `dst = lhs · rhs`, or `dst += lhs · rhs` where `accumulate`, `(m × d) · (d × n)` into a
/// strided `dst` (`(buffer, offset, row stride, column stride)`), on `threads` of the current
/// rayon pool (1: this thread), with the sums of the module docs.
///
/// # Panics
/// If a matrix does not lie inside its buffer (a caller's sizes are wrong).
pub(crate) fn product_into(
    (m, n, d): (usize, usize, usize),
    (dst, offset, row, col): (&mut [f32], usize, usize, usize),
    accumulate: bool,
    lhs: View,
    rhs: View,
    threads: usize,
) {
    let out = View::new(dst, offset, row, col);
    assert!(
        out.fits(m, n) && lhs.fits(m, d) && rhs.fits(d, n),
        "a product's operands lie outside their buffers"
    );
    if m == 0 || n == 0 {
        return;
    }
    if d <= 2 {
        // gemm's `gevv` path: summed here, in the order of the docs.
        for i in 0..m {
            for j in 0..n {
                let at = offset + i * row + j * col;
                let s = (0..d).fold(0.0f32, |acc, k| lhs.get(i, k).mul_add(rhs.get(k, j), acc));
                dst[at] = if accumulate { dst[at] + s } else { s };
            }
        }
        return;
    }
    if m < 2 || n < 2 || m * n <= FEW_OUTPUTS {
        padded((m, n, d), (dst, offset, row, col), accumulate, lhs, rhs);
        return;
    }
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    for (b, depth) in blocks(d).enumerate() {
        let add = accumulate || b > 0;
        // SAFETY: every element of the three matrices lies inside its slice (checked above),
        // and `dst` is borrowed mutably, so it aliases neither operand.
        unsafe {
            gemm::gemm(
                m,
                n,
                depth.len(),
                dst.as_mut_ptr().add(offset),
                col as isize,
                row as isize,
                add,
                lhs.data.as_ptr().add(lhs.offset + depth.start * lhs.col),
                lhs.col as isize,
                lhs.row as isize,
                rhs.data.as_ptr().add(rhs.offset + depth.start * rhs.row),
                rhs.col as isize,
                rhs.row as isize,
                if add { 1.0 } else { 0.0 },
                1.0,
                false,
                false,
                false,
                parallelism,
            );
        }
    }
}

/// [`product_into`] of a product with few outputs, one row or one column: the right operand
/// (and a single left row) copied with zero columns (rows) added, at least 2 × 2 and more than
/// 256 outputs, so that gemm takes its matrix kernels; the zeros only make outputs that are
/// dropped. A copy keeps its operand's orientation, so it reads and writes in order.
fn padded(
    (m, n, d): (usize, usize, usize),
    (dst, offset, row, col): (&mut [f32], usize, usize, usize),
    accumulate: bool,
    lhs: View,
    rhs: View,
) {
    let mp = m.max(2);
    let np = n.max(2).max((FEW_OUTPUTS + 1).div_ceil(mp));
    let lhs_copy;
    let lhs = if mp > m {
        lhs_copy = padded_copy(lhs, (m, d), (mp, d));
        lhs_copy.view()
    } else {
        lhs
    };
    let rhs_copy = padded_copy(rhs, (d, n), (d, np));
    let rhs = rhs_copy.view();
    let mut y = vec![0.0f32; mp * np];
    if accumulate {
        for i in 0..m {
            for j in 0..n {
                y[i * np + j] = dst[offset + i * row + j * col];
            }
        }
    }
    product_into((mp, np, d), (&mut y, 0, np, 1), accumulate, lhs, rhs, 1);
    for i in 0..m {
        for j in 0..n {
            dst[offset + i * row + j * col] = y[i * np + j];
        }
    }
}

/// A matrix copied into a larger one of zeros, column-major if it was (`row == 1`), else
/// row-major.
struct PaddedCopy {
    values: Vec<f32>,
    column_major: bool,
    rows: usize,
    cols: usize,
}

impl PaddedCopy {
    fn view(&self) -> View<'_> {
        if self.column_major {
            View::new(&self.values, 0, 1, self.rows)
        } else {
            View::new(&self.values, 0, self.cols, 1)
        }
    }
}

fn padded_copy(v: View, (r, c): (usize, usize), (rows, cols): (usize, usize)) -> PaddedCopy {
    let column_major = v.row == 1 && v.col != 1;
    let mut values = vec![0.0f32; rows * cols];
    if column_major {
        for j in 0..c {
            for i in 0..r {
                values[j * rows + i] = v.get(i, j);
            }
        }
    } else {
        for i in 0..r {
            for j in 0..c {
                values[i * cols + j] = v.get(i, j);
            }
        }
    }
    PaddedCopy {
        values,
        column_major,
        rows,
        cols,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Output `(i, j)` of `lhs · rhs` (`d` deep) as [`product_into`] sums it, added to `y0` where
    /// given: one output at a time.
    fn reference(i: usize, j: usize, d: usize, lhs: View, rhs: View, y0: Option<f32>) -> f32 {
        let mut y = y0;
        for depth in blocks(d) {
            let s = depth.fold(0.0f32, |acc, k| lhs.get(i, k).mul_add(rhs.get(k, j), acc));
            y = Some(match y {
                Some(y) => y + s,
                None => s,
            });
        }
        y.unwrap_or(0.0)
    }

    fn random(len: usize, seed: u64) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect()
    }

    /// Every product is the module's order of sums, bit for bit: deep (several blocks) and
    /// shallow, wide and narrow (gemm's dot-product and matrix–vector shapes), operands
    /// row-major and transposed, into a fresh or an accumulated output, on one thread and two.
    #[test]
    fn products_sum_in_the_documented_order() {
        let shapes = [
            (64, 96, 1500),
            (70, 80, 513),
            (16, 16, 2304),
            (4, 64, 64),
            (35, 8, 200),
            (1, 40, 700),
            (300, 1, 33),
            (1, 1, 9),
            (20, 30, 2),
            (200, 130, 1056),
        ];
        for (s, &(m, n, d)) in shapes.iter().enumerate() {
            let a = random(m * d, 2 * s as u64 + 1);
            let b = random(d * n, 2 * s as u64 + 2);
            for (lhs, rhs) in [
                (View::new(&a, 0, d, 1), View::new(&b, 0, n, 1)),
                (View::new(&a, 0, 1, m), View::new(&b, 0, 1, d)),
            ] {
                for accumulate in [false, true] {
                    for threads in [1, 2] {
                        let start = random(m * n, 99);
                        let mut y = start.clone();
                        let pool = rayon::ThreadPoolBuilder::new()
                            .num_threads(threads)
                            .build()
                            .expect("a pool");
                        pool.install(|| {
                            product_into(
                                (m, n, d),
                                (&mut y, 0, n, 1),
                                accumulate,
                                lhs,
                                rhs,
                                threads,
                            )
                        });
                        for i in 0..m {
                            for j in 0..n {
                                let y0 = accumulate.then_some(start[i * n + j]);
                                let want = reference(i, j, d, lhs, rhs, y0);
                                assert_eq!(
                                    y[i * n + j].to_bits(),
                                    want.to_bits(),
                                    "{m}×{n}×{d}, output ({i}, {j}), accumulate {accumulate}, \
                                     {threads} threads: {} against {want}",
                                    y[i * n + j]
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn blocks_cover_the_depth_in_at_most_512() {
        for d in [0, 1, 511, 512, 513, 1056, 6720] {
            let b: Vec<_> = blocks(d).collect();
            assert_eq!(b.iter().map(|r| r.len()).sum::<usize>(), d, "{d}");
            assert!(b.iter().all(|r| r.len() <= MAX_BLOCK), "{d}");
            assert!(b.windows(2).all(|w| w[0].end == w[1].start), "{d}");
        }
        assert_eq!(
            blocks(1056).map(|r| r.len()).collect::<Vec<_>>(),
            [352, 352, 352]
        );
    }
}
