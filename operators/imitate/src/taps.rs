//! ResNet18's convolutions on the CPU: past the stem as one product per kernel tap, none of
//! them with the padding's zeros, the stems as one im2col product; forward and backward.
//!
//! At the policy's 64×48 input, ResNet18's later stages run on maps of 4×3 and 2×2 pixels,
//! where most of an im2col convolution's multiply-adds are with the zero padding: on a 2×2 map
//! a 3×3 filter overlaps the image in 16 of its 36 tap–pixel pairs (stage 4: 56 % of the
//! products are with zeros, stage 3: 33 %, stages 1–2: 10–19 %). Here tap `τ` contributes only
//! over the rectangle `R_τ` of output pixels whose input under it, `stride·p + τ − padding`,
//! lies in the map (`X[:, R_τ ⊕ τ]`), over the whole batch at once:
//!
//! ```text
//! Y[:, R_τ]      += W_τ  · X[:, R_τ ⊕ τ]        W_τ = W[:, :, τ]  (C_out × C_in)
//! dX[:, R_τ ⊕ τ] += W_τᵀ · dY[:, R_τ]
//! dW[:, :, τ]     = dY[:, R_τ] · X[:, R_τ ⊕ τ]ᵀ
//! ```
//!
//! each a matrix product ([`crate::product`]'s: gemm's kernels, with sums taken in the same
//! order on every CPU). The products run on maps
//! laid out pixel-major with the batch innermost, `[C][H][W][B]`: a row of a tap's rectangle
//! is then `len·B` contiguous values of every channel, so a stride-1 tap reads its input and
//! accumulates its output in place, row by row (all rows at once where they are whole rows of
//! the map), with nothing gathered or scattered; a strided tap gathers its input in runs of `B`
//! values. A layer takes and gives `[B, C, H, W]` (one transpose each way) or, with
//! `pixel_major`, the pixel-major maps themselves ([`conv2d_pixel_major`]: `net` keeps
//! ResNet18's stages so on the CPU). Wide products read the weights from a tap-by-tap copy,
//! which a training forward pass hands to its backward pass ([`TapOps::tap_conv_training`]);
//! narrow ones read them where they lie; the temporaries come from a per-thread scratch that
//! later convolutions reuse. The multiply-adds are the convolution's own less those with
//! zeros, the same sums taken in another order, so values and gradients agree with burn's
//! convolution to float rounding (the tests: within `1e-5` of the largest value).
//!
//! A tap's product is only `C_in` deep, so a layer of fewer than `conv::MIN_TAP_DEPTH` input
//! channels (the stems, on 3 and 1) is lowered instead to one product over its im2col columns,
//! `Y = W · columns`, `dW = dY · columnsᵀ`, and skips the input gradient where its input needs
//! none ([`TapOps::tap_conv_weight_backward`]: an image).
//!
//! [`conv2d`] is a burn backend extension ([`TapOps`]) for the `flex` CPU backend and its
//! autodiff wrapper, so it takes part in burn's graph like any of its operations, with this
//! backward pass; `conv::forward` routes the layers here (GPU backends keep their own
//! kernels).
//!
//! Tried and dropped: Winograd's F(2×2, 3×3) (2.25× fewer multiply-adds than a direct
//! convolution on every map) for the stages 1–2 maps, with its own backward pass. It halved
//! the time in the products, but its input and output transforms, a pass over memory 4× the
//! size of the map each, cost more than that saved at these channel counts: a training step
//! took 545–635 ms against 506–544 ms with tap products on every map.

use crate::flex::{contiguous4, tensor, values};
use crate::product::View;
use burn::backend::autodiff::NodeId;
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

/// A convolution without bias, dilation or groups, with a square kernel, stride and padding,
/// and its own backward pass.
#[backend_extension(Flex, Autodiff)]
pub trait TapOps: Backend {
    /// `x` `[B, C_in, H, W]` convolved with `weight` `[C_out, C_in, k, k]`, `stride`,
    /// `padding` on all four sides: `[B, C_out, H_out, W_out]`; with `pixel_major`, `x` is
    /// `[C_in, H, W, B]` and the output `[C_out, H_out, W_out, B]`.
    fn tap_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FloatTensor<Self>;
    /// [`TapOps::tap_conv`] for training: also the weights as its products read them, a
    /// `[k·k, C_out, C_in]` tap-by-tap copy or `weight` itself, for the backward pass to read
    /// again rather than copy again.
    fn tap_conv_training(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The gradients of `tap_conv(x, weight, stride, padding)` with respect to `x` and
    /// `weight`, given the output's gradient `grad`; `weight` may be the tap-by-tap copy
    /// [`TapOps::tap_conv_training`] kept (the gradient is `[C_out, C_in, k, k]` either way).
    fn tap_conv_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The gradient of `tap_conv(x, weight, stride, padding)` with respect to `weight` alone
    /// (for a layer whose input needs none: the stems).
    fn tap_conv_weight_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FloatTensor<Self>;
}

/// `x` `[B, C_in, H, W]` convolved with `weight` `[C_out, C_in, k, k]` (square `stride`, the
/// same `padding` on all sides) as tap products. The tensors must be f32 on the CPU backend
/// (see `conv::forward`).
pub fn conv2d(x: Tensor<4>, weight: Tensor<4>, stride: usize, padding: usize) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TapOps>::tap_conv(
        x.into_dispatch(),
        weight.into_dispatch(),
        stride,
        padding,
        false,
    ))
}

