//! Batch normalisation's training pass, fused, on the CPU.
//!
//! In training, a batch norm normalises each channel `c` of `x` `[B, C, H, W]` by the batch's
//! own statistics over the `N = B·H·W` values of the channel:
//!
//! ```text
//! μ_c = Σ x / N      σ²_c = Σ (x − μ_c)² / N      x̂ = (x − μ_c) / √(σ²_c + ε)
//! y   = γ_c · x̂ + β_c
//! ∂L/∂β_c = Σ dy     ∂L/∂γ_c = Σ dy · x̂
//! ∂L/∂x   = γ_c / √(σ²_c + ε) · (dy − Σ dy / N − x̂ · Σ dy·x̂ / N)
//! ```
//!
//! burn's CPU backend computes these out of some ten tensor operations each way, each a pass
//! over the activation that writes a new tensor, two of them transposing copies (`[B, C, …]` →
//! `[C, B·…]`): a tenth of a training step. Here each direction is two passes over the
//! channel's planes where they lie: the sums (f32 lanes per plane, f64 across them), then the
//! output. [`batch_norm`] is
//! `BatchNorm::forward` with this training pass: the running statistics are updated as burn
//! updates them, and inference, other backends and other dtypes take burn's own path. The
//! values are the formulas' above; they differ from burn's only in rounding.
//!
//! [`NormOps`] is a burn backend extension for the `flex` CPU backend and its autodiff wrapper
//! (the wrapper is burn's own `batch_norm_train`'s, calling these kernels).

use crate::flex::{contiguous, tensor, values};
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::BatchNorm;
use burn::tensor::Tensor;

/// Batch normalisation with the batch's statistics, and its gradients.
#[backend_extension(Flex, Autodiff)]
pub trait NormOps: Backend {
    /// `x` `[B, C, …]` normalised per channel by its batch statistics, scaled by `gamma` and
    /// shifted by `beta` (`[C]`): `(output, mean, biased variance)`.
    fn norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
    /// The gradients of [`NormOps::norm_train`] with respect to `x`, `gamma` and `beta`,
    /// given the output's gradient `grad` and the statistics it returned.
    fn norm_train_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        variance: FloatTensor<Self>,
        epsilon: f64,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// `bn.forward(x)`, with the training pass fused on the CPU backend (see the module docs).
pub fn batch_norm(bn: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    if !fuses(bn, &x) {
        return bn.forward(x);
    }
    let (y, mean, variance) = <Dispatch as NormOps>::norm_train(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        bn.epsilon,
    );
    let (mean, variance) = (
        Tensor::<1>::from_dispatch(mean),
        Tensor::<1>::from_dispatch(variance),
    );
    // burn's `BatchNorm::forward_train` update.
    let device = mean.device();
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&device);
    let running_var = bn.running_var.value_sync().to_device(&device);
    let running_mean = running_mean
        .mul_scalar(1.0 - m)
        .add(mean.detach().mul_scalar(m));
    let running_var = running_var
        .mul_scalar(1.0 - m)
        .add(variance.detach().mul_scalar(m));
    bn.running_mean.update(running_mean.detach());
    bn.running_var.update(running_var.detach());
    Tensor::from_dispatch(y)
}

/// [`batch_norm`] on a pixel-major map, `[C, H, W, B]` (each channel's values contiguous).
pub fn batch_norm_pixel_major(bn: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    let [c, h, w, b] = x.dims();
    batch_norm(bn, x.reshape([1, c, h * w * b, 1])).reshape([c, h, w, b])
}

/// Whether [`batch_norm`] takes the fused pass: training (an autodiff device and a layer not
/// frozen, as burn decides), f32 on the CPU backend.
fn fuses(bn: &BatchNorm, x: &Tensor<4>) -> bool {
    x.device().is_autodiff()
        && bn.training.is_enabled()
        && crate::adamw::cpu_f32(x)
        && crate::adamw::cpu_f32(&bn.gamma.val())
        && x.dims()[1] == bn.gamma.dims()[0]
}

/// A batch's layout per channel: `b` images of `c` channels of `p` values each.
#[derive(Clone, Copy)]
struct Planes {
    b: usize,
    c: usize,
    p: usize,
}

impl Planes {
    /// From `[B, C, …]`; `None` below rank 2 or for an empty channel.
    fn new(dims: &[usize]) -> Option<Planes> {
        let (b, c) = (*dims.first()?, *dims.get(1)?);
        let p = dims[2..].iter().product();
        (b * p > 0 && c > 0).then_some(Planes { b, c, p })
    }

