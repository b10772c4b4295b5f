//! ResNet18's 3×3, stride-1 convolutions on the CPU as nine products, one per kernel tap,
//! none of them with the padding's zeros; forward and backward, for training.
//!
//! At the policy's 64×48 input, ResNet18's later stages run on maps of 4×3 and 2×2 pixels,
//! where most of an im2col convolution's multiply-adds are with the zero padding: on a 2×2 map
//! a 3×3 filter overlaps the image in 16 of its 36 tap–pixel pairs (stage 4: 56 % of the
//! products are with zeros, stage 3: 33 %, stages 1–2: 10–19 %). Here tap `τ` (offset `δ_τ`)
//! contributes only over the rectangle `R_τ` of output pixels whose input under it lies in the
//! map, over the whole batch at once:
//!
//! ```text
//! Y[:, R_τ]        += W_τ  · X[:, R_τ + δ_τ]        W_τ = W[:, :, τ]  (C_out × C_in)
//! dX[:, R_τ + δ_τ] += W_τᵀ · dY[:, R_τ]
//! dW[:, :, τ]       = dY[:, R_τ] · X[:, R_τ + δ_τ]ᵀ
//! ```
//!
//! each a matrix product (`gemm`'s, the kernels burn-flex calls) between the weights read in
//! place and the shifted rectangle gathered once (`C × B·|R_τ|`). The multiply-adds are the
//! convolution's own minus those with zeros, and the sums are the same ones taken in another
//! order, so values and gradients agree with burn's convolution to float rounding (the tests:
//! within `1e-5` of the largest value).
//!
//! [`conv3x3`] is a burn backend extension ([`TapOps`]) for the `flex` CPU backend and its
//! autodiff wrapper, so it takes part in burn's graph like any of its operations, with this
//! backward pass; `conv::forward` routes every 3×3 stride-1 convolution on CPU f32 tensors
//! here (GPU backends keep their own kernels).
//!
//! Tried and dropped: Winograd's F(2×2, 3×3) (2.25× fewer multiply-adds than a direct
//! convolution on every map) for the stages 1–2 maps, with its own backward pass. It halved
//! the time in the products, but its input and output transforms, a pass over memory 4× the
//! size of the map each, cost more than that saved at these channel counts: a training step
//! took 545–635 ms against 506–544 ms with tap products on every map.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, AutodiffBackend, Backend, Dispatch, Flex, TensorMetadata, backend_extension,
};
use burn::tensor::ops::ConvOptions;
use burn::tensor::{DType, Shape, Tensor, TensorData};

/// A 3×3 convolution, stride 1, padding 1, no bias, with its own backward pass.
#[backend_extension(Flex, Autodiff)]
pub trait TapOps: Backend {
    /// `x` `[B, C_in, H, W]` convolved with `weight` `[C_out, C_in, 3, 3]`: `[B, C_out, H, W]`.
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradients of `conv3x3(x, weight)` with respect to `x` and `weight`, given the
    /// output's gradient `grad`.
    fn conv3x3_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// `x` `[B, C_in, H, W]` convolved with `weight` `[C_out, C_in, 3, 3]`, stride 1, padding 1.
/// The tensors must be f32 on the CPU backend (see `conv::forward`).
pub fn conv3x3(x: Tensor<4>, weight: Tensor<4>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TapOps>::conv3x3(
        x.into_dispatch(),
        weight.into_dispatch(),
    ))
}

fn options() -> ConvOptions<2> {
    ConvOptions::new([1, 1], [1, 1], [1, 1], 1)
}

/// A contiguous 4-D f32 flex tensor (a copy only where `t` was a strided view) and its sizes;
/// `None` for another dtype or rank.
fn floats(t: &FlexTensor) -> Option<(FlexTensor, [usize; 4])> {
    // flex's own f32 is `Flex32`: the same bytes.
    if !matches!(t.dtype(), DType::F32 | DType::Flex32) {
        return None;
    }
    let dims: [usize; 4] = t.shape().as_slice().try_into().ok()?;
    let t = t.to_contiguous();
    slice(&t)?;
    Some((t, dims))
}