/// [`conv2d`] on pixel-major maps: `x` `[C_in, H, W, B]` → `[C_out, H_out, W_out, B]` (no
/// transpose in or out; see `net`, which keeps ResNet18's maps so past the stem).
pub fn conv2d_pixel_major(
    x: Tensor<4>,
    weight: Tensor<4>,
    stride: usize,
    padding: usize,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TapOps>::tap_conv(
        x.into_dispatch(),
        weight.into_dispatch(),
        stride,
        padding,
        true,
    ))
}

/// `[C, H, W, B]` ↔ `[B, C, H, W]` sizes.
fn batch_first([c, h, w, b]: [usize; 4]) -> [usize; 4] {
    [b, c, h, w]
}

fn batch_last([b, c, h, w]: [usize; 4]) -> [usize; 4] {
    [c, h, w, b]
}

/// The geometry of a layer on `x` of sizes `xd` (pixel-major or not).
fn geometry(
    xd: [usize; 4],
    wd: [usize; 4],
    stride: usize,
    padding: usize,
    pixel_major: bool,
) -> Option<Geometry> {
    let xd = if pixel_major { batch_first(xd) } else { xd };
    let mut g = Geometry::new(xd, wd, stride, padding)?;
    g.pixel_major_io = pixel_major;
    Some(g)
}

/// Sizes of a map as the caller lays it out.
fn as_laid_out(dims: [usize; 4], pixel_major: bool) -> [usize; 4] {
    if pixel_major { batch_last(dims) } else { dims }
}

/// `f` (burn's convolution: the fallback for another dtype) on a map that may be
/// pixel-major, its result laid out as the map.
fn burns(
    x: &FlexTensor,
    pixel_major: bool,
    f: impl FnOnce(FlexTensor) -> FlexTensor,
) -> FlexTensor {
    use burn::backend::ops::FloatTensorOps;
    let y = f(batch_first_tensor(x, pixel_major));
    if pixel_major {
        Flex::float_permute(y, &[1, 2, 3, 0])
    } else {
        y
    }
}

fn options(stride: usize, padding: usize) -> ConvOptions<2> {
    ConvOptions::new([stride; 2], [padding; 2], [1, 1], 1)
}

/// A layer's weights as a backward pass gets them: `[K, C, k, k]`, or the `[k·k, K, C]` copy
/// [`TapOps::tap_conv_training`] kept, with the `[K, C, k, k]` sizes either way.
fn weights_of(t: &FlexTensor) -> Option<(FlexTensor, [usize; 4])> {
    if let Ok([kk, k, c]) = <[usize; 3]>::try_from(t.shape().as_slice()) {
        if t.dtype() != DType::F32 {
            return None;
        }
        let kernel = (1..=kk).find(|n| n * n == kk)?;
        let t = t.to_contiguous();
        values(&t)?;
        return Some((t, [k, c, kernel, kernel]));
    }
    contiguous4(t)
}

