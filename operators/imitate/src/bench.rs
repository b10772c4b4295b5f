//! `psi train --bench`: where training time goes, and inference latency.
//!
//! Measures, on random inputs at the network's resolution:
//! * a full-network step (forward + backward + AdamW) on a batch, on every core (the two
//!   ResNets side by side, `crate::branches`) → `train_samples_per_s`;
//! * the frozen stage: the encoder's features of `demos` samples once, then grasp-head epochs;
//! * one observation through the whole network in inference mode, on one core, as
//!   [`crate::infer::Predictor`] runs it: compiled for the CPU ([`crate::cpu`]) on the CPU
//!   backend → `inference_ms`; through burn's operations → `inference_burn_ms`;
//!
//! and from them the time of the paper's task schedule on `demos` demonstrations.

use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use serde::Serialize;

use crate::cpu::CpuPolicy;
use crate::net::{Policy, PolicyConfig, WAYPOINTS};
use crate::train::{
    Loss, OptimConfig, Schedule, Tensors, adamw, epoch_full, epoch_head, frozen_features,
};

#[derive(Clone, Debug, Serialize)]
pub struct TrainBench {
    pub width: usize,
    pub height: usize,
    pub batch: usize,
    pub threads: usize,
    /// Full network, forward + backward + step.
    pub train_samples_per_s: f64,
    pub train_step_ms: f64,
    /// Encoder features of every sample, once (the frozen stage's cache).
    pub frozen_features_ms: f64,
    /// One grasp-head epoch on cached features.
    pub head_epoch_ms: f64,
    /// One observation, inference mode, on one thread, as the predictor runs it (median of 10).
    pub inference_ms: f64,
    /// The same through burn's operations (what the predictor runs on a GPU backend).
    pub inference_burn_ms: f64,
    /// The task schedule (1000 + 500 epochs) on `batch` demonstrations, estimated from the above.
    pub task_schedule_s: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn random(n: usize, cfg: &PolicyConfig, device: &Device) -> Tensors {
    let (w, h) = (cfg.width, cfg.height);
    Tensors {
        len: n,
        host: None,
        image: Tensor::random([n, 3, h, w], Distribution::Normal(0.0, 1.0), device),
        mask: Tensor::random([n, 1, h, w], Distribution::Bernoulli(0.2), device),
        goal: Tensor::random([n, 2], Distribution::Uniform(0.0, 1.0), device),
        trajectory: Tensor::random([n, WAYPOINTS * 6], Distribution::Normal(0.0, 0.1), device),
        grasp: Tensor::random([n, cfg.anchors], Distribution::Bernoulli(0.5), device),
    }
}

/// Run the benchmark: `batch` samples per step (the paper's task sets: 35), `steps` timed steps.
pub fn run(cfg: &PolicyConfig, batch: usize, steps: usize, device: &Device) -> TrainBench {
    let ad = device.clone().autodiff();
    let mut policy = Policy::seeded(cfg, 0, &ad);
    let data = random(batch, cfg, &ad);
    let all: Vec<Vec<usize>> = vec![(0..batch).collect()];
    let mut optim = adamw(&OptimConfig::default()).init();
    // One untimed step: allocations, lazy initialisation.
    policy = epoch_full(
        policy,
        &mut optim,
        vec![data.select(&all[0])],
        Loss::Trajectory,
        1e-4,
    )
    .0;
    let mut step = Vec::new();
    for _ in 0..steps.max(1) {
        let t = Instant::now();
        policy = epoch_full(
            policy,
            &mut optim,
            vec![data.select(&all[0])],
            Loss::Trajectory,
            1e-4,
        )
        .0;
        step.push(t.elapsed().as_secs_f64());
    }
    let step_s = median(step);

    let t = Instant::now();
    let features = Tensor::from_inner(frozen_features(&policy, &data, 64).detach());
    let _ = features.clone().into_data();
    let frozen_s = t.elapsed().as_secs_f64();
    let mut head = policy.grasp.clone();
    let mut hopt = adamw(&OptimConfig::default()).init();
    let mut head_t = Vec::new();
    for _ in 0..20 {
        let t = Instant::now();
        head = epoch_head(head, &mut hopt, &features, &data.grasp, &all, 1e-5).0;
        head_t.push(t.elapsed().as_secs_f64());
    }
    let head_s = median(head_t);

    // The goal is per observation on one core: the inference runs on a pool of one thread.
    let infer = policy.valid();
    let one = random(1, cfg, device);
    let median_of_10 = |f: &(dyn Fn() + Sync)| {
        f();
        median(
            (0..10)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect(),
        )
    };
    let through_burn = || {
        let (tr, g) = infer.forward(one.image.clone(), one.mask.clone(), one.goal.clone());
        let _ = (tr.into_data(), g.into_data());
    };
    // The compiled pass and the same observation's values, where the predictor would run it.
    let values = |t: &Tensor<4>| t.to_data().try_to_vec::<f32>().ok();
    let compiled = (*device == crate::device())
        .then(|| {
            let c = CpuPolicy::compile(&infer, cfg.width, cfg.height).ok()?;
            let (image, mask) = (values(&one.image)?, values(&one.mask)?);
            c.forward(&image, &mask, [0.4, 0.6]).ok()?;
            Some((c, image, mask))
        })
        .flatten();
    let through_compiled = || {
        if let Some((c, image, mask)) = &compiled {
            let _ = std::hint::black_box(c.forward(image, mask, [0.4, 0.6]));
        }
    };
    let one_core =
        |f: &(dyn Fn() + Sync)| match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
            Ok(pool) => pool.install(|| median_of_10(f)),
            Err(_) => median_of_10(f),
        };
    let inference_burn_s = one_core(&through_burn);
    let inference_s = if compiled.is_some() {
        one_core(&through_compiled)
    } else {
        inference_burn_s
    };
    let task = Schedule::task();
    let task_s =
        task.stages[0].epochs as f64 * step_s + frozen_s + task.stages[1].epochs as f64 * head_s;
    TrainBench {
        width: cfg.width,
        height: cfg.height,
        batch,
        threads: rayon_threads(),
        train_samples_per_s: batch as f64 / step_s,
        train_step_ms: step_s * 1e3,
        frozen_features_ms: frozen_s * 1e3,
        head_epoch_ms: head_s * 1e3,
        inference_ms: inference_s * 1e3,
        inference_burn_ms: inference_burn_s * 1e3,
        task_schedule_s: task_s,
    }
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
}