/// The values of a contiguous f32 tensor.
fn slice(t: &FlexTensor) -> Option<&[f32]> {
    let all: &[f32] = bytemuck::try_cast_slice(t.bytes()).ok()?;
    let (start, end) = t.layout().contiguous_offsets()?;
    all.get(start..end)
}

fn tensor(values: Vec<f32>, dims: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, Shape::from(dims.to_vec())))
}

impl TapOps for Flex {
    fn conv3x3(x: FlexTensor, weight: FlexTensor) -> FlexTensor {
        let taps = || {
            let (xc, [b, c, h, w]) = floats(&x)?;
            let (wc, [k, c2, kh, kw]) = floats(&weight)?;
            if c != c2 || [kh, kw] != [3, 3] {
                return None;
            }
            let y = Geometry { b, c, k, h, w }.forward(slice(&xc)?, slice(&wc)?);
            Some(tensor(y, [b, k, h, w]))
        };
        // Another dtype or shape: burn's own convolution (which reports what is wrong).
        taps().unwrap_or_else(|| Flex::conv2d(x.clone(), weight.clone(), None, options()))
    }

    fn conv3x3_backward(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
    ) -> (FlexTensor, FlexTensor) {
        let taps = || {
            let (xc, [b, c, h, w]) = floats(&x)?;
            let (wc, [k, c2, kh, kw]) = floats(&weight)?;
            let (gc, dims) = floats(&grad)?;
            if c != c2 || [kh, kw] != [3, 3] || dims != [b, k, h, w] {
                return None;
            }
            let geometry = Geometry { b, c, k, h, w };
            let (dx, dw) = geometry.backward(slice(&xc)?, slice(&wc)?, slice(&gc)?);
            Some((tensor(dx, [b, c, h, w]), tensor(dw, [k, c, 3, 3])))
        };
        taps().unwrap_or_else(|| {
            (
                Flex::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), options()),
                Flex::conv2d_weight_backward(x.clone(), weight.clone(), grad.clone(), options()),
            )
        })
    }
}

impl<B: Backend + TapOps, C: CheckpointStrategy> TapOps for Autodiff<B, C> {
    fn conv3x3(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct Conv3x3;

        impl<B: Backend + TapOps> Backward<B, 2> for Conv3x3 {
            type State = (
                burn::backend::autodiff::NodeId,
                burn::backend::autodiff::NodeId,
            );

            fn backward(
                self,
                ops: Ops<Self::State, 2>,
                grads: &mut Gradients,
                checkpointer: &mut Checkpointer,
            ) {
                let [node_x, node_weight] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x_state, weight_state) = ops.state;
                let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
                let weight =
                    checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(weight_state);
                let (dx, dw) = B::conv3x3_backward(x, weight, grad);
                if let Some(node) = node_x {
                    grads.register::<B>(node.id, dx);
                }
                if let Some(node) = node_weight {
                    grads.register::<B>(node.id, dw);
                }
            }
        }

        match Conv3x3
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                let out = B::conv3x3(x.into_primitive(), weight.into_primitive());
                prep.finish((x_state, weight_state), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::conv3x3(x.into_primitive(), weight.into_primitive()))
            }
        }
    }

    /// Not differentiated again: the gradients of a training step are constants.
    fn conv3x3_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (dx, dw) = B::conv3x3_backward(
            x.into_primitive(),
            weight.into_primitive(),
            grad.into_primitive(),
        );
        (
            <Self as AutodiffBackend>::from_inner(dx),
            <Self as AutodiffBackend>::from_inner(dw),
        )
    }
}

/// One convolution's sizes: batch, input and output channels, map height and width.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    b: usize,
    c: usize,
    k: usize,
    h: usize,
    w: usize,
}

