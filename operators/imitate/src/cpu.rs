//! The policy's inference pass for one observation on one CPU core, compiled from a
//! [`Policy`]: what [`Policy::forward`] computes in inference mode, to float rounding, with
//! nothing between the products.
//!
//! Through burn, one observation is ~150 tensor operations, each allocating its output and
//! walking it once, and under `perf` only half of the time is in matrix products. Here, once at
//! load:
//!
//! * every batch norm is folded into the convolution before it: with `s = γ / √(σ² + ε)`,
//!   `BN(W ∗ x) = (s·W) ∗ x + (β − s·μ)`, so each convolution has weights `s·W` and a bias;
//! * every weight is laid out as its product reads it (a convolution's `[C_out, C_in·k·k]`
//!   row-major, a linear layer's `[d_in, d_out]`).
//!
//! Then each convolution is an im2col matrix (`C_in·k·k × H_out·W_out`, in bands of output
//! rows for large images) times its weights, into an output that starts as the bias (plus the
//! shortcut for a block's second convolution), followed by a ReLU in place; max-pooling,
//! average pooling and the linear layers are plain loops. The product is `gemm`'s where a
//! convolution has many output pixels (the stem, stages 1 and 2), and [`panels`]' where it has
//! at most [`MAX_PANEL_PIXELS`] (stages 3 and 4 at 64×48): those are bound by reading their
//! weights from memory, 84 of the observation's 88 MB, and `panels` reads them as four
//! contiguous streams at once. Sums run in another order than burn's, so outputs agree to
//! float rounding (the tests: within `1e-4` of the largest output).
//!
//! `gemm` is the crate burn-flex's own products call (same version, same kernels, chosen at
//! run time for the CPU), used here through [`crate::product`] on buffers that live for one
//! call, so that its sums are the same on every CPU.

use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, Linear};
use burn::tensor::Tensor;

use crate::ImitateError;
use crate::conv::uniform_padding;
use crate::net::{BasicBlock, Head, Policy, ResNet18, WAYPOINTS};
use crate::product::View;

mod panels;

/// Output pixels up to which a convolution's product is [`panels`]' (above, `gemm`'s; on
/// stage 2's 48 pixels `gemm` was as fast, on stage 1's 192 no slower).
pub const MAX_PANEL_PIXELS: usize = 12;

/// Im2col columns per band (floats): bounds the scratch memory for large inputs (16 MB).
const BAND_FLOATS: usize = 4 << 20;

fn values<const D: usize>(t: Tensor<D>, what: &str) -> Result<Vec<f32>, ImitateError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| ImitateError::Tensor(format!("{what}: {e:?}")))
}

/// A convolution with its batch norm folded in.
#[derive(Clone, Debug)]
struct Conv {
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
    /// `[C_out, C_in·k·k]`, row-major, scaled by the batch norm; or, if `panels`, the same
    /// packed by [`panels::pack`].
    weight: Vec<f32>,
    panels: bool,
    /// `β − s·μ`, one per output channel.
    bias: Vec<f32>,
}

impl Conv {
    /// `conv` then `bn`, for inputs of `h × w` pixels.
    fn fold(
        conv: &Conv2d,
        bn: &BatchNorm,
        (h, w): (usize, usize),
        what: &str,
    ) -> Result<Conv, ImitateError> {
        let [c_out, c_in, k, k2] = conv.weight.dims();
        let [stride, stride2] = conv.stride;
        let pad = uniform_padding(&conv.padding).ok_or_else(|| {
            ImitateError::Config(format!(
                "cannot compile {what}: padding other than the same on all sides"
            ))
        })?;
        if k != k2 || stride != stride2 || conv.dilation != [1, 1] || conv.groups != 1 {
            return Err(ImitateError::Config(format!(
                "cannot compile {what}: a convolution other than square, undilated and ungrouped"
            )));
        }
        let mut weight = values(conv.weight.val(), what)?;
        let conv_bias = match &conv.bias {
            Some(b) => values(b.val(), what)?,
            None => vec![0.0; c_out],
        };
        let gamma = values(bn.gamma.val(), what)?;
        let beta = values(bn.beta.val(), what)?;
        let mean = values(bn.running_mean.value(), what)?;
        let var = values(bn.running_var.value(), what)?;
        let row = c_in * k * k;
        let mut bias = vec![0f32; c_out];
        for o in 0..c_out {
            let s = f64::from(gamma[o]) / (f64::from(var[o]) + bn.epsilon).sqrt();
            for w in &mut weight[o * row..(o + 1) * row] {
                *w = (f64::from(*w) * s) as f32;
            }
            bias[o] =
                (f64::from(beta[o]) + (f64::from(conv_bias[o]) - f64::from(mean[o])) * s) as f32;
        }
        let mut conv = Conv {
            c_in,
            c_out,
            k,
            stride,
            pad,
            weight,
            panels: false,
            bias,
        };
        let (h_out, w_out) = conv.out_size(h, w);
        if h_out * w_out <= MAX_PANEL_PIXELS
            && c_out.is_multiple_of(panels::WIDTH)
            && panels::available()
        {
            conv.weight = panels::pack(&conv.weight, c_out, row);
            conv.panels = true;
        }
        Ok(conv)
    }

    fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        let o = |n: usize| (n + 2 * self.pad).saturating_sub(self.k) / self.stride + 1;
        (o(h), o(w))
    }

    /// `x` (`[C_in, h, w]`) → `([C_out, h_out, w_out], h_out, w_out)`: the bias, plus `add`
    /// (the same shape as the output) if given, plus the convolution; ReLU'd if `relu`.
    fn forward(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        add: Option<&[f32]>,
        relu: bool,
        columns: &mut Vec<f32>,
    ) -> (Vec<f32>, usize, usize) {
        self.forward_in_bands(x, h, w, add, relu, columns, BAND_FLOATS)
    }

    /// [`Conv::forward`] with im2col bands of at most `band_floats` (at least one row).
    #[allow(clippy::too_many_arguments)]
    fn forward_in_bands(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        add: Option<&[f32]>,
        relu: bool,
        columns: &mut Vec<f32>,
        band_floats: usize,
    ) -> (Vec<f32>, usize, usize) {
        let (h_out, w_out) = self.out_size(h, w);
        let pixels = h_out * w_out;
        let mut out = Vec::with_capacity(self.c_out * pixels);
        for (o, b) in self.bias.iter().enumerate() {
            match add {
                Some(a) => out.extend(a[o * pixels..(o + 1) * pixels].iter().map(|v| v + b)),
                None => out.extend(std::iter::repeat_n(*b, pixels)),
            }
        }
        let depth = self.c_in * self.k * self.k;
        let direct = self.k == 1 && self.stride == 1 && self.pad == 0;
        if self.panels {
            let rhs: &[f32] = if direct {
                x
            } else {
                self.im2col(x, h, w, 0, h_out, w_out, columns);
                columns
            };
            panels::multiply_add(&self.weight, self.c_out, depth, rhs, pixels, &mut out);
            if relu {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            return (out, h_out, w_out);
        }
        let rows_per_band = (band_floats / (depth * w_out).max(1)).clamp(1, h_out);
        let mut y0 = 0;
        while y0 < h_out {
            let y1 = (y0 + rows_per_band).min(h_out);
            let n = (y1 - y0) * w_out;
            let rhs: &[f32] = if direct {
                &x[y0 * w_out..]
            } else {
                self.im2col(x, h, w, y0, y1, w_out, columns);
                columns
            };
            // The product's right side is `depth × n` with rows `pixels` (direct) or `n` apart.
            let rhs_rs = if direct { pixels } else { n };
            crate::product::product_into(
                (self.c_out, n, depth),
                (&mut out, y0 * w_out, pixels, 1),
                true,
                View::new(&self.weight, 0, depth, 1),
                View::new(rhs, 0, rhs_rs, 1),
                1,
            );
            y0 = y1;
        }
        if relu {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        (out, h_out, w_out)
    }

    /// The columns of output rows `y0..y1`: row `(c, i, j)` holds, for each output pixel,
    /// the input under kernel tap `(i, j)` of channel `c`, or 0 in the padding.
    #[allow(clippy::too_many_arguments)]
    fn im2col(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        y0: usize,
        y1: usize,
        w_out: usize,
        columns: &mut Vec<f32>,
    ) {
        let (k, s, pad) = (self.k, self.stride, self.pad);
        let n = (y1 - y0) * w_out;
        columns.clear();
        columns.resize(self.c_in * k * k * n, 0.0);
        let mut row = 0;
        for c in 0..self.c_in {
            let plane = &x[c * h * w..(c + 1) * h * w];
            for i in 0..k {
                for j in 0..k {
                    let dst = &mut columns[row * n..(row + 1) * n];
                    // Output columns whose tap lands inside the image: ix = ox·s + j − pad.
                    let ox0 = pad.saturating_sub(j).div_ceil(s);
                    let ox1 = if w + pad > j {
                        ((w + pad - j - 1) / s + 1).min(w_out)
                    } else {
                        0
                    };
                    for oy in y0..y1 {
                        let iy = oy * s + i;
                        if iy < pad || iy - pad >= h || ox0 >= ox1 {
                            continue;
                        }
                        let src = &plane[(iy - pad) * w..(iy - pad + 1) * w];
                        let d = &mut dst[(oy - y0) * w_out..(oy - y0 + 1) * w_out];
                        if s == 1 {
                            let ix0 = ox0 + j - pad;
                            d[ox0..ox1].copy_from_slice(&src[ix0..ix0 + (ox1 - ox0)]);
                        } else {
                            for ox in ox0..ox1 {
                                d[ox] = src[ox * s + j - pad];
                            }
                        }
                    }
                    row += 1;
                }
            }
        }
    }
}

/// A basic block: two folded convolutions and the shortcut.
#[derive(Clone, Debug)]
struct Block {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

impl Block {
    /// `b` for inputs of `size` pixels; also the size of its output.
    fn fold(
        b: &BasicBlock,
        size: (usize, usize),
        what: &str,
    ) -> Result<(Block, (usize, usize)), ImitateError> {
        let conv1 = Conv::fold(&b.conv1, &b.bn1, size, what)?;
        let out = conv1.out_size(size.0, size.1);
        let block = Block {
            conv2: Conv::fold(&b.conv2, &b.bn2, out, what)?,
            downsample: match &b.downsample {
                Some((c, bn)) => Some(Conv::fold(c, bn, size, what)?),
                None => None,
            },
            conv1,
        };
        Ok((block, out))
    }

    fn forward(
        &self,
        x: Vec<f32>,
        h: usize,
        w: usize,
        columns: &mut Vec<f32>,
    ) -> (Vec<f32>, usize, usize) {
        let (y, h1, w1) = self.conv1.forward(&x, h, w, None, true, columns);
        let shortcut = match &self.downsample {
            Some(d) => d.forward(&x, h, w, None, false, columns).0,
            None => x,
        };
        self.conv2
            .forward(&y, h1, w1, Some(&shortcut), true, columns)
    }
}

/// A ResNet18 trunk, folded.
#[derive(Clone, Debug)]
struct Trunk {
    stem: Conv,
    /// The max-pool's kernel, stride and padding.
    pool: (usize, usize, usize),
    blocks: Vec<Block>,
}

impl Trunk {
    /// `r` for images of `h × w` pixels.
    fn fold(r: &ResNet18, (h, w): (usize, usize), what: &str) -> Result<Trunk, ImitateError> {
        let [pk, pk2] = r.pool.kernel_size;
        let [ps, ps2] = r.pool.stride;
        let pp = uniform_padding(&r.pool.padding).ok_or_else(|| {
            ImitateError::Config(format!(
                "cannot compile {what}: max-pool padding other than the same on all sides"
            ))
        })?;
        if pk != pk2 || ps != ps2 || r.pool.dilation != [1, 1] || r.pool.ceil_mode {
            return Err(ImitateError::Config(format!(
                "cannot compile {what}: a max-pool other than square, undilated, floor-rounded"
            )));
        }
        let stem = Conv::fold(&r.stem, &r.stem_bn, (h, w), what)?;
        let (h1, w1) = stem.out_size(h, w);
        let pooled = |n: usize| (n + 2 * pp).saturating_sub(pk) / ps + 1;
        let mut size = (pooled(h1), pooled(w1));
        let mut blocks = Vec::with_capacity(r.blocks.len());
        for b in &r.blocks {
            let (block, out) = Block::fold(b, size, what)?;
            blocks.push(block);
            size = out;
        }
        Ok(Trunk {
            stem,
            pool: (pk, ps, pp),
            blocks,
        })
    }

    /// `x` (`[C, h, w]`) → the globally pooled features.
    fn forward(&self, x: &[f32], h: usize, w: usize, columns: &mut Vec<f32>) -> Vec<f32> {
        let (y, h1, w1) = self.stem.forward(x, h, w, None, true, columns);
        let (mut x, mut h, mut w) = max_pool(&y, self.stem.c_out, h1, w1, self.pool);
        for b in &self.blocks {
            (x, h, w) = b.forward(x, h, w, columns);
        }
        let pixels = h * w;
        x.chunks_exact(pixels.max(1))
            .map(|plane| plane.iter().sum::<f32>() / pixels as f32)
            .collect()
    }
}

/// Max-pooling of `[c, h, w]` (padding never wins: every window holds a pixel).
fn max_pool(
    x: &[f32],
    c: usize,
    h: usize,
    w: usize,
    (k, s, pad): (usize, usize, usize),
) -> (Vec<f32>, usize, usize) {
    let o = |n: usize| (n + 2 * pad).saturating_sub(k) / s + 1;
    let (h_out, w_out) = (o(h), o(w));
    let mut out = Vec::with_capacity(c * h_out * w_out);
    for plane in x.chunks_exact(h * w) {
        for oy in 0..h_out {
            let ys = (oy * s).saturating_sub(pad)..(oy * s + k).saturating_sub(pad).min(h);
            for ox in 0..w_out {
                let xs = (ox * s).saturating_sub(pad)..(ox * s + k).saturating_sub(pad).min(w);
                let mut m = f32::NEG_INFINITY;
                for iy in ys.clone() {
                    for v in &plane[iy * w + xs.start..iy * w + xs.end] {
                        m = m.max(*v);
                    }
                }
                out.push(m);
            }
        }
    }
    (out, h_out, w_out)
}

/// A linear layer: `y = x W + b`, `W` `[d_in, d_out]` row-major.
#[derive(Clone, Debug)]
struct Dense {
    d_in: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    fn new(l: &Linear, what: &str) -> Result<Dense, ImitateError> {
        let [d_in, d_out] = l.weight.dims();
        Ok(Dense {
            d_in,
            weight: values(l.weight.val(), what)?,
            bias: match &l.bias {
                Some(b) => values(b.val(), what)?,
                None => vec![0.0; d_out],
            },
        })
    }

    fn forward(&self, x: &[f32], relu: bool) -> Vec<f32> {
        let d_out = self.bias.len();
        let mut y = self.bias.clone();
        for (i, xi) in x.iter().enumerate().take(self.d_in) {
            for (y, w) in y.iter_mut().zip(&self.weight[i * d_out..(i + 1) * d_out]) {
                *y += xi * w;
            }
        }
        if relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }
}

#[derive(Clone, Debug)]
struct Mlp([Dense; 3]);

impl Mlp {
    fn new(h: &Head, what: &str) -> Result<Mlp, ImitateError> {
        Ok(Mlp([
            Dense::new(&h.l1, what)?,
            Dense::new(&h.l2, what)?,
            Dense::new(&h.out, what)?,
        ]))
    }

    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let x = self.0[0].forward(x, true);
        let x = self.0[1].forward(&x, true);
        self.0[2].forward(&x, false)
    }
}

/// A [`Policy`] compiled for one observation at a time on one CPU core (see the module docs).
#[derive(Clone, Debug)]
pub struct CpuPolicy {
    height: usize,
    width: usize,
    rgb: Trunk,
    mask: Trunk,
    goal: Dense,
    goal_relative_to_mask: bool,
    fuse1: Dense,
    fuse2: Dense,
    trajectory: Mlp,
    grasp: Mlp,
    goal_skip: Option<Dense>,
}

impl CpuPolicy {
    /// Fold and lay out `policy`'s weights (its running batch-norm statistics included) for
    /// inputs of `width × height` pixels (the policy's own: [`PolicyConfig`]'s).
    ///
    /// [`PolicyConfig`]: crate::net::PolicyConfig
    pub fn compile(
        policy: &Policy,
        width: usize,
        height: usize,
    ) -> Result<CpuPolicy, ImitateError> {
        let e = &policy.encoder;
        let size = (height, width);
        Ok(CpuPolicy {
            height,
            width,
            rgb: Trunk::fold(&e.rgb, size, "the RGB ResNet")?,
            mask: Trunk::fold(&e.mask, size, "the mask ResNet")?,
            goal: Dense::new(&e.goal, "the goal embedding")?,
            goal_relative_to_mask: e.goal_relative_to_mask,
            fuse1: Dense::new(&e.fuse1, "the fuser")?,
            fuse2: Dense::new(&e.fuse2, "the fuser")?,
            trajectory: Mlp::new(&policy.trajectory, "the trajectory head")?,
            grasp: Mlp::new(&policy.grasp, "the grasp head")?,
            goal_skip: match &policy.goal_skip {
                Some(l) => Some(Dense::new(l, "the goal skip")?),
                None => None,
            },
        })
    }

    /// `image` (`[3, height, width]`, normalised as in training), `mask` (`[height, width]`,
    /// 0/1), `goal` (image fractions) → (trajectory `16·6`, grasp logits `K`), as
    /// [`Policy::forward`] for a batch of one.
    pub fn forward(
        &self,
        image: &[f32],
        mask: &[f32],
        goal: [f32; 2],
    ) -> Result<(Vec<f32>, Vec<f32>), ImitateError> {
        let (h, w) = (self.height, self.width);
        if image.len() != 3 * h * w || mask.len() != h * w {
            return Err(ImitateError::Observation(format!(
                "the compiled policy takes {w}×{h} inputs ({} image and {} mask values), \
                 not {} and {}",
                3 * h * w,
                h * w,
                image.len(),
                mask.len()
            )));
        }
        let mut columns = Vec::new();
        let goal_features = self.goal_features(mask, h, w, goal);
        let f_rgb = self.rgb.forward(image, h, w, &mut columns);
        let f_mask = self.mask.forward(mask, h, w, &mut columns);
        let g = self.goal.forward(&goal_features, true);
        let x: Vec<f32> = f_rgb.into_iter().chain(f_mask).chain(g).collect();
        let x = self.fuse1.forward(&x, true);
        let features = self.fuse2.forward(&x, true);
        let mut trajectory = self.trajectory.forward(&features);
        if let Some(skip) = &self.goal_skip {
            for (t, s) in trajectory
                .iter_mut()
                .zip(skip.forward(&goal_features, false))
            {
                *t += s;
            }
        }
        debug_assert_eq!(trajectory.len(), WAYPOINTS * 6);
        Ok((trajectory, self.grasp.forward(&features)))
    }

    /// [`crate::net::Encoder::goal_features`] for one mask.
    fn goal_features(&self, mask: &[f32], h: usize, w: usize, goal: [f32; 2]) -> Vec<f32> {
        if !self.goal_relative_to_mask {
            return goal.to_vec();
        }
        let (mut area, mut sx, mut sy) = (0f64, 0f64, 0f64);
        for y in 0..h {
            for x in 0..w {
                let m = f64::from(mask[y * w + x]);
                area += m;
                sx += m * (x as f64 + 0.5) / w as f64;
                sy += m * (y as f64 + 0.5) / h as f64;
            }
        }
        let area = area + 1e-6;
        let centroid = [(sx / area) as f32, (sy / area) as f32];
        vec![
            goal[0] - 0.5,
            goal[1] - 0.5,
            (goal[0] - centroid[0]) * 2.0,
            (goal[1] - centroid[1]) * 2.0,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::PolicyConfig;
    use burn::module::Module;
    use burn::tensor::{Distribution, TensorData};

    /// Moves every batch norm's running statistics off their initial (0, 1), so folding them
    /// is tested: one training-mode forward pass on the autodiff device updates them.
    fn with_statistics(cfg: &PolicyConfig, seed: u64) -> Policy {
        let device = crate::device().autodiff();
        let p = Policy::seeded(cfg, seed, &device);
        let (h, w) = (cfg.height, cfg.width);
        for _ in 0..3 {
            let _ = p.forward(
                Tensor::random([4, 3, h, w], Distribution::Normal(0.3, 1.5), &device),
                Tensor::random([4, 1, h, w], Distribution::Bernoulli(0.3), &device),
                Tensor::random([4, 2], Distribution::Uniform(0.0, 1.0), &device),
            );
        }
        let p = p.valid();
        let mean = values(p.encoder.rgb.stem_bn.running_mean.value(), "mean").unwrap();
        assert!(mean.iter().any(|m| m.abs() > 1e-3), "the statistics moved");
        p
    }

    fn close(ours: &[f32], burns: &[f32], what: &str) {
        assert_eq!(ours.len(), burns.len(), "{what}");
        let scale = burns.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
        for (i, (a, b)) in ours.iter().zip(burns).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * scale,
                "{what}[{i}]: {a} against burn's {b} (scale {scale})"
            );
        }
    }

    /// The compiled pass computes what burn's inference-mode forward does, for the default
    /// network and for the variants (goal skip, absolute goal, odd input sizes).
    #[test]
    fn the_compiled_policy_computes_the_networks_forward() {
        for (cfg, seed) in [
            (PolicyConfig::default(), 1),
            (
                PolicyConfig {
                    width: 37,
                    height: 29,
                    base_channels: 8,
                    anchors: 5,
                    goal_skip: true,
                    ..PolicyConfig::default()
                },
                2,
            ),
            (
                PolicyConfig {
                    width: 20,
                    height: 9,
                    base_channels: 4,
                    goal_relative_to_mask: false,
                    ..PolicyConfig::default()
                },
                3,
            ),
        ] {
            let mut policy = with_statistics(&cfg, seed);
            if let Some(skip) = policy.goal_skip.as_mut() {
                // Zero at initialisation: give it weights so the test sees it.
                let dims = skip.weight.dims();
                skip.weight = burn::module::Param::from_tensor(Tensor::random(
                    dims,
                    Distribution::Normal(0.0, 0.5),
                    &skip.weight.device(),
                ));
            }
            let (h, w) = (cfg.height, cfg.width);
            let compiled = CpuPolicy::compile(&policy, w, h).unwrap();
            let device = crate::device();
            let image: Vec<f32> = values(
                Tensor::<1>::random([3 * h * w], Distribution::Normal(0.0, 1.0), &device),
                "image",
            )
            .unwrap();
            let mask: Vec<f32> = values(
                Tensor::<1>::random([h * w], Distribution::Bernoulli(0.25), &device),
                "mask",
            )
            .unwrap();
            let goal = [0.31f32, 0.72];
            let (t, g) = policy.forward(
                Tensor::from_data(TensorData::new(image.clone(), [1, 3, h, w]), &device),
                Tensor::from_data(TensorData::new(mask.clone(), [1, 1, h, w]), &device),
                Tensor::from_data(TensorData::new(goal.to_vec(), [1, 2]), &device),
            );
            let (ct, cg) = compiled.forward(&image, &mask, goal).unwrap();
            let what = format!("{}×{} base {}", w, h, cfg.base_channels);
            close(
                &ct,
                &values(t, "t").unwrap(),
                &format!("trajectory, {what}"),
            );
            close(
                &cg,
                &values(g, "g").unwrap(),
                &format!("grasp logits, {what}"),
            );
        }
    }

    /// Large inputs are convolved in bands of output rows; the result is the same as in one
    /// band, for a strided, padded convolution and a shortcut added.
    #[test]
    fn a_convolution_in_bands_is_the_convolution_in_one() {
        let conv = Conv {
            c_in: 3,
            c_out: 5,
            k: 3,
            stride: 2,
            pad: 1,
            weight: (0..5 * 27)
                .map(|i| ((i * 37 % 11) as f32 - 5.0) / 7.0)
                .collect(),
            panels: false,
            bias: vec![0.1, -0.2, 0.3, 0.0, 0.5],
        };
        let (h, w) = (23, 17);
        let x: Vec<f32> = (0..3 * h * w)
            .map(|i| ((i * 13 % 19) as f32) / 19.0)
            .collect();
        let (ho, wo) = conv.out_size(h, w);
        let add: Vec<f32> = (0..5 * ho * wo).map(|i| (i % 7) as f32 - 3.0).collect();
        let mut columns = Vec::new();
        let (whole, ..) = conv.forward_in_bands(&x, h, w, Some(&add), true, &mut columns, 1 << 20);
        for rows in [1, 2, 5] {
            let (banded, ..) =
                conv.forward_in_bands(&x, h, w, Some(&add), true, &mut columns, rows * 27 * wo);
            assert_eq!(whole, banded, "bands of {rows} rows");
        }
        assert!(whole.iter().any(|v| *v > 0.0) && whole.contains(&0.0));
    }
}