    /// Every plane in memory order, with its channel.
    fn each<'a>(&self, v: &'a [f32]) -> impl Iterator<Item = (usize, &'a [f32])> + 'a {
        let c = self.c;
        v.chunks_exact(self.p)
            .enumerate()
            .map(move |(i, plane)| (i % c, plane))
    }

    fn count(&self) -> f64 {
        (self.b * self.p) as f64
    }
}

/// Floats summed side by side, so that the sums vectorise: one plane's are short enough for
/// f32 lanes; the planes' totals add up in f64.
const LANES: usize = 8;

/// `(Σ f(a, b), Σ g(a, b))` over a plane's values, in f32 lanes.
fn sums(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> (f32, f32)) -> (f64, f64) {
    let (mut s, mut t) = ([0.0f32; LANES], [0.0f32; LANES]);
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (xa, xb) in ca.zip(cb) {
        for l in 0..LANES {
            let (u, v) = f(xa[l], xb[l]);
            s[l] += u;
            t[l] += v;
        }
    }
    for (l, (&xa, &xb)) in ra.iter().zip(rb).enumerate() {
        let (u, v) = f(xa, xb);
        s[l] += u;
        t[l] += v;
    }
    let total = |v: [f32; LANES]| v.iter().map(|&x| x as f64).sum::<f64>();
    (total(s), total(t))
}

/// `(y, mean, variance)` of the module docs' forward formulas, in two passes over `x` in
/// memory order: the sums, then the output.
fn forward(x: &[f32], gamma: &[f32], beta: &[f32], eps: f64, at: Planes) -> [Vec<f32>; 3] {
    // Sums of `x − k_c`, `k_c` the channel's first value: `σ² = E[(x − k)²] − E[x − k]²`
    // without the cancellation of `E[x²] − μ²` where `μ² ≫ σ²`.
    let shifts: Vec<f32> = (0..at.c).map(|ci| x[ci * at.p]).collect();
    let (mut sum, mut squares) = (vec![0.0f64; at.c], vec![0.0f64; at.c]);
    for (ci, plane) in at.each(x) {
        let k = shifts[ci];
        let (s, q) = sums(plane, plane, |v, _| {
            let d = v - k;
            (d, d * d)
        });
        sum[ci] += s;
        squares[ci] += q;
    }
    let n = at.count();
    let mean: Vec<f64> = (0..at.c)
        .map(|ci| shifts[ci] as f64 + sum[ci] / n)
        .collect();
    let variance: Vec<f64> = (0..at.c)
        .map(|ci| (squares[ci] / n - (sum[ci] / n).powi(2)).max(0.0))
        .collect();
    // (x − μ)·s + β, not x·s + (β − μ·s): the same where σ² is small against μ², without
    // the cancellation.
    let scale: Vec<f32> = (0..at.c)
        .map(|ci| (gamma[ci] as f64 / (variance[ci] + eps).sqrt()) as f32)
        .collect();
    let mut y = Vec::with_capacity(x.len());
    for (ci, plane) in at.each(x) {
        let (m, s, b) = (mean[ci] as f32, scale[ci], beta[ci]);
        y.extend(plane.iter().map(|&v| (v - m) * s + b));
    }
    let f32s = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
    [y, f32s(mean), f32s(variance)]
}