/// One kernel tap's share of a convolution: the output pixels whose input under the tap lies
/// inside the map (a rectangle), and the shift to that input.
#[derive(Clone, Copy, Debug)]
struct Tap {
    /// The tap's index in a `3×3` filter (`3·i + j`).
    index: usize,
    /// Output rows `y0..y1` and columns `x0..x1` read input `(y + dy, x + dx)`.
    y0: usize,
    y1: usize,
    x0: usize,
    x1: usize,
    dy: isize,
    dx: isize,
}

impl Tap {
    fn all(h: usize, w: usize) -> impl Iterator<Item = Tap> {
        (0..9).filter_map(move |index| {
            let (dy, dx) = ((index / 3) as isize - 1, (index % 3) as isize - 1);
            let range = |d: isize, n: usize| {
                let lo = (-d).max(0) as usize;
                let hi = (n as isize - d).min(n as isize).max(0) as usize;
                (lo, hi.max(lo))
            };
            let ((y0, y1), (x0, x1)) = (range(dy, h), range(dx, w));
            (y1 > y0 && x1 > x0).then_some(Tap {
                index,
                y0,
                y1,
                x0,
                x1,
                dy,
                dx,
            })
        })
    }

    fn pixels(&self) -> usize {
        (self.y1 - self.y0) * (self.x1 - self.x0)
    }

    /// `[channels][B·pixels]`: each channel's values over the tap's output rectangle, read
    /// `shift`ed (by the tap's offset, for the input; unshifted, for an output's gradient).
    fn gather(
        &self,
        x: &[f32],
        (b, channels, h, w): (usize, usize, usize, usize),
        shift: bool,
    ) -> Vec<f32> {
        let n = b * self.pixels();
        let (sy, sx) = if shift { (self.dy, self.dx) } else { (0, 0) };
        let mut out = vec![0.0f32; channels * n];
        for (ci, out) in out.chunks_mut(n).enumerate() {
            let mut o = 0;
            for bi in 0..b {
                let plane = &x[(bi * channels + ci) * h * w..][..h * w];
                for y in self.y0..self.y1 {
                    let yy = (y as isize + sy) as usize;
                    let row = &plane[yy * w..][..w];
                    let from = (self.x0 as isize + sx) as usize;
                    let len = self.x1 - self.x0;
                    out[o..o + len].copy_from_slice(&row[from..from + len]);
                    o += len;
                }
            }
        }
        out
    }

    /// Adds `values` (`[channels][B·pixels]`, as [`Tap::gather`] lays them out) into `x` over
    /// the tap's rectangle, `shift`ed as in [`Tap::gather`].
    fn scatter_add(
        &self,
        values: &[f32],
        x: &mut [f32],
        (b, channels, h, w): (usize, usize, usize, usize),
        shift: bool,
    ) {
        let n = b * self.pixels();
        let (sy, sx) = if shift { (self.dy, self.dx) } else { (0, 0) };
        for (ci, values) in values.chunks(n).enumerate().take(channels) {
            let mut o = 0;
            for bi in 0..b {
                let plane = &mut x[(bi * channels + ci) * h * w..][..h * w];
                for y in self.y0..self.y1 {
                    let yy = (y as isize + sy) as usize;
                    let from = (self.x0 as isize + sx) as usize;
                    let len = self.x1 - self.x0;
                    for (out, v) in plane[yy * w + from..][..len]
                        .iter_mut()
                        .zip(&values[o..o + len])
                    {
                        *out += *v;
                    }
                    o += len;
                }
            }
        }
    }
}

