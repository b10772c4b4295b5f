//! Which implementation computes each of the policy's convolutions.
//!
//! On the CPU backend every one of ResNet18's convolutions runs in [`crate::taps`], with its
//! own backward pass: with at least [`MIN_TAP_DEPTH`] input channels (every layer past the
//! stem) as tap products, one per kernel tap over the whole batch, none with the padding's
//! zeros; the stems (3 and 1 channels, whose tap products would be that shallow) as one product
//! over their im2col columns, and without the input gradient their images do not need. The
//! GPU backends keep their own kernels.
//!
//! History: before the tap products, the layers with few output pixels per image (≤ 32: stages
//! 3 and 4 at 64×48) ran as one batched im2col product (`W · columnsᵀ`, the k·k shifted views
//! stacked by burn's own slices), which had taken a training step from 1285–1525 ms with
//! flex's per-image products to 983–1094 ms; the tap products replace that path, and flex's
//! on stages 1–2 (CHANGELOG, 2026-12-24).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;
use std::ops::Not;

/// The padding of a layer that pads all four sides alike (`Valid`: 0); `None` otherwise.
pub(crate) fn uniform_padding(padding: &PaddingConfig2d) -> Option<usize> {
    match *padding {
        PaddingConfig2d::Valid => Some(0),
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => Some(t),
        _ => None,
    }
}

/// Input channels from which a convolution runs as tap products ([`crate::taps`]): each
/// tap's product is `C_in` deep, too shallow for a matrix kernel below this (the stems, on 3
/// and 1 channels, take one product over im2col columns, `C_in·k·k` deep).
pub const MIN_TAP_DEPTH: usize = 16;

/// The stride and padding of a layer that [`crate::taps`] computes: square kernel and stride,
/// the same padding on all sides, no bias, dilation or groups, CPU f32 tensors. With
/// `PSI_DIRECT_CONV` set (to compare), none.
fn taps_geometry(conv: &Conv2d, x: &Tensor<4>) -> Option<(usize, usize)> {
    if direct() {
        return None;
    }
    let [k, k2] = conv.kernel_size;
    let [stride, stride2] = conv.stride;
    let pad = uniform_padding(&conv.padding)?;
    (crate::adamw::cpu_f32(x)
        && crate::adamw::cpu_f32(&conv.weight.val())
        && k == k2
        && stride == stride2
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && conv.bias.is_none())
    .then_some((stride, pad))
}

/// `conv.forward(x)` (`[B, C_in, H, W]` → `[B, C_out, H_out, W_out]`), in [`crate::taps`]
/// where it computes the layer.
pub fn forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match taps_geometry(conv, &x) {
        Some((stride, pad)) => crate::taps::conv2d(x, conv.weight.val(), stride, pad),
        None => conv.forward(x),
    }
}

/// Whether ResNet18's maps past its stem run pixel-major, `[C, H, W, B]` (`net`): on the CPU
/// backend in f32, where every convolution runs in [`crate::taps`], which then reads and
/// writes them without transposing. Not with `PSI_DIRECT_CONV`.
pub fn pixel_major(x: &Tensor<4>) -> bool {
    x.dtype() == burn::tensor::DType::F32 && direct().not() && crate::adamw::cpu_f32(x)
}

fn direct() -> bool {
    static DIRECT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *DIRECT.get_or_init(|| std::env::var_os("PSI_DIRECT_CONV").is_some())
}

/// [`forward`] on a pixel-major map: `[C_in, H, W, B]` → `[C_out, H_out, W_out, B]`.
pub fn forward_pixel_major(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match taps_geometry(conv, &x) {
        Some((stride, pad)) => crate::taps::conv2d_pixel_major(x, conv.weight.val(), stride, pad),
        None => conv.forward(x.permute([3, 0, 1, 2])).permute([1, 2, 3, 0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;

    fn layer(c_in: usize, k: usize, stride: usize, pad: usize) -> Conv2d {
        Conv2dConfig::new([c_in, 8], [k, k])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(false)
            .init(&crate::device())
    }

    /// ResNet18's layers, stems included, run in `taps`; a layer with a bias and uneven
    /// padding keep burn's convolution.
    #[test]
    fn resnets_layers_run_in_taps() {
        let x = |c: usize| Tensor::<4>::zeros([1, c, 12, 16], &crate::device());
        for (c_in, k, stride, pad) in [
            (64, 3, 1, 1),
            (64, 3, 2, 1),
            (64, 1, 2, 0),
            (16, 3, 1, 1),
            (3, 7, 2, 3),
            (1, 7, 2, 3),
        ] {
            assert_eq!(
                taps_geometry(&layer(c_in, k, stride, pad), &x(c_in)),
                Some((stride, pad)),
                "{c_in} channels, {k}×{k} stride {stride}"
            );
        }
        let biased = Conv2dConfig::new([32, 8], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&crate::device());
        assert_eq!(taps_geometry(&biased, &x(32)), None, "a bias");
        let uneven = Conv2dConfig::new([32, 8], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 0, 1, 0))
            .with_bias(false)
            .init(&crate::device());
        assert_eq!(taps_geometry(&uneven, &x(32)), None, "uneven padding");
    }
}