/// `(∂L/∂x, ∂L/∂γ, ∂L/∂β)` of the module docs' formulas, in two passes over `x` and `dy`.
fn backward(
    x: &[f32],
    gamma: &[f32],
    [mean, variance]: [&[f32]; 2],
    eps: f64,
    dy: &[f32],
    at: Planes,
) -> [Vec<f32>; 3] {
    let (mut sum_dy, mut sum_dy_centred) = (vec![0.0f64; at.c], vec![0.0f64; at.c]);
    for ((ci, xs), (_, gs)) in at.each(x).zip(at.each(dy)) {
        let m = mean[ci];
        let (s, t) = sums(xs, gs, |v, g| (g, g * (v - m)));
        sum_dy[ci] += s;
        sum_dy_centred[ci] += t;
    }
    let n = at.count();
    let inv_std: Vec<f64> = variance
        .iter()
        .map(|&v| 1.0 / (v as f64 + eps).sqrt())
        .collect();
    // dx = s·(dy − Σdy/N − x̂·Σdy·x̂/N), x̂ = (x − μ)·inv_std, s = γ·inv_std:
    // s·((dy − m_dy) − (x − μ)·k). The centred gradient first, as burn takes it, so that where
    // dy is its own mean (one value per channel) it is exactly zero, not two large products'
    // rounding.
    let coefficients: Vec<[f32; 3]> = (0..at.c)
        .map(|ci| {
            let k = inv_std[ci].powi(2) * sum_dy_centred[ci] / n;
            let s = gamma[ci] as f64 * inv_std[ci];
            [s as f32, (sum_dy[ci] / n) as f32, k as f32]
        })
        .collect();
    let mut dx = Vec::with_capacity(x.len());
    for ((ci, xs), (_, gs)) in at.each(x).zip(at.each(dy)) {
        let ([s, mean_dy, k], m) = (coefficients[ci], mean[ci]);
        dx.extend(
            xs.iter()
                .zip(gs)
                .map(|(&v, &g)| s * ((g - mean_dy) - (v - m) * k)),
        );
    }
    let dgamma = (0..at.c)
        .map(|ci| (sum_dy_centred[ci] * inv_std[ci]) as f32)
        .collect();
    let dbeta = sum_dy.iter().map(|&v| v as f32).collect();
    [dx, dgamma, dbeta]
}

impl NormOps for Flex {
    fn norm_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let fused = || {
            let (xc, dims) = contiguous(&x)?;
            let ((gc, _), (bc, _)) = (contiguous(&gamma)?, contiguous(&beta)?);
            let (xs, gs, bs) = (values(&xc)?, values(&gc)?, values(&bc)?);
            let at = Planes::new(&dims)?;
            if gs.len() != at.c || bs.len() != at.c {
                return None;
            }
            let [y, mean, variance] = forward(xs, gs, bs, epsilon, at);
            Some((
                tensor(y, &dims),
                tensor(mean, &[at.c]),
                tensor(variance, &[at.c]),
            ))
        };
        // Another dtype or shape: burn's own (which reports what is wrong).
        fused().unwrap_or_else(|| {
            let r = Flex::batch_norm_train(x.clone(), gamma.clone(), beta.clone(), epsilon);
            (r.output, r.mean, r.variance)
        })
    }

    fn norm_train_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        mean: FlexTensor,
        variance: FlexTensor,
        epsilon: f64,
        grad: FlexTensor,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let fused = || {
            let (xc, dims) = contiguous(&x)?;
            let ((gc, _), (mc, _), (vc, _)) = (
                contiguous(&gamma)?,
                contiguous(&mean)?,
                contiguous(&variance)?,
            );
            let (dc, grad_dims) = contiguous(&grad)?;
            let (xs, gs, ms, vs) = (values(&xc)?, values(&gc)?, values(&mc)?, values(&vc)?);
            let dy = values(&dc)?;
            let at = Planes::new(&dims)?;
            if grad_dims != dims || [gs.len(), ms.len(), vs.len()] != [at.c; 3] {
                return None;
            }
            let [dx, dgamma, dbeta] = backward(xs, gs, [ms, vs], epsilon, dy, at);
            Some((
                tensor(dx, &dims),
                tensor(dgamma, &[at.c]),
                tensor(dbeta, &[at.c]),
            ))
        };
        fused().unwrap_or_else(|| {
            let r = Flex::batch_norm_train_backward(
                x.clone(),
                gamma.clone(),
                mean.clone(),
                variance.clone(),
                epsilon,
                grad.clone(),
            );
            (r.x_grad, r.gamma_grad, r.beta_grad)
        })
    }
}

impl<B: Backend + NormOps, C: CheckpointStrategy> NormOps for Autodiff<B, C> {
    fn norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        #[derive(Debug)]
        struct NormTrain;

        impl<B: Backend + NormOps> Backward<B, 3> for NormTrain {
            // The input and gamma are checkpointed; the batch statistics come along as the
            // forward pass computed them.
            type State = (
                NodeId,
                NodeId,
                B::FloatTensorPrimitive,
                B::FloatTensorPrimitive,
                f64,
            );

