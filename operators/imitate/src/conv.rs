//! Convolutions with few output pixels per image, as one matrix product over the whole batch.
//!
//! burn-flex computes a convolution image by image: an im2col matrix and a matrix product
//! per image, of `output pixels × (C_in·k·k)` by `(C_in·k·k) × C_out`, and its gradients
//! the same way (the weights' gradient through a convolution whose "batch" is the input
//! channels). ResNet18's later stages at the policy's 64×48 input have 2×2 to 3×4 output
//! pixels, so those products are 4 to 12 rows tall, far too narrow for a matrix kernel
//! (measured single-threaded at batch 35: a 512→512 3×3 layer's forward + backward took
//! 125 ms, where the three products it needs are 34 ms at gemm's full rate).
//!
//! [`forward`] lays the batch's input out channels-last, stacks the k·k shifted (and
//! strided) views of it into one `(B·H_out·W_out) × (C_in·k·k)` matrix, columns in the
//! weights' own `(C_in, k, k)` order, and multiplies it by the weights once: the forward
//! pass, the input's gradient and the weights' gradient are each one tall matrix product,
//! and autodiff differentiates the gathering (slices and a stack) exactly. On the policy
//! (`psi train --bench`, three pairs interleaved with the build before this, a 2-vCPU VM):
//! a training step 1285–1525 → 983–1094 ms, inference 41–62 → 30–38 ms. Where images have
//! many output pixels (the stem, the first two stages) flex's own path is faster and is
//! kept (the batched path for up to 48 pixels: 1071–1104 ms; up to 192: 1169–1306 ms), as
//! it is on the GPU backends, whose convolutions are their own kernels.
//!
//! The product is taken as `W · columnsᵀ`, the output transposed (`C_out × B·H_out·W_out`),
//! not as `columns · Wᵀ`: in the second orientation gemm repacks the whole weight matrix on
//! every call, gathering rows `C_in·k·k` floats apart (with the AVX-512 kernels, 64 rows at a
//! time: 76 % of a one-observation inference under `perf`), where in the first it reads the
//! weights where they lie and packs only the small columns matrix. Measured with the AVX-512
//! kernels: inference 54–59 → 20–25 ms, a training step unchanged to slightly faster.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Tensor, s};

/// Output pixels per image up to which the batched product is used (flex's per-image
/// products are too narrow below this; see the module docs for the measurements).
pub const MAX_PIXELS_PER_IMAGE: usize = 32;

/// The padding of a layer that pads all four sides alike (`Valid`: 0); `None` otherwise.
pub(crate) fn uniform_padding(padding: &PaddingConfig2d) -> Option<usize> {
    match *padding {
        PaddingConfig2d::Valid => Some(0),
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => Some(t),
        _ => None,
    }
}

/// What the batched path needs of a layer: a square kernel and stride, the same padding on
/// all four sides, no dilation, groups or bias. `None`: use the layer's own forward.
fn batched_geometry(conv: &Conv2d, x: &Tensor<4>) -> Option<(usize, usize, usize)> {
    let [k, k2] = conv.kernel_size;
    let [stride, stride2] = conv.stride;
    let pad = uniform_padding(&conv.padding)?;
    if !crate::adamw::cpu_f32(x)
        || k != k2
        || stride != stride2
        || conv.dilation != [1, 1]
        || conv.groups != 1
        || conv.bias.is_some()
    {
        return None;
    }
    let [_, _, h, w] = x.dims();
    if h + 2 * pad < k || w + 2 * pad < k {
        return None;
    }
    let pixels = ((h + 2 * pad - k) / stride + 1) * ((w + 2 * pad - k) / stride + 1);
    (k == 1 || pixels <= MAX_PIXELS_PER_IMAGE).then_some((k, stride, pad))
}

/// Whether a layer is a 3×3, stride-1, padding-1 convolution without bias, dilation or groups
/// on CPU f32 tensors: what [`crate::taps`] computes. With `PSI_DIRECT_CONV` set (to
/// compare), none is.
fn taps_geometry(conv: &Conv2d, x: &Tensor<4>) -> bool {
    static DIRECT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    !*DIRECT.get_or_init(|| std::env::var_os("PSI_DIRECT_CONV").is_some())
        && crate::adamw::cpu_f32(x)
        && crate::adamw::cpu_f32(&conv.weight.val())
        && conv.kernel_size == [3, 3]
        && conv.stride == [1, 1]
        && uniform_padding(&conv.padding) == Some(1)
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && conv.bias.is_none()
}

