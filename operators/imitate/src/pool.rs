//! ResNet18's max-pool on the CPU, forward and backward.
//!
//! `y[b, c, i, j] = max { x[b, c, s·i + u − p, s·j + v − p] : 0 ≤ u, v < k, inside the map }`,
//! and the backward pass adds each output's gradient to the input its maximum came from (the
//! first in row-major order among equal values). burn-flex's pooling goes through its generic
//! 3-D kernel with an index tensor; this one walks each plane's windows directly and, in the
//! backward pass, finds the maxima again from the input rather than keeping their indices
//! (a pass over a map that is in cache anyway), which took the stem's pool from 4 % of a
//! training step to under 1 %.
//!
//! [`max_pool`] is `MaxPool2d::forward` with this kernel for square, dilation-free,
//! uniformly padded pools on the CPU backend (every other case, and the GPU backends, keep
//! burn's). [`PoolOps`] is a burn backend extension for `flex` and its autodiff wrapper.

use crate::flex::{contiguous4, tensor, values};
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::pool::MaxPool2d;
use burn::tensor::{IntDType, Tensor};

/// A square max-pool without dilation, the same padding on all sides.
#[backend_extension(Flex, Autodiff)]
pub trait PoolOps: Backend {
    /// `x` `[B, C, H, W]` max-pooled over `kernel × kernel` windows `stride` apart, `padding`
    /// on all sides: `[B, C, H_out, W_out]`.
    fn pool_max(
        x: FloatTensor<Self>,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;
    /// The gradient of [`PoolOps::pool_max`] with respect to `x`, given the output's `grad`.
    fn pool_max_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;
}

/// `pool.forward(x)`, with this module's kernel where it applies (see the module docs).
pub fn max_pool(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    match window(pool, &x) {
        Some(w) => Tensor::from_dispatch(<Dispatch as PoolOps>::pool_max(
            x.into_dispatch(),
            w.kernel,
            w.stride,
            w.pad,
        )),
        None => pool.forward(x),
    }
}

/// A pool's square window, stride and padding, where this module computes it: CPU f32,
/// no dilation or ceiling mode, the same padding all round.
fn window(pool: &MaxPool2d, x: &Tensor<4>) -> Option<Window> {
    let [k, k2] = pool.kernel_size;
    let [s, s2] = pool.stride;
    let pad = crate::conv::uniform_padding(&pool.padding)?;
    (crate::adamw::cpu_f32(x)
        && k == k2
        && s == s2
        && k > 0
        && s > 0
        && pad < k
        && pool.dilation == [1, 1]
        && !pool.ceil_mode)
        .then_some(Window::new(k, s, pad))
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Window {
    kernel: usize,
    stride: usize,
    pad: usize,
}

impl Window {
    fn new(kernel: usize, stride: usize, pad: usize) -> Window {
        Window {
            kernel,
            stride,
            pad,
        }
    }

    /// The output side for an input side `n`; `None` where the window does not fit.
    fn out(&self, n: usize) -> Option<usize> {
        Some((n + 2 * self.pad).checked_sub(self.kernel)? / self.stride + 1)
    }

    /// The input range under output `i` along a side of `n`.
    fn span(&self, i: usize, n: usize) -> std::ops::Range<usize> {
        let start = (self.stride * i).saturating_sub(self.pad);
        let end = (self.stride * i + self.kernel)
            .saturating_sub(self.pad)
            .min(n);
        start..end.max(start)
    }

    /// Calls `f(output index, input index of the window's maximum)` for every output pixel of
    /// a `h × w` plane (every window meets the map: `pad < kernel`, checked where a
    /// [`Window`] is made).
    fn each_max(&self, plane: &[f32], h: usize, w: usize, mut f: impl FnMut(usize, usize)) {
        let (Some(ho), Some(wo)) = (self.out(h), self.out(w)) else {
            return;
        };
        for i in 0..ho {
            let rows = self.span(i, h);
            for j in 0..wo {
                let cols = self.span(j, w);
                if rows.is_empty() || cols.is_empty() {
                    continue;
                }
                let first = rows.start * w + cols.start;
                let (mut best, mut at) = (plane[first], first);
                for r in rows.clone() {
                    let from = r * w + cols.start;
                    for (c, &v) in plane[from..r * w + cols.end].iter().enumerate() {
                        if v > best {
                            (best, at) = (v, from + c);
                        }
                    }
                }
                f(i * wo + j, at);
            }
        }
    }
}

fn forward(x: &[f32], [b, c, h, w]: [usize; 4], win: Window) -> Option<(Vec<f32>, [usize; 4])> {
    let (ho, wo) = (win.out(h)?, win.out(w)?);
    let mut y = vec![f32::NEG_INFINITY; b * c * ho * wo];
    for (plane, out) in x.chunks_exact(h * w).zip(y.chunks_exact_mut(ho * wo)) {
        win.each_max(plane, h, w, |o, at| out[o] = plane[at]);
    }
    Some((y, [b, c, ho, wo]))
}

fn backward(x: &[f32], dy: &[f32], [b, c, h, w]: [usize; 4], win: Window) -> Option<Vec<f32>> {
    let (ho, wo) = (win.out(h)?, win.out(w)?);
    if dy.len() != b * c * ho * wo {
        return None;
    }
    let mut dx = vec![0.0f32; x.len()];
    for ((plane, grad), into) in x
        .chunks_exact(h * w)
        .zip(dy.chunks_exact(ho * wo))
        .zip(dx.chunks_exact_mut(h * w))
    {
        win.each_max(plane, h, w, |o, at| into[at] += grad[o]);
    }
    Some(dx)
}

impl PoolOps for Flex {
    fn pool_max(x: FlexTensor, kernel: usize, stride: usize, padding: usize) -> FlexTensor {
        let win = Window::new(kernel, stride, padding);
        let ours = || {
            let (xc, dims) = contiguous4(&x)?;
            let (y, out) = forward(values(&xc)?, dims, win)?;
            Some(tensor(y, &out))
        };
        ours().unwrap_or_else(|| {
            Flex::max_pool2d(
                x.clone(),
                [kernel; 2],
                [stride; 2],
                [padding; 2],
                [1, 1],
                false,
            )
        })
    }

    fn pool_max_backward(
        x: FlexTensor,
        grad: FlexTensor,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        let win = Window::new(kernel, stride, padding);
        let ours = || {
            let (xc, dims) = contiguous4(&x)?;
            let (gc, _) = contiguous4(&grad)?;
            let dx = backward(values(&xc)?, values(&gc)?, dims, win)?;
            Some(tensor(dx, &dims))
        };
        ours().unwrap_or_else(|| {
            let (k, s, p) = ([kernel; 2], [stride; 2], [padding; 2]);
            let pooled =
                Flex::max_pool2d_with_indices(x.clone(), k, s, p, [1, 1], false, IntDType::I64);
            Flex::max_pool2d_with_indices_backward(
                x.clone(),
                k,
                s,
                p,
                [1, 1],
                false,
                grad.clone(),
                pooled.indices,
            )
            .x_grad
        })
    }
}

impl<B: Backend + PoolOps, C: CheckpointStrategy> PoolOps for Autodiff<B, C> {
    fn pool_max(
        x: FloatTensor<Self>,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct PoolMax;

        impl<B: Backend + PoolOps> Backward<B, 1> for PoolMax {
            type State = (NodeId, usize, usize, usize);

            fn backward(
                self,
                ops: Ops<Self::State, 1>,
                grads: &mut Gradients,
                checkpointer: &mut Checkpointer,
            ) {
                let [node_x] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x_state, kernel, stride, padding) = ops.state;
                let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
                if let Some(node) = node_x {
                    let dx = B::pool_max_backward(x, grad, kernel, stride, padding);
                    grads.register::<B>(node.id, dx);
                }
            }
        }

        match PoolMax.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let y = B::pool_max(x.into_primitive(), kernel, stride, padding);
                prep.finish((x_state, kernel, stride, padding), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::pool_max(x.into_primitive(), kernel, stride, padding))
            }
        }
    }

    /// Not differentiated again: the gradients of a training step are constants.
    fn pool_max_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        <Self as AutodiffBackend>::from_inner(B::pool_max_backward(
            x.into_primitive(),
            grad.into_primitive(),
            kernel,
            stride,
            padding,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig2d;
    use burn::nn::pool::MaxPool2dConfig;
    use burn::tensor::Distribution;

    /// Values and the input gradient are burn's, for ResNet's 3×3 stride-2 pool on even and
    /// odd maps, a 2×2 pool without padding, and a map smaller than the window.
    #[test]
    fn the_pool_is_burns_max_pool() {
        let device = crate::device().autodiff();
        for (kernel, stride, pad, h, w) in [
            (3, 2, 1, 24, 32),
            (3, 2, 1, 7, 5),
            (2, 2, 0, 6, 4),
            (3, 1, 1, 1, 2),
        ] {
            let pool = MaxPool2dConfig::new([kernel, kernel])
                .with_strides([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .init();
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &device)
                .require_grad();
            assert!(window(&pool, &x).is_some(), "this module's kernel");
            let (ours, burns) = (max_pool(&pool, x.clone()), pool.forward(x.clone()));
            assert_eq!(ours.dims(), burns.dims());
            let probe = Tensor::<4>::random(burns.dims(), Distribution::Normal(0.0, 1.0), &device);
            let g_ours = (ours.clone() * probe.clone()).sum().backward();
            let g_burns = (burns.clone() * probe).sum().backward();
            let max_diff = |a: Tensor<4>, b: Tensor<4>| (a - b).abs().max().into_scalar::<f32>();
            assert_eq!(
                max_diff(ours, burns),
                0.0,
                "values, {kernel}×{kernel} on {h}×{w}"
            );
            let (da, db) = (
                x.grad(&g_ours).expect("x's gradient"),
                x.grad(&g_burns).unwrap(),
            );
            assert!(
                max_diff(da, db) <= 1e-6,
                "gradient, {kernel}×{kernel} on {h}×{w}"
            );
        }
    }
}