            fn backward(
                self,
                ops: Ops<Self::State, 3>,
                grads: &mut Gradients,
                checkpointer: &mut Checkpointer,
            ) {
                let [node_x, node_gamma, node_beta] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x_state, gamma_state, mean, variance, epsilon) = ops.state;
                let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
                let gamma =
                    checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(gamma_state);
                let (dx, dgamma, dbeta) =
                    B::norm_train_backward(x, gamma, mean, variance, epsilon, grad);
                if let Some(node) = node_x {
                    grads.register::<B>(node.id, dx);
                }
                if let Some(node) = node_gamma {
                    grads.register::<B>(node.id, dgamma);
                }
                if let Some(node) = node_beta {
                    grads.register::<B>(node.id, dbeta);
                }
            }
        }

        let constant = <Self as AutodiffBackend>::from_inner;
        match NormTrain
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let gamma_state = prep.checkpoint(&gamma);
                let (y, mean, variance) = B::norm_train(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    epsilon,
                );
                let state = (
                    x_state,
                    gamma_state,
                    mean.clone(),
                    variance.clone(),
                    epsilon,
                );
                (prep.finish(state, y), constant(mean), constant(variance))
            }
            OpsKind::UnTracked(prep) => {
                let (y, mean, variance) = B::norm_train(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    epsilon,
                );
                (prep.finish(y), constant(mean), constant(variance))
            }
        }
    }

    /// Not differentiated again: the gradients of a training step are constants.
    fn norm_train_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        variance: FloatTensor<Self>,
        epsilon: f64,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let (dx, dgamma, dbeta) = B::norm_train_backward(
            x.into_primitive(),
            gamma.into_primitive(),
            mean.into_primitive(),
            variance.into_primitive(),
            epsilon,
            grad.into_primitive(),
        );
        let constant = <Self as AutodiffBackend>::from_inner;
        (constant(dx), constant(dgamma), constant(dbeta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::BatchNormConfig;
    use burn::tensor::Distribution;

    /// Output, gradients (input, γ, β) and running statistics are burn's, on the policy's
    /// map shapes, a single image, and a channel whose values are all alike.
    #[test]
    fn the_fused_pass_is_burns_batch_norm() {
        let device = crate::device().autodiff();
        for (b, c, h, w) in [(3, 4, 5, 6), (2, 8, 2, 2), (1, 3, 1, 1), (4, 2, 12, 16)] {
            // Not the initial γ = 1, β = 0, so that both enter the values.
            let gamma = Tensor::<1>::random([c], Distribution::Uniform(0.5, 1.5), &device);
            let beta = Tensor::<1>::random([c], Distribution::Normal(0.0, 1.0), &device);
            let layer = || {
                let mut bn = BatchNormConfig::new(c).init(&device);
                bn.gamma = burn::module::Param::from_tensor(gamma.clone());
                bn.beta = burn::module::Param::from_tensor(beta.clone());
                bn
            };
            let (ours, burns) = (layer(), layer());
            let mut x = Tensor::<4>::random([b, c, h, w], Distribution::Normal(2.0, 3.0), &device);
            if b * h * w > 1 {
                // Channel 0 constant: variance 0, the ε alone.
                x = x.slice_assign(
                    [0..b, 0..1, 0..h, 0..w],
                    Tensor::ones([b, 1, h, w], &device),
                );
            }
            let x = x.require_grad();
            assert!(fuses(&ours, &x), "the fused pass");
            let probe = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &device);
            let y_ours = batch_norm(&ours, x.clone());
            let y_burns = burns.forward(x.clone());
            let g_ours = (y_ours.clone() * probe.clone()).sum().backward();
            let g_burns = (y_burns.clone() * probe).sum().backward();
            let close = |ours: Tensor<1>, burns: Tensor<1>, what: &str| {
                let scale = burns.clone().abs().max().into_scalar::<f32>().max(1.0);
                let diff = (ours - burns).abs().max().into_scalar::<f32>();
                assert!(
                    diff <= 2e-5 * scale,
                    "{what}: {diff} (scale {scale}) at {b}×{c}×{h}×{w}"
                );
            };
            let flat = |t: Tensor<4>| t.flatten::<1>(0, 3);
            close(flat(y_ours), flat(y_burns), "output");
            close(
                flat(x.grad(&g_ours).expect("x's gradient")),
                flat(x.grad(&g_burns).expect("x's gradient")),
                "input gradient",
            );
            for (what, p, q) in [
                ("γ's gradient", &ours.gamma, &burns.gamma),
                ("β's gradient", &ours.beta, &burns.beta),
            ] {
                close(
                    p.val().grad(&g_ours).expect("a gradient"),
                    q.val().grad(&g_burns).expect("a gradient"),
                    what,
                );
            }
            close(
                ours.running_mean.value(),
                burns.running_mean.value(),
                "running mean",
            );
            close(
                ours.running_var.value(),
                burns.running_var.value(),
                "running variance",
            );
        }
    }
}