impl TapOps for Flex {
    fn tap_conv(
        x: FlexTensor,
        weight: FlexTensor,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FlexTensor {
        let taps = || {
            let (xc, xd) = contiguous4(&x)?;
            let (wc, wd) = contiguous4(&weight)?;
            let g = geometry(xd, wd, stride, padding, pixel_major)?;
            let y = g.forward(values(&xc)?, values(&wc)?)?;
            Some(tensor(y, &as_laid_out(g.output(), pixel_major)))
        };
        // Another dtype or shape: burn's own convolution (which reports what is wrong).
        taps().unwrap_or_else(|| {
            burns(&x, pixel_major, |x| {
                Flex::conv2d(x, weight.clone(), None, options(stride, padding))
            })
        })
    }

    fn tap_conv_training(
        x: FlexTensor,
        weight: FlexTensor,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FlexTensor, FlexTensor) {
        let taps = || {
            let (xc, xd) = contiguous4(&x)?;
            let (wc, wd) = contiguous4(&weight)?;
            let g = geometry(xd, wd, stride, padding, pixel_major)?;
            let weights = g.weights(values(&wc)?);
            let y = g.forward_with(values(&xc)?, &weights)?;
            let kept = match weights.data {
                Layout::ByTap(copy) => {
                    let kk = g.kernel * g.kernel;
                    FlexTensor::from_data(TensorData::new(
                        copy.into_vec(),
                        Shape::from(vec![kk, g.k, g.c]),
                    ))
                }
                _ => weight.clone(),
            };
            Some((tensor(y, &as_laid_out(g.output(), pixel_major)), kept))
        };
        taps().unwrap_or_else(|| {
            let y = Self::tap_conv(x.clone(), weight.clone(), stride, padding, pixel_major);
            (y, weight.clone())
        })
    }

    fn tap_conv_backward(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FlexTensor, FlexTensor) {
        let taps = || {
            let (xc, xd) = contiguous4(&x)?;
            let (wc, wd) = weights_of(&weight)?;
            let (gc, gd) = contiguous4(&grad)?;
            let g = geometry(xd, wd, stride, padding, pixel_major)?;
            if gd != as_laid_out(g.output(), pixel_major) {
                return None;
            }
            let weights = g.read(&weight, values(&wc)?)?;
            let (dx, dw) = g.backward_with(values(&xc)?, &weights, values(&gc)?, true)?;
            Some((tensor(dx?, &xd), tensor(dw, &wd)))
        };
        taps().unwrap_or_else(|| {
            let o = options(stride, padding);
            let grad = batch_first_tensor(&grad, pixel_major);
            let dx = burns(&x, pixel_major, |x| {
                Flex::conv2d_x_backward(x, weight.clone(), grad.clone(), o.clone())
            });
            let x = batch_first_tensor(&x, pixel_major);
            (dx, Flex::conv2d_weight_backward(x, weight.clone(), grad, o))
        })
    }

    fn tap_conv_weight_backward(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FlexTensor {
        let taps = || {
            let (xc, xd) = contiguous4(&x)?;
            let (wc, wd) = weights_of(&weight)?;
            let (gc, gd) = contiguous4(&grad)?;
            let g = geometry(xd, wd, stride, padding, pixel_major)?;
            if gd != as_laid_out(g.output(), pixel_major) {
                return None;
            }
            let weights = g.read(&weight, values(&wc)?)?;
            let (_, dw) = g.backward_with(values(&xc)?, &weights, values(&gc)?, false)?;
            Some(tensor(dw, &wd))
        };
        taps().unwrap_or_else(|| {
            let o = options(stride, padding);
            Flex::conv2d_weight_backward(
                batch_first_tensor(&x, pixel_major),
                weight.clone(),
                batch_first_tensor(&grad, pixel_major),
                o,
            )
        })
    }
}

/// A map as `[B, C, H, W]` (permuted from pixel-major where it is).
fn batch_first_tensor(t: &FlexTensor, pixel_major: bool) -> FlexTensor {
    use burn::backend::ops::FloatTensorOps;
    if pixel_major {
        Flex::float_permute(t.clone(), &[3, 0, 1, 2])
    } else {
        t.clone()
    }
}

impl<B: Backend + TapOps, C: CheckpointStrategy> TapOps for Autodiff<B, C> {
    fn tap_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct TapConv;

        impl<B: Backend + TapOps> Backward<B, 2> for TapConv {
            // The input checkpointed; the weights as the forward pass read them (a tap-by-tap
            // copy it made, or the weights themselves).
            type State = (NodeId, B::FloatTensorPrimitive, usize, usize, bool);

            fn backward(
                self,
                ops: Ops<Self::State, 2>,
                grads: &mut Gradients,
                checkpointer: &mut Checkpointer,
            ) {
                let [node_x, node_weight] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x_state, weight, stride, padding, pm) = ops.state;
                let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
                match (node_x, node_weight) {
                    (Some(nx), nw) => {
                        let (dx, dw) = B::tap_conv_backward(x, weight, grad, stride, padding, pm);
                        grads.register::<B>(nx.id, dx);
                        if let Some(nw) = nw {
                            grads.register::<B>(nw.id, dw);
                        }
                    }
                    (None, Some(nw)) => {
                        let dw = B::tap_conv_weight_backward(x, weight, grad, stride, padding, pm);
                        grads.register::<B>(nw.id, dw);
                    }
                    (None, None) => {}
                }
            }
        }

        match TapConv
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let (x, weight) = (x.into_primitive(), weight.into_primitive());
                let (out, kept) = B::tap_conv_training(x, weight, stride, padding, pixel_major);
                prep.finish((x_state, kept, stride, padding, pixel_major), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::tap_conv(
                x.into_primitive(),
                weight.into_primitive(),
                stride,
                padding,
                pixel_major,
            )),
        }
    }

    /// Not differentiated: what a tracked [`TapOps::tap_conv`] calls inside.
    fn tap_conv_training(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (y, kept) = B::tap_conv_training(
            x.into_primitive(),
            weight.into_primitive(),
            stride,
            padding,
            pixel_major,
        );
        (
            <Self as AutodiffBackend>::from_inner(y),
            <Self as AutodiffBackend>::from_inner(kept),
        )
    }

    /// Not differentiated again: the gradients of a training step are constants.
    fn tap_conv_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (dx, dw) = B::tap_conv_backward(
            x.into_primitive(),
            weight.into_primitive(),
            grad.into_primitive(),
            stride,
            padding,
            pixel_major,
        );
        (
            <Self as AutodiffBackend>::from_inner(dx),
            <Self as AutodiffBackend>::from_inner(dw),
        )
    }

    fn tap_conv_weight_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        pixel_major: bool,
    ) -> FloatTensor<Self> {
        <Self as AutodiffBackend>::from_inner(B::tap_conv_weight_backward(
            x.into_primitive(),
            weight.into_primitive(),
            grad.into_primitive(),
            stride,
            padding,
            pixel_major,
        ))
    }
}

/// One convolution's sizes: batch, input and output channels, the input map, the square
/// kernel, stride and padding, and the output map.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    b: usize,
    c: usize,
    k: usize,
    h: usize,
    w: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    h_out: usize,
    w_out: usize,
    /// Lowered to one product over the im2col columns ([`Geometry::columns`]) rather than one
    /// per tap: inputs of fewer than [`crate::conv::MIN_TAP_DEPTH`] channels (the stems).
    lowered: bool,
    /// The input, output and their gradients are pixel-major, `[C][H][W][B]` (a network that
    /// keeps its maps so, `net`), not `[B, C, H, W]`.
    pixel_major_io: bool,
}

/// A pixel-major map: a caller's, or a transposed copy.
enum Map<'a> {
    AsGiven(&'a [f32]),
    Transposed(Scratch),
}

impl std::ops::Deref for Map<'_> {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            Map::AsGiven(v) => v,
            Map::Transposed(t) => t,
        }
    }
}

impl Geometry {
    /// From the input's and the weights' dimensions; `None` where they do not make a
    /// convolution (channel counts differ, a kernel not square or larger than the padded map).
    fn new(
        [b, c, h, w]: [usize; 4],
        [k, c2, kh, kw]: [usize; 4],
        stride: usize,
        pad: usize,
    ) -> Option<Geometry> {
        if c != c2 || kh != kw || kh == 0 || stride == 0 {
            return None;
        }
        let out = |n: usize| Some((n + 2 * pad).checked_sub(kh)? / stride + 1);
        Some(Geometry {
            b,
            c,
            k,
            h,
            w,
            kernel: kh,
            stride,
            pad,
            h_out: out(h)?,
            w_out: out(w)?,
            lowered: c < crate::conv::MIN_TAP_DEPTH,
            pixel_major_io: false,
        })
    }