impl Geometry {
    /// The convolution as nine products, one per kernel tap, each over only the pixels whose
    /// input under that tap is inside the map (no product with the padding's zeros):
    /// `Y[:, R_τ] += W_τ · X[:, R_τ + δ_τ]`.
    fn forward(&self, x: &[f32], weight: &[f32]) -> Vec<f32> {
        let Geometry { b, c, k, h, w } = *self;
        let mut y = vec![0.0f32; b * k * h * w];
        for tap in Tap::all(h, w) {
            let n = b * tap.pixels();
            let columns = tap.gather(x, (b, c, h, w), true);
            let mut out = vec![0.0f32; k * n];
            product(
                (k, n, c),
                &mut out,
                View::new(weight, tap.index, 9 * c, 9),
                View::new(&columns, 0, n, 1),
            );
            tap.scatter_add(&out, &mut y, (b, k, h, w), false);
        }
        y
    }

    /// The gradients of [`Geometry::forward`]: per tap, `dX[:, R_τ + δ_τ] += W_τᵀ ·
    /// dY[:, R_τ]` and `dW_τ = dY[:, R_τ] · X[:, R_τ + δ_τ]ᵀ`.
    fn backward(&self, x: &[f32], weight: &[f32], dy: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let Geometry { b, c, k, h, w } = *self;
        let mut dx = vec![0.0f32; b * c * h * w];
        let mut dw = vec![0.0f32; k * c * 9];
        for tap in Tap::all(h, w) {
            let n = b * tap.pixels();
            let columns = tap.gather(x, (b, c, h, w), true);
            let grad = tap.gather(dy, (b, k, h, w), false);
            let mut back = vec![0.0f32; c * n];
            product(
                (c, n, k),
                &mut back,
                View::new(weight, tap.index, 9, 9 * c),
                View::new(&grad, 0, n, 1),
            );
            tap.scatter_add(&back, &mut dx, (b, c, h, w), true);
            product_into(
                (k, c, n),
                (&mut dw, tap.index, 9 * c, 9),
                View::new(&grad, 0, n, 1),
                View::new(&columns, 0, 1, n),
            );
        }
        (dx, dw)
    }
}

/// A matrix read from a buffer: element `(i, j)` at `offset + i·row + j·col`.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    offset: usize,
    row: usize,
    col: usize,
}

impl<'a> View<'a> {
    fn new(data: &'a [f32], offset: usize, row: usize, col: usize) -> View<'a> {
        View {
            data,
            offset,
            row,
            col,
        }
    }

    /// Whether a `rows × cols` matrix lies inside the buffer.
    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0
            || cols == 0
            || self.offset + (rows - 1) * self.row + (cols - 1) * self.col < self.data.len()
    }
}

/// `dst` (`m × n`, row-major) `= lhs (m × d) · rhs (d × n)`.
fn product(shape: (usize, usize, usize), dst: &mut [f32], lhs: View, rhs: View) {
    let n = shape.1;
    product_into(shape, (dst, 0, n, 1), lhs, rhs);
}

