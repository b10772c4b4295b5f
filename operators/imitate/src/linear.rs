//! The policy's linear layers on the CPU, with their products in [`crate::product`], whose
//! sums are taken in the same order on every CPU, forward and backward:
//!
//! ```text
//! Y = X·W + b        dX = dY·Wᵀ        dW = Xᵀ·dY        db = Σ_rows dY
//! ```
//!
//! burn's `Linear` hands its products to gemm as they come, and two of the policy's would then
//! sum in an order that depends on the CPU: the fuser's 1,056-deep product (`2·512 + 32`
//! inputs, more than one depth block) and the grasp head's input gradient at a handful of
//! samples (few outputs; see `product`). [`forward`] is `Linear::forward` with this product
//! for a 2-D f32 input on the CPU backend; the bias stays burn's broadcast add, whose gradient
//! burn sums one row after the other on every CPU. [`LinearOps`] is a burn backend extension
//! for `flex` and its autodiff wrapper; GPU backends keep burn's `Linear`.

use crate::flex::{contiguous, tensor, values};
use crate::product::{View, product_into};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::Linear;
use burn::tensor::Tensor;

/// A matrix product of 2-D tensors with [`crate::product`]'s sums.
#[backend_extension(Flex, Autodiff)]
pub trait LinearOps: Backend {
    /// `x` `[m, d]` times `w` `[d, n]`: `[m, n]`.
    fn matmul_fixed(x: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradient of [`LinearOps::matmul_fixed`] with respect to `x`, `grad · wᵀ`.
    fn matmul_fixed_x_grad(w: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradient of [`LinearOps::matmul_fixed`] with respect to `w`, `xᵀ · grad`.
    fn matmul_fixed_w_grad(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// `linear.forward(x)` for a batch of rows, `[B, d_in]` → `[B, d_out]`, with this module's
/// product on the CPU backend.
pub fn forward(linear: &Linear, x: Tensor<2>) -> Tensor<2> {
    let weight = linear.weight.val();
    if !(crate::adamw::cpu_f32(&x) && crate::adamw::cpu_f32(&weight)) {
        return linear.forward(x);
    }
    let y = Tensor::from_dispatch(<Dispatch as LinearOps>::matmul_fixed(
        x.into_dispatch(),
        weight.into_dispatch(),
    ));
    match &linear.bias {
        Some(bias) => y + bias.val().unsqueeze(),
        None => y,
    }
}

/// The values of a 2-D f32 tensor, row-major, and its sizes.
fn matrix(t: &FlexTensor) -> Option<(FlexTensor, [usize; 2])> {
    let (t, dims) = contiguous(t)?;
    Some((t, dims.try_into().ok()?))
}

/// `lhs · rhs` (`m × d` times `d × n`) into a fresh `m × n` tensor.
fn product((m, n, d): (usize, usize, usize), lhs: View, rhs: View) -> FlexTensor {
    let mut y = vec![0.0f32; m * n];
    product_into(
        (m, n, d),
        (&mut y, 0, n, 1),
        false,
        lhs,
        rhs,
        rayon::current_num_threads(),
    );
    tensor(y, &[m, n])
}

impl LinearOps for Flex {
    fn matmul_fixed(x: FlexTensor, w: FlexTensor) -> FlexTensor {
        let ours = || {
            let ((xc, [m, d]), (wc, [d2, n])) = (matrix(&x)?, matrix(&w)?);
            (d == d2).then_some(())?;
            let (xv, wv) = (values(&xc)?, values(&wc)?);
            Some(product(
                (m, n, d),
                View::new(xv, 0, d, 1),
                View::new(wv, 0, n, 1),
            ))
        };
        // Another dtype or mismatched sizes: burn's product (which reports what is wrong).
        ours().unwrap_or_else(|| Flex::float_matmul(x.clone(), w.clone()))
    }

    fn matmul_fixed_x_grad(w: FlexTensor, grad: FlexTensor) -> FlexTensor {
        let ours = || {
            let ((wc, [d, n]), (gc, [m, n2])) = (matrix(&w)?, matrix(&grad)?);
            (n == n2).then_some(())?;
            let (wv, gv) = (values(&wc)?, values(&gc)?);
            // wᵀ (`n × d`) read in place: element (j, k) is w[k][j].
            Some(product(
                (m, d, n),
                View::new(gv, 0, n, 1),
                View::new(wv, 0, 1, n),
            ))
        };
        ours().unwrap_or_else(|| {
            Flex::float_matmul(grad.clone(), Flex::float_swap_dims(w.clone(), 0, 1))
        })
    }

    fn matmul_fixed_w_grad(x: FlexTensor, grad: FlexTensor) -> FlexTensor {
        let ours = || {
            let ((xc, [m, d]), (gc, [m2, n])) = (matrix(&x)?, matrix(&grad)?);
            (m == m2).then_some(())?;
            let (xv, gv) = (values(&xc)?, values(&gc)?);
            // xᵀ (`d × m`) read in place: element (k, i) is x[i][k].
            Some(product(
                (d, n, m),
                View::new(xv, 0, 1, d),
                View::new(gv, 0, n, 1),
            ))
        };
        ours().unwrap_or_else(|| {
            Flex::float_matmul(Flex::float_swap_dims(x.clone(), 0, 1), grad.clone())
        })
    }
}

impl<B: Backend + LinearOps, C: CheckpointStrategy> LinearOps for Autodiff<B, C> {
    fn matmul_fixed(x: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct MatmulFixed;

        impl<B: Backend + LinearOps> Backward<B, 2> for MatmulFixed {
            type State = (B::FloatTensorPrimitive, B::FloatTensorPrimitive);

            fn backward(
                self,
                ops: Ops<Self::State, 2>,
                grads: &mut Gradients,
                _checkpointer: &mut Checkpointer,
            ) {
                let [node_x, node_w] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x, w) = ops.state;
                if let Some(node) = node_x {
                    grads.register::<B>(node.id, B::matmul_fixed_x_grad(w, grad.clone()));
                }
                if let Some(node) = node_w {
                    grads.register::<B>(node.id, B::matmul_fixed_w_grad(x, grad));
                }
            }
        }

        match MatmulFixed
            .prepare::<C>([x.node(), w.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (x, w) = (x.into_primitive(), w.into_primitive());
                let y = B::matmul_fixed(x.clone(), w.clone());
                prep.finish((x, w), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::matmul_fixed(x.into_primitive(), w.into_primitive()))
            }
        }
    }

    /// Not differentiated again: the gradients of a training step are constants.
    fn matmul_fixed_x_grad(w: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        <Self as AutodiffBackend>::from_inner(B::matmul_fixed_x_grad(
            w.into_primitive(),
            grad.into_primitive(),
        ))
    }

    fn matmul_fixed_w_grad(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        <Self as AutodiffBackend>::from_inner(B::matmul_fixed_w_grad(
            x.into_primitive(),
            grad.into_primitive(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::Distribution;

    /// Values and all three gradients are burn's `Linear`'s to float rounding, for the fuser's
    /// 1,056-deep layer, a narrow head layer at a few samples and a single row.
    #[test]
    fn the_layer_is_burns_linear() {
        let device = crate::device().autodiff();
        for (rows, d_in, d_out) in [(12, 1056, 512), (4, 64, 8), (1, 32, 96)] {
            let layer = LinearConfig::new(d_in, d_out).init(&device);
            let x = Tensor::<2>::random([rows, d_in], Distribution::Normal(0.0, 1.0), &device)
                .require_grad();
            let (ours, burns) = (forward(&layer, x.clone()), layer.forward(x.clone()));
            assert_eq!(ours.dims(), [rows, d_out]);
            let probe = Tensor::<2>::random([rows, d_out], Distribution::Normal(0.0, 1.0), &device);
            let g_ours = (ours.clone() * probe.clone()).sum().backward();
            let g_burns = (burns.clone() * probe).sum().backward();
            let close = |a: Tensor<2>, b: Tensor<2>, what: &str| {
                let scale = b.clone().abs().max().into_scalar::<f32>().max(1.0);
                let diff = (a - b).abs().max().into_scalar::<f32>();
                assert!(
                    diff <= 1e-5 * scale,
                    "{what} of {rows}×{d_in}→{d_out}: off by {diff}"
                );
            };
            close(ours, burns, "values");
            let grad = |g: &_| x.grad(g).expect("x's gradient");
            close(grad(&g_ours), grad(&g_burns), "input gradient");
            let wgrad = |g: &_| layer.weight.grad(g).expect("the weight gradient");
            close(wgrad(&g_ours), wgrad(&g_burns), "weight gradient");
            let bias = layer.bias.as_ref().expect("a bias");
            let bgrad = |g: &_| bias.grad(g).expect("the bias gradient").unsqueeze::<2>();
            close(bgrad(&g_ours), bgrad(&g_burns), "bias gradient");
        }
    }
}