    fn input(&self) -> [usize; 4] {
        [self.b, self.c, self.h, self.w]
    }

    fn output(&self) -> [usize; 4] {
        [self.b, self.k, self.h_out, self.w_out]
    }

    /// The kernel's taps with at least one output pixel whose input lies in the map.
    fn taps(&self) -> impl Iterator<Item = Tap> + '_ {
        let kk = self.kernel * self.kernel;
        (0..kk).filter_map(move |index| {
            let (i, j) = (index / self.kernel, index % self.kernel);
            // Output `y` reads input `stride·y + i − pad`: the `y` for which that is in `0..n`.
            let range = |i: usize, n: usize, n_out: usize| {
                let lo = self.pad.saturating_sub(i).div_ceil(self.stride);
                let hi = if n + self.pad > i {
                    ((n + self.pad - i - 1) / self.stride + 1).min(n_out)
                } else {
                    0
                };
                (lo, hi.max(lo))
            };
            let ((y0, y1), (x0, x1)) = (range(i, self.h, self.h_out), range(j, self.w, self.w_out));
            (y1 > y0 && x1 > x0).then_some(Tap {
                index,
                y0,
                y1,
                x0,
                x1,
                // Input row of output row `y0`, column of `x0`.
                row: self.stride * y0 + i - self.pad,
                col: self.stride * x0 + j - self.pad,
            })
        })
    }
}

/// One kernel tap's share of a convolution: the output pixels whose input under the tap lies
/// inside the map (a rectangle), and where that input starts.
#[derive(Clone, Copy, Debug)]
struct Tap {
    /// The tap's index in the `k×k` filter (`k·i + j`).
    index: usize,
    /// Output rows `y0..y1` and columns `x0..x1`.
    y0: usize,
    y1: usize,
    x0: usize,
    x1: usize,
    /// The input row and column under the tap at output pixel `(y0, x0)`; the rest follow
    /// `stride` apart.
    row: usize,
    col: usize,
}

impl Tap {
    fn pixels(&self) -> usize {
        (self.y1 - self.y0) * (self.x1 - self.x0)
    }

    /// The tap's output rows as bands, each one matrix of `rows·len·B` contiguous columns in
    /// the pixel-major maps ([`pixel_major`]): `(first row of the rectangle, rows)`. All rows
    /// at once where they are whole rows of the output map and, read `direct`ly from the
    /// input map (stride 1), of the input map too; otherwise row by row.
    fn bands(&self, g: &Geometry, direct: bool) -> impl Iterator<Item = (usize, usize)> {
        let (rows, len) = (self.y1 - self.y0, self.x1 - self.x0);
        let whole = len == g.w_out && (!direct || len == g.w);
        let step = if whole { rows } else { 1 };
        (0..rows)
            .step_by(step.max(1))
            .map(move |r| (r, step.min(rows - r)))
    }

    /// Where output row `r` of the rectangle starts in the pixel-major output map.
    fn output_at(&self, g: &Geometry, r: usize) -> usize {
        ((self.y0 + r) * g.w_out + self.x0) * g.b
    }

    /// Where the input under output row `r` of the rectangle starts in the pixel-major input
    /// map (its pixels `stride` apart).
    fn input_at(&self, g: &Geometry, r: usize) -> usize {
        ((self.row + g.stride * r) * g.w + self.col) * g.b
    }

    /// Each input pixel under the rectangle, over every channel, as (where its `B` values start
    /// in the pixel-major input map, where in a `[C][rows·len·B]` buffer).
    fn runs(&self, g: &Geometry) -> impl Iterator<Item = (usize, usize)> {
        let (rows, len) = (self.y1 - self.y0, self.x1 - self.x0);
        let (b, plane, n) = (g.b, g.h * g.w * g.b, rows * len * g.b);
        (0..g.c).flat_map(move |ci| {
            (0..rows).flat_map(move |r| {
                let from = ci * plane + self.input_at(g, r);
                (0..len).map(move |x| (from + g.stride * x * b, ci * n + (r * len + x) * b))
            })
        })
    }

    /// `[C][rows·len·B]`: the strided input under the rectangle, from the pixel-major input
    /// map into the start of `out` (a buffer reused from tap to tap; every value is written).
    fn gather<'a>(&self, xt: &[f32], g: &Geometry, out: &'a mut [f32]) -> &'a [f32] {
        let out = &mut out[..g.c * g.b * self.pixels()];
        for (from, to) in self.runs(g) {
            out[to..to + g.b].copy_from_slice(&xt[from..from + g.b]);
        }
        out
    }

    /// Adds `values` (`[C][rows·len·B]`, as [`Tap::gather`] lays them out) into the
    /// pixel-major input map `xt` under the rectangle.
    fn scatter_add(&self, values: &[f32], xt: &mut [f32], g: &Geometry) {
        for (to, from) in self.runs(g) {
            for (o, v) in xt[to..to + g.b].iter_mut().zip(&values[from..from + g.b]) {
                *o += *v;
            }
        }
    }
}

/// A zeroed buffer from this thread's scratch: the pixel-major maps and products of one
/// convolution are temporaries, and taking them from memory an earlier convolution already
/// touched spares a fresh allocation's page faults, the kernel's page clearing among them.
/// Each branch of a training step runs on its own thread (`crate::branches`), so each keeps
/// its own few buffers; dropping one gives it back.
struct Scratch(Vec<f32>);

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Buffers a thread keeps for later convolutions (one backward pass holds six at once).
const SCRATCH_BUFFERS: usize = 8;

impl Scratch {
    /// `len` zeros.
    fn zeroed(len: usize) -> Scratch {
        let mut v = Scratch::reused(len);
        v.fill(0.0);
        v
    }

