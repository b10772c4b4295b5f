//! f32 tensors of the CPU backend (`flex`) as the fused kernels of [`crate::taps`],
//! [`crate::norm`] and [`crate::pool`] read and make them: one place for the dtype check, the
//! contiguous copy and the view of the bytes as floats.

use burn::backend::TensorMetadata;
use burn::backend::flex::FlexTensor;
use burn::tensor::{DType, Shape, TensorData};

/// A contiguous f32 tensor (a copy only where `t` was a strided view) and its sizes; `None` for
/// another dtype (also `Flex32`, so that an output keeps its input's dtype) or values that do
/// not read as f32.
pub(crate) fn contiguous(t: &FlexTensor) -> Option<(FlexTensor, Vec<usize>)> {
    if t.dtype() != DType::F32 {
        return None;
    }
    let t = t.to_contiguous();
    values(&t)?;
    let dims = t.shape().as_slice().to_vec();
    Some((t, dims))
}

/// [`contiguous`] for a rank-4 tensor (`None` for another rank).
pub(crate) fn contiguous4(t: &FlexTensor) -> Option<(FlexTensor, [usize; 4])> {
    let (t, dims) = contiguous(t)?;
    Some((t, dims.try_into().ok()?))
}

/// The values of a contiguous f32 tensor.
pub(crate) fn values(t: &FlexTensor) -> Option<&[f32]> {
    let all: &[f32] = bytemuck::try_cast_slice(t.bytes()).ok()?;
    let (start, end) = t.layout().contiguous_offsets()?;
    all.get(start..end)
}

/// A tensor of `values` with sizes `dims`.
pub(crate) fn tensor(values: Vec<f32>, dims: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, Shape::from(dims.to_vec())))
}