/// `conv.forward(x)` (`[B, C_in, H, W]` → `[B, C_out, H_out, W_out]`), as one matrix
/// product over the batch where the layer's images have few output pixels.
pub fn forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    if taps_geometry(conv, &x) {
        return crate::taps::conv3x3(x, conv.weight.val());
    }
    match batched_geometry(conv, &x) {
        Some((k, stride, pad)) => batched(x, conv.weight.val(), k, stride, pad),
        None => conv.forward(x),
    }
}

/// The convolution of `x` by `weight` (`[C_out, C_in, k, k]`) as one matrix product.
fn batched(x: Tensor<4>, weight: Tensor<4>, k: usize, stride: usize, pad: usize) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let c_out = weight.dims()[0];
    let (h_out, w_out) = (
        (h + 2 * pad - k) / stride + 1,
        (w + 2 * pad - k) / stride + 1,
    );
    // Channels last: each shifted view is then `C_in` contiguous values per pixel.
    let x = x.permute([0, 2, 3, 1]);
    let x = if pad > 0 {
        Tensor::zeros([b, h + 2 * pad, w + 2 * pad, c], &x.device())
            .slice_assign(s![.., pad..pad + h, pad..pad + w, ..], x)
    } else {
        x
    };
    let (span_h, span_w) = (stride * (h_out - 1) + 1, stride * (w_out - 1) + 1);
    let mut views: Vec<Tensor<4>> = Vec::with_capacity(k * k);
    for i in 0..k {
        for j in 0..k {
            views.push(
                x.clone()
                    .slice(s![.., i..i + span_h;stride, j..j + span_w;stride, ..]),
            );
        }
    }
    // Columns ordered (input channel, kernel row, kernel column), as the weights' own
    // `[C_out, C_in·k·k]` layout, so the weights are used as they are (no copy), on the left
    // of the product (see the module docs).
    let columns = if views.len() == 1 {
        views.remove(0).reshape([b * h_out * w_out, c])
    } else {
        Tensor::stack::<5>(views, 4).reshape([b * h_out * w_out, c * k * k])
    };
    let columns = columns.transpose();
    weight
        .reshape([c_out, c * k * k])
        .matmul(columns)
        .reshape([c_out, b, h_out, w_out])
        .permute([1, 0, 2, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Distribution;

    /// Values and both gradients of the batched path are the layer's own, for the layer
    /// shapes ResNet18 has at the policy's resolution (3×3 stride 1 and 2, 1×1 stride 2).
    #[test]
    fn the_batched_product_is_the_convolution() {
        let device = crate::device().autodiff();
        for (cin, cout, k, stride, pad, h, w) in [
            (8, 6, 3, 1, 1, 2, 2),
            (5, 7, 3, 2, 1, 3, 4),
            (6, 4, 1, 2, 0, 3, 4),
            (4, 3, 3, 1, 1, 5, 6),
        ] {
            let conv = Conv2dConfig::new([cin, cout], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(&device);
            let x = Tensor::<4>::random([3, cin, h, w], Distribution::Normal(0.0, 1.0), &device)
                .require_grad();
            assert!(
                batched_geometry(&conv, &x).is_some(),
                "{cin}→{cout} k{k} s{stride} {h}×{w} takes the batched path"
            );
            let ours = forward(&conv, x.clone());
            let burns = conv.forward(x.clone());
            assert_eq!(ours.dims(), burns.dims());
            let probe = Tensor::<4>::random(burns.dims(), Distribution::Normal(0.0, 1.0), &device);
            let g_ours = (ours.clone() * probe.clone()).sum().backward();
            let g_burns = (burns.clone() * probe).sum().backward();
            let close = |a: Tensor<4>, b: Tensor<4>, what: &str| {
                let scale = b.clone().abs().max().into_scalar::<f32>().max(1e-3);
                let diff = (a - b).abs().max().into_scalar::<f32>();
                assert!(
                    diff <= 1e-5 * scale.max(1.0),
                    "{what}: {diff} (scale {scale}) for {cin}→{cout} k{k} s{stride} {h}×{w}"
                );
            };
            close(ours, burns, "output");
            close(
                x.grad(&g_ours).unwrap(),
                x.grad(&g_burns).unwrap(),
                "input gradient",
            );
            close(
                conv.weight.val().grad(&g_ours).unwrap(),
                conv.weight.val().grad(&g_burns).unwrap(),
                "weight gradient",
            );
        }
    }

    /// Large images keep the layer's own path.
    #[test]
    fn many_output_pixels_keep_flexs_convolution() {
        let device = crate::device();
        let conv = Conv2dConfig::new([3, 4], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_bias(false)
            .init(&device);
        let x = Tensor::<4>::zeros([1, 3, 12, 16], &device);
        assert!(batched_geometry(&conv, &x).is_none());
    }
}