    /// `len` floats of no particular value, for a buffer that is written before it is read.
    fn reused(len: usize) -> Scratch {
        let mut v = SCRATCH
            .with(|pool| {
                let mut pool = pool.borrow_mut();
                // The smallest that fits, else the largest (grown below).
                let fits = (0..pool.len())
                    .filter(|&i| pool[i].capacity() >= len)
                    .min_by_key(|&i| pool[i].capacity());
                let pick = fits.or_else(|| (0..pool.len()).max_by_key(|&i| pool[i].capacity()));
                pick.map(|i| pool.swap_remove(i))
            })
            .unwrap_or_default();
        v.truncate(len);
        v.resize(len, 0.0);
        Scratch(v)
    }
}

impl Scratch {
    /// The buffer itself, out of the scratch (it becomes a tensor's).
    fn into_vec(mut self) -> Vec<f32> {
        std::mem::take(&mut self.0)
    }
}

impl std::ops::Deref for Scratch {
    type Target = Vec<f32>;
    fn deref(&self) -> &Vec<f32> {
        &self.0
    }
}

impl std::ops::DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut Vec<f32> {
        &mut self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        if v.capacity() == 0 {
            return;
        }
        // `try_with`: a thread being torn down keeps nothing.
        let _ = SCRATCH.try_with(|pool| {
            let mut pool = pool.borrow_mut();
            if pool.len() < SCRATCH_BUFFERS {
                pool.push(v);
            }
        });
    }
}

/// `[B, C, H, W]` → pixel-major `[C][H][W][B]`, the batch innermost: a row of a tap's
/// rectangle is then `len·B` contiguous values of each channel, and a stride-1 tap's input
/// and output over the whole batch are matrices read in place (channel rows `H·W·B` apart),
/// with nothing gathered or scattered.
fn pixel_major(x: &[f32], [b, c, h, w]: [usize; 4]) -> Scratch {
    let p = h * w;
    let mut out = Scratch::reused(b * c * p);
    for (ci, block) in out.chunks_exact_mut(p * b).enumerate() {
        for bi in 0..b {
            let plane = &x[(bi * c + ci) * p..][..p];
            for (run, v) in block.chunks_exact_mut(b).zip(plane) {
                run[bi] = *v;
            }
        }
    }
    out
}

/// Pixel-major `[C][H][W][B]` → `[B, C, H, W]` (the inverse of [`pixel_major`]). Written
/// plane by plane: the planes of one image lie `C·H·W` floats apart, often a multiple of 4 KiB,
/// so writing across them would send every store to one L1 set.
fn batch_major(xt: &[f32], [b, c, h, w]: [usize; 4]) -> Vec<f32> {
    let p = h * w;
    let mut out = vec![0.0f32; b * c * p];
    for (ci, block) in xt.chunks_exact(p * b).enumerate() {
        for bi in 0..b {
            let plane = &mut out[(bi * c + ci) * p..][..p];
            for (o, run) in plane.iter_mut().zip(block.chunks_exact(b)) {
                *o = run[bi];
            }
        }
    }
    out
}

impl Geometry {
    /// The taps, one for which `covers` holds first if there is one (and whether there is).
    fn taps_first(&self, covers: impl Fn(&Tap) -> bool) -> (Vec<Tap>, bool) {
        let mut taps: Vec<Tap> = self.taps().collect();
        match taps.iter().position(covers) {
            Some(i) => {
                let first = taps.remove(i);
                taps.insert(0, first);
                (taps, true)
            }
            None => (taps, false),
        }
    }

    /// The most output pixels any tap covers, over the batch (the scratch buffers' width).
    fn widest(&self) -> usize {
        self.taps().map(|t| self.b * t.pixels()).max().unwrap_or(0)
    }