/// `dst = lhs · rhs` into a strided `dst` (`(buffer, offset, row stride, column stride)`), on
/// all of the current rayon pool's threads (a training step runs each ResNet on its own pool,
/// `crate::branches`).
fn product_into(
    (m, n, d): (usize, usize, usize),
    (dst, offset, row, col): (&mut [f32], usize, usize, usize),
    lhs: View,
    rhs: View,
) {
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    let out = View::new(dst, offset, row, col);
    assert!(
        out.fits(m, n) && lhs.fits(m, d) && rhs.fits(d, n),
        "a convolution product's operands lie outside their buffers"
    );
    if m == 0 || n == 0 {
        return;
    }
    if d == 0 {
        for i in 0..m {
            for j in 0..n {
                dst[offset + i * row + j * col] = 0.0;
            }
        }
        return;
    }
    // SAFETY: every element of the three matrices lies inside its slice (checked above), and
    // `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            d,
            dst.as_mut_ptr().add(offset),
            col as isize,
            row as isize,
            false,
            lhs.data.as_ptr().add(lhs.offset),
            lhs.col as isize,
            lhs.row as isize,
            rhs.data.as_ptr().add(rhs.offset),
            rhs.col as isize,
            rhs.row as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Distribution;

    /// Values and both gradients are those of burn's convolution, on the map sizes the
    /// policy's stages run at (16×12 … 2×2), odd sizes and a single pixel.
    #[test]
    fn the_tap_products_are_the_convolution() {
        let device = crate::device().autodiff();
        for (cin, cout, h, w, batch) in [
            (8, 6, 2, 2, 3),
            (5, 7, 3, 4, 2),
            (4, 3, 5, 6, 2),
            (6, 5, 12, 16, 2),
            (3, 2, 7, 5, 1),
            (2, 3, 1, 1, 2),
            (3, 4, 1, 5, 2),
        ] {
            let conv = Conv2dConfig::new([cin, cout], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_bias(false)
                .init(&device);
            let x =
                Tensor::<4>::random([batch, cin, h, w], Distribution::Normal(0.0, 1.0), &device)
                    .require_grad();
            let ours = conv3x3(x.clone(), conv.weight.val());
            let burns = conv.forward(x.clone());
            assert_eq!(ours.dims(), burns.dims());
            let probe = Tensor::<4>::random(burns.dims(), Distribution::Normal(0.0, 1.0), &device);
            let g_ours = (ours.clone() * probe.clone()).sum().backward();
            let g_burns = (burns.clone() * probe.clone()).sum().backward();
            let close = |a: Tensor<4>, b: Tensor<4>, what: &str| {
                let scale = b.clone().abs().max().into_scalar::<f32>().max(1e-3);
                let diff = (a - b).abs().max().into_scalar::<f32>();
                assert!(
                    diff <= 1e-5 * scale.max(1.0),
                    "{what}: {diff} (scale {scale}) for {cin}→{cout} {h}×{w}"
                );
            };
            close(ours, burns.clone(), "output");
            close(
                x.grad(&g_ours).expect("x's gradient"),
                x.grad(&g_burns).expect("x's gradient"),
                "input gradient",
            );
            close(
                conv.weight
                    .val()
                    .grad(&g_ours)
                    .expect("the weights' gradient"),
                conv.weight
                    .val()
                    .grad(&g_burns)
                    .expect("the weights' gradient"),
                "weight gradient",
            );
            // The same from the kernels themselves (so not from burn's fallback).
            let values = |t: Tensor<4>| {
                t.into_data()
                    .convert::<f32>()
                    .try_into_vec::<f32>()
                    .unwrap()
            };
            let tensor = |v: Vec<f32>, dims: [usize; 4]| {
                Tensor::<4>::from_data(TensorData::new(v, dims), &device)
            };
            let geometry = Geometry {
                b: batch,
                c: cin,
                k: cout,
                h,
                w,
            };
            let (xs, ws) = (values(x.clone().inner()), values(conv.weight.val().inner()));
            let dy = values(probe.inner());
            let (y, (dx, dw)) = (geometry.forward(&xs, &ws), geometry.backward(&xs, &ws, &dy));
            close(
                tensor(y, [batch, cout, h, w]),
                burns.clone(),
                "kernels: output",
            );
            close(
                tensor(dx, [batch, cin, h, w]),
                x.grad(&g_burns).expect("x's gradient"),
                "kernels: input gradient",
            );
            close(
                tensor(dw, [cout, cin, 3, 3]),
                conv.weight
                    .val()
                    .grad(&g_burns)
                    .expect("the weights' gradient"),
                "kernels: weight gradient",
            );
        }
    }

    /// Without autodiff (inference through burn, the frozen features) it is the same op.
    #[test]
    fn it_runs_on_the_plain_cpu_backend() {
        let device = crate::device();
        let conv = Conv2dConfig::new([4, 5], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_bias(false)
            .init(&device);
        let x = Tensor::<4>::random([2, 4, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let diff = (conv3x3(x.clone(), conv.weight.val()) - conv.forward(x))
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(diff <= 1e-5, "{diff}");
    }
}
