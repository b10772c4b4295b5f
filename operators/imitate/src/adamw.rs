//! AdamW in one pass over each parameter, on the CPU backend.
//!
//! burn's `AdamW` updates a parameter with some fifteen tensor operations (the two moments,
//! their bias corrections, the square root, the step, the decay), each a pass over memory
//! that writes a new tensor: for the policy's 22 M parameters that was a fifth of a training
//! step on two cores. [`FusedAdamW`] computes the same formulas, in the same f32 order, in
//! one pass that updates the parameter and both moments in place (the `flex` backend hands a
//! tensor's buffer over without a copy when nothing else holds it). Its state is burn's
//! `AdamWState`, so checkpoints' optimiser state (`resume/`) reads either way. On other
//! backends (CUDA, wgpu), where reading a tensor means a copy from the GPU, it runs burn's
//! operations.

use burn::optim::{
    AdamWConfig, AdamWState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer,
};
use burn::tensor::{DType, Device, Tensor};
use rayon::prelude::*;

/// AdamW (decoupled weight decay), no AMSGrad, no clipping: what `AdamWConfig::new()
/// .with_weight_decay(w)` builds, fused (see the module docs).
#[derive(Clone)]
pub struct FusedAdamW {
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    pub weight_decay: f32,
    /// burn's own optimiser, for tensors that are not on the CPU backend.
    fallback: burn::optim::AdamW,
}

impl FusedAdamW {
    /// burn's defaults (β 0.9 / 0.999, ε 1e-5) with this weight decay.
    pub fn new(weight_decay: f32) -> FusedAdamW {
        FusedAdamW {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-5,
            weight_decay,
            fallback: AdamWConfig::new().with_weight_decay(weight_decay).build(),
        }
    }

    /// A whole-module optimiser (what `AdamWConfig::init` returns for burn's).
    pub fn init(self) -> ModuleOptimizer {
        ModuleOptimizer::from(self)
    }
}

/// f32 on the CPU backend (flex's own f32 is `Flex32`): what the fused pass reads (and `conv`
/// routes to the tap products, which take `F32` itself and leave `Flex32` to burn).
pub(crate) fn cpu_f32<const D: usize>(t: &Tensor<D>) -> bool {
    t.device().inner() == Device::flex() && matches!(t.dtype(), DType::F32 | DType::Flex32)
}

/// Whether a step runs fused (else burn's operations).
fn fuses<const D: usize>(
    tensor: &Tensor<D>,
    grad: &Tensor<D>,
    state: Option<&AdamWState<D>>,
) -> bool {
    cpu_f32(tensor)
        && cpu_f32(grad)
        && state.is_none_or(|s| cpu_f32(&s.momentum.moment_1) && cpu_f32(&s.momentum.moment_2))
}

impl Optimizer for FusedAdamW {
    type State<const D: usize> = AdamWState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        if !fuses(&tensor, &grad, state.as_ref()) {
            return self.fallback.step(lr, tensor, grad, state);
        }
        let device = tensor.device();
        let shape = tensor.shape();
        let (time, m1, m2) = match state {
            Some(s) => (
                s.momentum.time + 1,
                s.momentum.moment_1,
                s.momentum.moment_2,
            ),
            // A zero first moment gives exactly burn's first step: 0·β + (1 − β)·g.
            None => (
                1,
                Tensor::zeros(shape.clone(), &device),
                Tensor::zeros(shape, &device),
            ),
        };
        // Buffers without a copy where the tensor's buffer was its own (flex's `into_data`).
        let (mut p, g, mut m1, mut m2) = (
            tensor.into_data(),
            grad.into_data(),
            m1.into_data(),
            m2.into_data(),
        );
        let (b1, b2, eps) = (self.beta_1, self.beta_2, self.epsilon);
        let (f1, f2) = (1.0 - b1, 1.0 - b2);
        let (c1, c2) = (1f32 - b1.powi(time as i32), 1f32 - b2.powi(time as i32));
        // burn's scalars: `mul_scalar(1 − lr·wd)` and `mul_scalar(lr)`, in f64, then as f32.
        let keep = (1.0 - lr * f64::from(self.weight_decay)) as f32;
        let lr = lr as f32;
        // All four are f32 (`fuses`), so the views exist.
        if let (Ok(p), Ok(g), Ok(m1), Ok(m2)) = (
            p.as_mut_slice::<f32>(),
            g.as_slice::<f32>(),
            m1.as_mut_slice::<f32>(),
            m2.as_mut_slice::<f32>(),
        ) {
            const CHUNK: usize = 1 << 14;
            p.par_chunks_mut(CHUNK)
                .zip(g.par_chunks(CHUNK))
                .zip(m1.par_chunks_mut(CHUNK))
                .zip(m2.par_chunks_mut(CHUNK))
                .for_each(|(((p, g), m1), m2)| {
                    for i in 0..p.len() {
                        let gi = g[i];
                        let a = m1[i] * b1 + gi * f1;
                        let b = m2[i] * b2 + (gi * gi) * f2;
                        m1[i] = a;
                        m2[i] = b;
                        let delta = (a / c1) / ((b / c2).sqrt() + eps);
                        p[i] = p[i] * keep - delta * lr;
                    }
                });
        }
        let tensor = Tensor::from_data(p, &device);
        let momentum = AdaptiveMomentumState {
            time,
            moment_1: Tensor::from_data(m1, &device),
            moment_2: Tensor::from_data(m2, &device),
            max_moment_2: None,
        };
        (tensor, Some(AdamWState { momentum }))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <burn::optim::AdamW as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::GradientsParams;
    use burn::tensor::Distribution;

    /// Ten steps of both optimisers from the same weights and gradients: the same weights.
    #[test]
    fn the_fused_step_is_burns_adamw() {
        let device = crate::device().autodiff();
        let start: Linear = LinearConfig::new(7, 5).init(&device);
        let w = |l: &Linear| l.weight.val().into_data().try_to_vec::<f32>().unwrap();
        let initial = w(&start);
        let x = Tensor::<2>::random([4, 7], Distribution::Normal(0.0, 1.0), &device);
        // The fused pass is what runs here (not the fallback, which is burn's AdamW itself).
        assert!(
            fuses(&start.weight.val(), &start.weight.val(), None),
            "{:?}",
            start.weight.val().dtype()
        );
        let mut ours = (start.clone(), FusedAdamW::new(0.01).init());
        let mut burns = (start, AdamWConfig::new().with_weight_decay(0.01).init());
        for step in 0..10 {
            let lr = 1e-3 * (1.0 + step as f64);
            let g = GradientsParams::from_grads(
                ours.0.forward(x.clone()).powi_scalar(2).sum().backward(),
                &ours.0,
            );
            ours.0 = ours.1.step(lr, ours.0.clone(), g);
            let g = GradientsParams::from_grads(
                burns.0.forward(x.clone()).powi_scalar(2).sum().backward(),
                &burns.0,
            );
            burns.0 = burns.1.step(lr, burns.0.clone(), g);
        }
        let (a, b) = (w(&ours.0), w(&burns.0));
        assert!(
            a.iter().zip(&initial).all(|(p, q)| (p - q).abs() > 1e-6),
            "every weight moved"
        );
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() <= 1e-6 * (1.0 + q.abs()), "{p} vs {q}");
        }
    }
}