    /// The weights a backward pass got (`weight`, its values `values`): the copy a training
    /// forward pass kept (rank 3), or the layer's own, laid out as [`Geometry::weights`] does.
    fn read<'a>(&self, weight: &FlexTensor, values: &'a [f32]) -> Option<Weights<'a>> {
        if weight.shape().num_dims() == 3 {
            Weights::given(values, self)
        } else {
            Some(self.weights(values))
        }
    }

    /// The weights as the products read them: for wide products, tap by tap, `[k·k][K][C]`,
    /// each tap's `W_τ` contiguous, so that gemm packs it row by row rather than `k·k` floats
    /// apart; for narrow ones (an observation at a time) the copy would cost more than the
    /// products, and they read `[K, C, k, k]` where it lies.
    fn weights<'a>(&self, weight: &'a [f32]) -> Weights<'a> {
        let (c, k, kk) = (self.c, self.k, self.kernel * self.kernel);
        if self.lowered || self.widest() < MIN_COPY_COLUMNS {
            return Weights {
                data: Layout::AsStored(weight),
                k,
                c,
                kk,
            };
        }
        // In blocks of filters that stay in L1, so that both the reads and the k·k rows of
        // writes are sequential.
        const BLOCK: usize = 256;
        let mut out = Scratch::reused(kk * k * c);
        for (b, filters) in weight[..k * c * kk].chunks(BLOCK * kk).enumerate() {
            let n = filters.len() / kk;
            for tau in 0..kk {
                let row = &mut out[tau * k * c + b * BLOCK..][..n];
                for (o, filter) in row.iter_mut().zip(filters.chunks_exact(kk)) {
                    *o = filter[tau];
                }
            }
        }
        Weights {
            data: Layout::ByTap(out),
            k,
            c,
            kk,
        }
    }

    /// The convolution as one product per kernel tap, each over only the output pixels whose
    /// input under that tap is inside the map (no product with the padding's zeros):
    /// `Y[:, R_τ] += W_τ · X[:, R_τ ⊕ τ]`, on pixel-major maps, accumulated in place.
    fn forward(&self, x: &[f32], weight: &[f32]) -> Option<Vec<f32>> {
        self.forward_with(x, &self.weights(weight))
    }

    /// [`Geometry::forward`] with the weights as [`Geometry::weights`] lays them out (or as a
    /// training step kept them).
    fn forward_with(&self, x: &[f32], weight: &Weights) -> Option<Vec<f32>> {
        if self.lowered {
            return Some(self.forward_lowered(x, weight.as_stored()?));
        }
        let (b, c, k) = (self.b, self.c, self.k);
        let direct = self.stride == 1;
        let xt = self.map_in(x, self.input());
        let (in_plane, out_plane) = (self.h * self.w * b, self.h_out * self.w_out * b);
        // The first tap writes every output pixel where one covers them all (the centre of a
        // padded kernel), so nothing is zeroed first.
        let (taps, first_covers) = self.taps_first(|t| t.pixels() == self.h_out * self.w_out);
        let mut yt = if first_covers {
            Scratch::reused(k * out_plane)
        } else {
            Scratch::zeroed(k * out_plane)
        };
        let mut columns = Scratch::reused(if direct { 0 } else { c * self.widest() });
        for (i, tap) in taps.iter().enumerate() {
            let len = tap.x1 - tap.x0;
            let gathered;
            let input = if direct {
                View::new(&xt, 0, in_plane, 1)
            } else {
                gathered = tap.gather(&xt, self, &mut columns);
                View::new(gathered, 0, b * tap.pixels(), 1)
            };
            for (r, rows) in tap.bands(self, direct) {
                let at = if direct {
                    tap.input_at(self, r)
                } else {
                    r * len * b
                };
                product_into(
                    (k, rows * len * b, c),
                    (&mut yt, tap.output_at(self, r), out_plane, 1),
                    i > 0 || !first_covers,
                    weight.of(tap.index),
                    input.at(at),
                );
            }
        }
        Some(self.map_out(yt, self.output()))
    }

    /// The gradients of [`Geometry::forward`]: per tap, `dX[:, R_τ ⊕ τ] += W_τᵀ · dY[:, R_τ]`
    /// and `dW_τ += dY[:, R_τ] · X[:, R_τ ⊕ τ]ᵀ` (zero for a tap that never meets the map).
    /// `dX` only `with_input`.
    #[cfg(test)]
    fn backward(
        &self,
        x: &[f32],
        weight: &[f32],
        dy: &[f32],
        with_input: bool,
    ) -> Option<(Option<Vec<f32>>, Vec<f32>)> {
        self.backward_with(x, &self.weights(weight), dy, with_input)
    }

    /// [`Geometry::backward`] with the weights laid out as in [`Geometry::forward_with`].
    fn backward_with(
        &self,
        x: &[f32],
        weight: &Weights,
        dy: &[f32],
        with_input: bool,
    ) -> Option<(Option<Vec<f32>>, Vec<f32>)> {
        if self.lowered {
            return Some(self.backward_lowered(x, weight.as_stored()?, dy, with_input));
        }
        let (b, c, k, kk) = (self.b, self.c, self.k, self.kernel * self.kernel);
        let direct = self.stride == 1;
        let xt = self.map_in(x, self.input());
        let dyt = self.map_in(dy, self.output());
        let (in_plane, out_plane) = (self.h * self.w * b, self.h_out * self.w_out * b);
        // As in `forward`: read in place (stride 1), a tap over the whole input map writes all
        // of `dX`.
        let (taps, first_covers) = self
            .taps_first(|t| direct && t.row == 0 && t.col == 0 && t.pixels() == self.h * self.w);
        let mut dxt = if first_covers {
            Scratch::reused(c * in_plane)
        } else {
            Scratch::zeroed(c * in_plane)
        };
        // Tap by tap, `[k·k][K][C]`, so that the bands' products accumulate into a contiguous
        // `dW_τ` (its `[K, C, k, k]` place is `k·k` floats apart: every store a cache line);
        // each tap's first band writes it, and taps that never meet the map stay zero.
        let mut dw_taps = if taps.len() == kk {
            Scratch::reused(kk * k * c)
        } else {
            Scratch::zeroed(kk * k * c)
        };
        let scratch = if direct { 0 } else { c * self.widest() };
        let (mut columns, mut back) = (Scratch::reused(scratch), Scratch::reused(scratch));
        for (i, tap) in taps.iter().enumerate() {
            let (len, n) = (tap.x1 - tap.x0, b * tap.pixels());
            let gathered;
            let input = if direct {
                View::new(&xt, 0, in_plane, 1)
            } else {
                gathered = tap.gather(&xt, self, &mut columns);
                View::new(gathered, 0, n, 1)
            };
            for (r, rows) in tap.bands(self, direct) {
                let band = rows * len * b;
                let grad = View::new(&dyt, tap.output_at(self, r), out_plane, 1);
                let at = if direct {
                    tap.input_at(self, r)
                } else {
                    r * len * b
                };
                if with_input {
                    let into = if direct {
                        (&mut dxt[..], at, in_plane, 1)
                    } else {
                        (&mut back[..], at, n, 1)
                    };
                    product_into(
                        (c, band, k),
                        into,
                        direct && (i > 0 || !first_covers),
                        weight.of(tap.index).transposed(),
                        grad,
                    );
                }
                product_into(
                    (k, c, band),
                    (&mut dw_taps, tap.index * k * c, c, 1),
                    r > 0,
                    grad,
                    input.at(at).transposed(),
                );
            }
            if with_input && !direct {
                tap.scatter_add(&back, &mut dxt, self);
            }
        }
        let mut dw = vec![0.0f32; k * c * kk];
        for (filter, at) in dw.chunks_exact_mut(kk).zip(0..) {
            for (tau, v) in filter.iter_mut().enumerate() {
                *v = dw_taps[tau * k * c + at];
            }
        }
        Some((with_input.then(|| self.map_out(dxt, self.input())), dw))
    }

    /// A map of this convolution as the products read it, pixel-major: transposed from
    /// `[B, C, H, W]`, or where it lies when the layer's input and output are pixel-major.
    fn map_in<'a>(&self, v: &'a [f32], dims: [usize; 4]) -> Map<'a> {
        if self.pixel_major_io {
            Map::AsGiven(v)
        } else {
            Map::Transposed(pixel_major(v, dims))
        }
    }

    /// A pixel-major map handed back: transposed to `[B, C, H, W]`, or as it is.
    fn map_out(&self, t: Scratch, dims: [usize; 4]) -> Vec<f32> {
        if self.pixel_major_io {
            t.into_vec()
        } else {
            batch_major(&t, dims)
        }
    }

    /// `[C·k·k][H_out·W_out·B]`: the input under every tap at every output pixel (zero in the
    /// padding), the columns pixel-major, from the pixel-major input.
    fn columns(&self, xt: &[f32]) -> Scratch {
        let kk = self.kernel * self.kernel;
        let n = self.h_out * self.w_out * self.b;
        let mut cols = Scratch::zeroed(self.c * kk * n);
        for tap in self.taps() {
            for (from, to) in self.lowered_runs(&tap) {
                cols[to..to + self.b].copy_from_slice(&xt[from..from + self.b]);
            }
        }
        cols
    }

    /// Each input pixel under `tap`, over every channel, as (where its `B` values start in the
    /// pixel-major input map, where in [`Geometry::columns`]).
    fn lowered_runs<'a>(&'a self, tap: &'a Tap) -> impl Iterator<Item = (usize, usize)> + 'a {
        let (kk, n) = (self.kernel * self.kernel, self.h_out * self.w_out * self.b);
        let len = tap.x1 - tap.x0;
        (0..self.c).flat_map(move |ci| {
            (0..tap.y1 - tap.y0).flat_map(move |r| {
                let from = ci * self.h * self.w * self.b + tap.input_at(self, r);
                let to = (ci * kk + tap.index) * n + tap.output_at(self, r);
                (0..len).map(move |x| (from + self.stride * x * self.b, to + x * self.b))
            })
        })
    }

    /// The convolution lowered to one product, `Y = W · columns` (`W` as stored,
    /// `[K][C·k·k]`): a tap's product would be only `C_in` deep.
    fn forward_lowered(&self, x: &[f32], weight: &[f32]) -> Vec<f32> {
        let (depth, n) = (
            self.c * self.kernel * self.kernel,
            self.h_out * self.w_out * self.b,
        );
        let cols = self.columns(&self.map_in(x, self.input()));
        let mut yt = Scratch::reused(self.k * n);
        product_into(
            (self.k, n, depth),
            (&mut yt, 0, n, 1),
            false,
            View::new(weight, 0, depth, 1),
            View::new(&cols, 0, n, 1),
        );
        self.map_out(yt, self.output())
    }

    /// The gradients of [`Geometry::forward_lowered`]: `dW = dY · columnsᵀ`, and (`with_input`)
    /// `dX` from `Wᵀ · dY` added back under each tap.
    fn backward_lowered(
        &self,
        x: &[f32],
        weight: &[f32],
        dy: &[f32],
        with_input: bool,
    ) -> (Option<Vec<f32>>, Vec<f32>) {
        let (depth, n) = (
            self.c * self.kernel * self.kernel,
            self.h_out * self.w_out * self.b,
        );
        let cols = self.columns(&self.map_in(x, self.input()));
        let dyt = self.map_in(dy, self.output());
        let mut dw = vec![0.0f32; self.k * depth];
        product_into(
            (self.k, depth, n),
            (&mut dw, 0, depth, 1),
            false,
            View::new(&dyt, 0, n, 1),
            View::new(&cols, 0, n, 1).transposed(),
        );
        drop(cols);
        let dx = with_input.then(|| {
            let mut back = Scratch::reused(depth * n);
            product_into(
                (depth, n, self.k),
                (&mut back, 0, n, 1),
                false,
                View::new(weight, 0, depth, 1).transposed(),
                View::new(&dyt, 0, n, 1),
            );
            let mut dxt = Scratch::zeroed(self.c * self.h * self.w * self.b);
            for tap in self.taps() {
                for (to, from) in self.lowered_runs(&tap) {
                    for (o, v) in dxt[to..to + self.b]
                        .iter_mut()
                        .zip(&back[from..from + self.b])
                    {
                        *o += *v;
                    }
                }
            }
            self.map_out(dxt, self.input())
        });
        (dx, dw)
    }
}

/// Output pixels over the batch from which a layer's weights are copied tap by tap
/// ([`Geometry::weights`]).
const MIN_COPY_COLUMNS: usize = 16;

/// A layer's weights, where they lie (`[K, C, k, k]`) or tap by tap (`[k·k][K][C]`).
struct Weights<'a> {
    data: Layout<'a>,
    k: usize,
    c: usize,
    kk: usize,
}

impl<'a> Weights<'a> {
    /// A tap-by-tap copy made earlier (`[k·k][K][C]`, as [`Geometry::weights`] makes them);
    /// `None` if it is not that size.
    fn given(copy: &'a [f32], g: &Geometry) -> Option<Weights<'a>> {
        let (k, c, kk) = (g.k, g.c, g.kernel * g.kernel);
        (copy.len() == kk * k * c).then_some(Weights {
            data: Layout::Given(copy),
            k,
            c,
            kk,
        })
    }

    /// `[K, C, k, k]`, where the weights are read as stored.
    fn as_stored(&self) -> Option<&[f32]> {
        match &self.data {
            Layout::AsStored(weight) => Some(weight),
            _ => None,
        }
    }

    /// Tap `τ`'s `W_τ` (`K × C`).
    fn of(&self, tau: usize) -> View<'_> {
        let (k, c, kk) = (self.k, self.c, self.kk);
        match &self.data {
            Layout::ByTap(copy) => View::new(copy, tau * k * c, c, 1),
            Layout::Given(copy) => View::new(copy, tau * k * c, c, 1),
            Layout::AsStored(weight) => View::new(weight, tau, kk * c, kk),
        }
    }
}

/// Where [`Weights`] reads from.
enum Layout<'a> {
    /// The layer's `[K, C, k, k]`.
    AsStored(&'a [f32]),
    /// A copy, `[k·k][K][C]`.
    ByTap(Scratch),
    /// The same, made by an earlier pass.
    Given(&'a [f32]),
}

/// [`crate::product::product_into`] on all of the current rayon pool's threads (a training
/// step runs each ResNet on its own pool, `crate::branches`).
fn product_into(
    shape: (usize, usize, usize),
    dst: (&mut [f32], usize, usize, usize),
    accumulate: bool,
    lhs: View,
    rhs: View,
) {
    crate::product::product_into(
        shape,
        dst,
        accumulate,
        lhs,
        rhs,
        rayon::current_num_threads(),
    );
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
        for (cin, cout, kernel, stride, pad, h, w, batch) in [
            (8, 6, 3, 1, 1, 2, 2, 3),
            (5, 7, 3, 1, 1, 3, 4, 2),
            (4, 3, 3, 1, 1, 5, 6, 2),
            (6, 5, 3, 1, 1, 12, 16, 2),
            (3, 2, 3, 1, 1, 7, 5, 1),
            (2, 3, 3, 1, 1, 1, 1, 2),
            (3, 4, 3, 1, 1, 1, 5, 2),
            // Deep enough that burn's graph takes the taps rather than the columns.
            (16, 5, 3, 1, 1, 4, 3, 2),
            (16, 4, 3, 2, 1, 5, 6, 2),
            // ResNet18's strided layers: 3×3 stride 2 and 1×1 stride 2, even and odd maps.
            (5, 7, 3, 2, 1, 3, 4, 2),
            (4, 6, 3, 2, 1, 8, 6, 2),
            (4, 5, 3, 2, 1, 7, 5, 1),
            (6, 4, 1, 2, 0, 3, 4, 2),
            (6, 4, 1, 2, 0, 5, 7, 2),
            // The stem's 7×7 stride 2, and a kernel past the map's edge on every side.
            (3, 4, 7, 2, 3, 12, 16, 2),
            (2, 3, 5, 1, 2, 2, 3, 2),
        ] {
            let conv = Conv2dConfig::new([cin, cout], [kernel, kernel])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(&device);
            let x =
                Tensor::<4>::random([batch, cin, h, w], Distribution::Normal(0.0, 1.0), &device)
                    .require_grad();
            let ours = conv2d(x.clone(), conv.weight.val(), stride, pad);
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
                    "{what}: {diff} (scale {scale}) for {cin}→{cout} k{kernel} s{stride} p{pad} {h}×{w}"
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
            let geometry =
                Geometry::new([batch, cin, h, w], [cout, cin, kernel, kernel], stride, pad)
                    .expect("a convolution");
            let (xs, ws) = (values(x.clone().inner()), values(conv.weight.val().inner()));
            let dy = values(probe.clone().inner());
            // Both lowerings, whichever this layer's channels choose.
            for lowered in [false, true] {
                let geometry = Geometry {
                    lowered,
                    ..geometry
                };
                let how = if lowered { "columns" } else { "taps" };
                let y = geometry.forward(&xs, &ws).expect("the output");
                let (dx, dw) = geometry.backward(&xs, &ws, &dy, true).expect("gradients");
                let (no_dx, dw_alone) = geometry.backward(&xs, &ws, &dy, false).expect("dW");
                assert!(no_dx.is_none(), "{how}: no input gradient asked for");
                assert_eq!(dw, dw_alone, "{how}: the weight gradient alone");
                close(
                    tensor(y, geometry.output()),
                    burns.clone(),
                    &format!("{how}: output"),
                );
                close(
                    tensor(dx.expect("dX"), geometry.input()),
                    x.grad(&g_burns).expect("x's gradient"),
                    &format!("{how}: input gradient"),
                );
                close(
                    tensor(dw, [cout, cin, kernel, kernel]),
                    conv.weight
                        .val()
                        .grad(&g_burns)
                        .expect("the weights' gradient"),
                    &format!("{how}: weight gradient"),
                );
            }
            // An input that needs no gradient (a stem's image): the weights' alone.
            let fixed = Tensor::<4>::from_data(x.to_data(), &device);
            let g_fixed = (conv2d(fixed.clone(), conv.weight.val(), stride, pad) * probe.clone())
                .sum()
                .backward();
            assert!(fixed.grad(&g_fixed).is_none());
            close(
                conv.weight
                    .val()
                    .grad(&g_fixed)
                    .expect("the weights' gradient"),
                conv.weight
                    .val()
                    .grad(&g_burns)
                    .expect("the weights' gradient"),
                "weight gradient of a fixed input",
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
        let diff = (conv2d(x.clone(), conv.weight.val(), 1, 1) - conv.forward(x))
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(diff <= 1e-5, "{diff}");
    }
}
