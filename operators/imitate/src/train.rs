//! Training: losses, the two-stage schedules, batching, progress.
//!
//! A [`Schedule`] is a list of [`Stage`]s. The paper's two (appendix):
//! * **task** — 1000 epochs on L_traj, then 500 on L_grasp alone with everything but the grasp
//!   head frozen, at 0.1× lr;
//! * **pretrain** — 800 epochs on L_traj, then 200 on L_traj + 0.01 L_grasp.
//!
//! L_traj is the MSE over the 16 × 6 waypoint values, L_grasp the binary cross-entropy of the
//! K grasp logits against the pair labels. AdamW, lr 1e-4, batch 64 (the whole set when it is
//! smaller).
//!
//! Where the time goes, and what is cached: a stage that trains only the grasp head runs the
//! frozen encoder once per sample (batch norm in inference mode, as frozen layers are) and
//! trains the head on the cached 512-d features — the same losses and gradients as running
//! the frozen network every epoch, at the cost of the head alone. A stage on L_traj alone
//! skips the grasp head (it would get no gradient). A full-network step runs the two ResNets
//! side by side, forward and backward ([`step_gradients`], [`crate::branches`]), and AdamW
//! in one pass per parameter ([`crate::adamw`]): 1.7× the step rate of burn's sequential
//! graph and optimiser on two cores.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::branches;
use crate::dataset::{Dataset, resize_observation};
use crate::net::{Head, Policy, PolicyConfig, WAYPOINTS};

/// What a stage minimises.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Loss {
    /// L_traj.
    Trajectory,
    /// L_grasp.
    Grasp,
    /// L_traj + w · L_grasp.
    Both { grasp_weight: f64 },
}

/// One stage of a schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    pub epochs: usize,
    pub loss: Loss,
    /// Multiplies the base learning rate.
    #[serde(default = "one")]
    pub lr_scale: f64,
    /// Train the grasp head only; everything else is frozen.
    #[serde(default)]
    pub grasp_head_only: bool,
    /// Start the grasp head's output layer at the prior before the stage's first epoch: zero
    /// weights and, for anchor k, the bias logit((f_k + 1) / (n + 2)) of its feasible count
    /// f_k among the n training samples (Laplace's rule, finite where an anchor is always or
    /// never feasible). The head then begins where a head that ignores the image ends — each
    /// anchor scored by how often it worked — and its training moves it only as far as the
    /// features tell it more; a freshly drawn output layer instead starts anywhere, and a
    /// laptop schedule's few steps at 0.1× lr leave it near there.
    #[serde(default)]
    pub from_prior: bool,
}

fn one() -> f64 {
    1.0
}

/// A named list of stages.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    pub name: String,
    pub stages: Vec<Stage>,
}

impl Schedule {
    /// The paper's task-specific schedule.
    pub fn task() -> Schedule {
        Schedule {
            name: "task".into(),
            stages: vec![
                Stage {
                    epochs: 1000,
                    loss: Loss::Trajectory,
                    lr_scale: 1.0,
                    grasp_head_only: false,
                    from_prior: false,
                },
                Stage {
                    epochs: 500,
                    loss: Loss::Grasp,
                    lr_scale: 0.1,
                    grasp_head_only: true,
                    from_prior: true,
                },
            ],
        }
    }

    /// The paper's pretraining schedule.
    pub fn pretrain() -> Schedule {
        Schedule {
            name: "pretrain".into(),
            stages: vec![
                Stage {
                    epochs: 800,
                    loss: Loss::Trajectory,
                    lr_scale: 1.0,
                    grasp_head_only: false,
                    from_prior: false,
                },
                Stage {
                    epochs: 200,
                    loss: Loss::Both { grasp_weight: 0.01 },
                    lr_scale: 1.0,
                    grasp_head_only: false,
                    from_prior: false,
                },
            ],
        }
    }

    /// The same stages with their epochs scaled (quick runs, tests), at least one each.
    pub fn scaled(mut self, factor: f64) -> Schedule {
        for s in &mut self.stages {
            s.epochs = ((s.epochs as f64 * factor).round() as usize).max(1);
        }
        self
    }

    pub fn by_name(name: &str) -> Option<Schedule> {
        match name {
            "task" => Some(Schedule::task()),
            "pretrain" => Some(Schedule::pretrain()),
            _ => None,
        }
    }
}

/// Optimiser settings (the paper's unless changed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    pub lr: f64,
    /// Samples per step; the whole set when it has fewer.
    pub batch: usize,
    /// AdamW's decoupled weight decay (PyTorch's default, the paper names none).
    pub weight_decay: f32,
    /// Seeds the initial weights and the batch order.
    pub seed: u64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            lr: 1e-4,
            batch: 64,
            weight_decay: 0.01,
            seed: 0,
        }
    }
}

/// ImageNet's channel statistics: the usual normalisation in front of a ResNet.
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// A dataset as tensors at the network's resolution, in the layouts the network takes.
pub struct Tensors {
    pub len: usize,
    /// The image, mask and goal values on the host, for shifted copies ([`Tensors::shifted`]).
    pub(crate) host: Option<Host>,
    pub image: Tensor<4>,
    pub mask: Tensor<4>,
    pub goal: Tensor<2>,
    pub trajectory: Tensor<2>,
    pub grasp: Tensor<2>,
}

/// Image and mask bytes (`w × h`, RGB / 0-1) → network inputs `[1,3,h,w]`, `[1,1,h,w]`
/// values (planar, normalised).
pub fn observation_values(image: &[u8], mask: &[u8], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let mut img = vec![0f32; 3 * w * h];
    for c in 0..3 {
        for p in 0..w * h {
            img[c * w * h + p] = (image[p * 3 + c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    (img, mask.iter().map(|&m| (m != 0) as u8 as f32).collect())
}

impl Tensors {
    /// Build the tensors of `ds`, resizing its images to the network's input size if needed.
    pub fn new(ds: &Dataset, cfg: &PolicyConfig, device: &Device) -> Tensors {
        let (w, h) = (cfg.width, cfg.height);
        let n = ds.samples.len();
        let (mut img, mut mask) = (
            Vec::with_capacity(n * 3 * w * h),
            Vec::with_capacity(n * w * h),
        );
        for s in &ds.samples {
            let resized;
            let (rgb, m) = if (ds.width, ds.height) == (w, h) {
                (&s.image, &s.mask)
            } else {
                // Sizes were checked when the sample entered the dataset.
                resized =
                    resize_observation(&s.image, &s.mask, ds.width as u32, ds.height as u32, w, h)
                        .expect("sample sizes match the dataset");
                (&resized.0, &resized.1)
            };
            let (i, m) = observation_values(rgb, m, w, h);
            img.extend(i);
            mask.extend(m);
        }
        let goal: Vec<f32> = ds.samples.iter().flat_map(|s| s.goal).collect();
        let traj: Vec<f32> = ds
            .samples
            .iter()
            .flat_map(|s| s.trajectory.into_iter().flatten())
            .collect();
        let grasp: Vec<f32> = ds
            .samples
            .iter()
            .flat_map(|s| s.grasp.iter().copied())
            .collect();
        Tensors {
            len: n,
            image: Tensor::from_data(TensorData::new(img.clone(), [n, 3, h, w]), device),
            mask: Tensor::from_data(TensorData::new(mask.clone(), [n, 1, h, w]), device),
            goal: Tensor::from_data(TensorData::new(goal.clone(), [n, 2]), device),
            host: Some(Host {
                image: img,
                mask,
                goal,
                width: w,
                height: h,
            }),
            trajectory: Tensor::from_data(TensorData::new(traj, [n, WAYPOINTS * 6]), device),
            grasp: Tensor::from_data(TensorData::new(grasp, [n, ds.anchors]), device),
        }
    }

    pub(crate) fn select(&self, idx: &[usize]) -> Tensors {
        if idx.len() == self.len && idx.iter().enumerate().all(|(i, &j)| i == j) {
            return Tensors {
                len: self.len,
                host: None,
                image: self.image.clone(),
                mask: self.mask.clone(),
                goal: self.goal.clone(),
                trajectory: self.trajectory.clone(),
                grasp: self.grasp.clone(),
            };
        }
        let ids = ids(idx, &self.image.device());
        Tensors {
            len: idx.len(),
            host: None,
            image: self.image.clone().select(0, ids.clone()),
            mask: self.mask.clone().select(0, ids.clone()),
            goal: self.goal.clone().select(0, ids.clone()),
            trajectory: self.trajectory.clone().select(0, ids.clone()),
            grasp: self.grasp.clone().select(0, ids),
        }
    }

    /// The samples `idx`, each moved by its `(dx, dy)` pixels in `shifts`: image and mask
    /// move together (edge pixels repeat into the uncovered border) and the goal point with
    /// them, so the object, the goal and their offset stay consistent while their place in
    /// the image changes. The trajectory (relative to the object) and the grasp labels stay.
    pub fn shifted(&self, idx: &[usize], shifts: &[(i32, i32)]) -> Tensors {
        let Some(host) = &self.host else {
            return self.select(idx);
        };
        let (w, h) = (host.width, host.height);
        let plane = w * h;
        let n = idx.len();
        let (mut img, mut mask, mut goal) = (
            vec![0f32; n * 3 * plane],
            vec![0f32; n * plane],
            vec![0f32; n * 2],
        );
        for (k, (&i, &(dx, dy))) in idx.iter().zip(shifts).enumerate() {
            for y in 0..h {
                let sy = (y as i64 - dy as i64).clamp(0, h as i64 - 1) as usize;
                for x in 0..w {
                    let sx = (x as i64 - dx as i64).clamp(0, w as i64 - 1) as usize;
                    let (to, from) = (y * w + x, sy * w + sx);
                    for c in 0..3 {
                        img[(k * 3 + c) * plane + to] = host.image[(i * 3 + c) * plane + from];
                    }
                    mask[k * plane + to] = host.mask[i * plane + from];
                }
            }
            goal[2 * k] = host.goal[2 * i] + dx as f32 / w as f32;
            goal[2 * k + 1] = host.goal[2 * i + 1] + dy as f32 / h as f32;
        }
        let device = self.image.device();
        let ids = ids(idx, &device);
        Tensors {
            len: n,
            host: None,
            image: Tensor::from_data(TensorData::new(img, [n, 3, h, w]), &device),
            mask: Tensor::from_data(TensorData::new(mask, [n, 1, h, w]), &device),
            goal: Tensor::from_data(TensorData::new(goal, [n, 2]), &device),
            trajectory: self.trajectory.clone().select(0, ids.clone()),
            grasp: self.grasp.clone().select(0, ids),
        }
    }
}

/// The host copy of a set's inputs.
pub(crate) struct Host {
    image: Vec<f32>,
    mask: Vec<f32>,
    goal: Vec<f32>,
    width: usize,
    height: usize,
}

/// Sample indices as an index tensor.
fn ids(idx: &[usize], device: &Device) -> Tensor<1, burn::tensor::Int> {
    Tensor::from_data(
        TensorData::new(
            idx.iter().map(|&i| i as i64).collect::<Vec<_>>(),
            [idx.len()],
        ),
        device,
    )
}

/// The terms of the mean squared error L_traj, `(pred − target)²` element by element.
pub fn squared_errors(pred: Tensor<2>, target: Tensor<2>) -> Tensor<2> {
    (pred - target).powi_scalar(2)
}

/// The terms of the binary cross-entropy of logits L_grasp, element by element, in the stable
/// form max(x,0) − x·y + log(1 + e^−|x|).
pub fn bce_terms(logits: Tensor<2>, labels: Tensor<2>) -> Tensor<2> {
    logits.clone().clamp_min(0.0) - logits.clone() * labels
        + logits.abs().neg().exp().add_scalar(1.0).log()
}

/// A loss's value as training reports it: the mean of its terms, summed in f64 in index order
/// on the host. burn-flex's `mean` splits its sum over the CPU's SIMD lanes (8 with AVX2, 16 with
/// AVX-512), so the same terms gave losses that differ in their last bits from one CPU to
/// another; the gradients never depended on it (`∂ mean / ∂ xᵢ = 1/n`).
pub fn reported_mean(terms: Tensor<2>) -> f64 {
    let v = terms.into_data().try_to_vec::<f32>().unwrap_or_default();
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64
}

/// Per anchor, logit((f + 1) / (n + 2)) of its f feasible labels among the n rows of
/// `labels` `[n, K]` (see [`Stage::from_prior`]).
pub fn prior_logits(labels: &Tensor<2>) -> Vec<f32> {
    let [n, k] = labels.dims();
    let values = labels
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    (0..k)
        .map(|a| {
            let feasible: f32 = (0..n).filter_map(|i| values.get(i * k + a)).sum();
            let p = (feasible + 1.0) / (n as f32 + 2.0);
            (p / (1.0 - p)).ln()
        })
        .collect()
}

/// The losses of one epoch (the mean over its batches).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLoss {
    pub stage: usize,
    pub epoch: usize,
    pub trajectory: Option<f64>,
    pub grasp: Option<f64>,
}

/// A small, seeded, portable generator for the batch order (splitmix64).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchOrder(u64);

impl BatchOrder {
    pub fn new(seed: u64) -> BatchOrder {
        BatchOrder(seed ^ 0x005e_ed0f_ba7c_4e5a)
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }

    /// A random image shift of at most `max` pixels each way.
    pub fn shift(&mut self, max: usize) -> (i32, i32) {
        let span = 2 * max as u64 + 1;
        let mut d = || (self.next() % span) as i32 - max as i32;
        (d(), d())
    }

    /// The batches of one epoch: the whole set in order when it fits one batch, else a
    /// shuffled partition.
    pub fn epoch(&mut self, n: usize, batch: usize) -> Vec<Vec<usize>> {
        let mut idx: Vec<usize> = (0..n).collect();
        if n <= batch {
            return vec![idx];
        }
        for i in (1..n).rev() {
            let j = (self.next() % (i as u64 + 1)) as usize;
            idx.swap(i, j);
        }
        idx.chunks(batch).map(<[usize]>::to_vec).collect()
    }
}

/// Set the policy's goal skip (if it has one) to the least-squares line from the goal
/// features to the waypoints of `data` (ridge 1e-4 on the slopes), so that training starts
/// from that line and the network learns what it misses. A zero-initialised skip moves about
/// `lr` per Adam step, too little in a laptop schedule's hundred steps to reach slopes of
/// tenths of a metre.
pub(crate) fn fit_goal_skip(mut policy: Policy, data: &Tensors) -> Policy {
    let Some(skip) = &policy.goal_skip else {
        return policy;
    };
    let x = policy.encoder.goal_features(&data.mask, data.goal.clone());
    let [n, d] = x.dims();
    let out = data.trajectory.dims()[1];
    let (Ok(x), Ok(y)) = (
        x.into_data().try_to_vec::<f32>(),
        data.trajectory.clone().into_data().try_to_vec::<f32>(),
    ) else {
        return policy;
    };
    if n == 0 {
        return policy;
    }
    // [x | 1] W = y: the normal equations with the bias column unregularised.
    let xa = nalgebra::DMatrix::<f64>::from_fn(n, d + 1, |i, j| {
        if j < d { f64::from(x[i * d + j]) } else { 1.0 }
    });
    let ya = nalgebra::DMatrix::<f64>::from_fn(n, out, |i, j| f64::from(y[i * out + j]));
    let mut normal = xa.transpose() * &xa;
    for j in 0..d {
        normal[(j, j)] += 1e-4 * n as f64;
    }
    let Some(w) = normal.lu().solve(&(xa.transpose() * ya)) else {
        return policy;
    };
    let device = skip.weight.val().device();
    let weight: Vec<f32> = (0..d)
        .flat_map(|j| (0..out).map(move |k| (j, k)))
        .map(|(j, k)| w[(j, k)] as f32)
        .collect();
    let bias: Vec<f32> = (0..out).map(|k| w[(d, k)] as f32).collect();
    let mut fitted = skip.clone();
    fitted.weight = burn::module::Param::from_tensor(Tensor::from_data(
        TensorData::new(weight, [d, out]),
        &device,
    ));
    fitted.bias = Some(burn::module::Param::from_tensor(Tensor::from_data(
        TensorData::new(bias, [out]),
        &device,
    )));
    policy.goal_skip = Some(fitted);
    policy
}

/// One full-network epoch (every stage but a grasp-head-only one).
pub(crate) fn epoch_full(
    policy: Policy,
    optim: &mut ModuleOptimizer,
    batches: Vec<Tensors>,
    loss: Loss,
    lr: f64,
) -> (Policy, EpochLoss) {
    let mut policy = policy;
    let (mut lt, mut lg, mut count) = (0.0, 0.0, 0.0);
    for batch in batches {
        let w = batch.len as f64;
        let (grads, t, g) = step_gradients(&policy, batch, loss);
        policy = optim.step(lr, policy, grads);
        lt += t.map(|t| t * w).unwrap_or(0.0);
        lg += g.map(|g| g * w).unwrap_or(0.0);
        count += w;
    }
    let has_t = !matches!(loss, Loss::Grasp);
    let has_g = !matches!(loss, Loss::Trajectory);
    (
        policy,
        EpochLoss {
            stage: 0,
            epoch: 0,
            trajectory: has_t.then_some(lt / count),
            grasp: has_g.then_some(lg / count),
        },
    )
}

/// A loss's mean, which the backward pass starts from, and its value as reported
/// ([`reported_mean`] of the same terms).
fn mean_and_reported(terms: Tensor<2>) -> (Tensor<1>, f64) {
    let reported = reported_mean(terms.clone().inner());
    (terms.mean(), reported)
}

/// The total loss of one batch from the encoder's features `f`, with L_traj and L_grasp as
/// reported.
fn losses(
    policy: &Policy,
    f: Tensor<2>,
    batch: &Tensors,
    loss: Loss,
) -> (Tensor<1>, Option<f64>, Option<f64>) {
    let trajectory = |f: Tensor<2>| {
        mean_and_reported(squared_errors(
            policy.trajectory_of(f, &batch.mask, batch.goal.clone()),
            batch.trajectory.clone(),
        ))
    };
    let grasp =
        |f: Tensor<2>| mean_and_reported(bce_terms(policy.grasp.forward(f), batch.grasp.clone()));
    match loss {
        Loss::Trajectory => {
            let (t, reported) = trajectory(f);
            (t, Some(reported), None)
        }
        Loss::Grasp => {
            let (g, reported) = grasp(f);
            (g, None, Some(reported))
        }
        Loss::Both { grasp_weight } => {
            let ((t, t_reported), (g, g_reported)) = (trajectory(f.clone()), grasp(f));
            (
                t + g.mul_scalar(grasp_weight),
                Some(t_reported),
                Some(g_reported),
            )
        }
    }
}

/// Every parameter's gradient of one batch's loss (with the terms of L_traj and L_grasp), the
/// two ResNets' forward and backward passes run side by side ([`branches`]). Their features
/// enter the rest of the network as fresh leaves; the rest's backward gives the loss's
/// gradient `g` with respect to each; each ResNet's backward is then that of ⟨features, g⟩,
/// whose gradient with respect to the features is `g`: the chain rule split at the
/// concatenation, the gradients of one backward through the whole network
/// (`the_split_backward_gives_the_whole_networks_gradients`).
pub(crate) fn step_gradients(
    policy: &Policy,
    batch: Tensors,
    loss: Loss,
) -> (GradientsParams, Option<f64>, Option<f64>) {
    let enc = &policy.encoder;
    let goal_features = enc.goal_features(&batch.mask, batch.goal.clone());
    let (image, mask) = (batch.image.clone(), batch.mask.clone());
    let (f_rgb, f_mask) = branches::join(|| enc.rgb().forward(image), || enc.mask().forward(mask));
    let (leaf_rgb, leaf_mask) = (
        f_rgb.clone().detach().require_grad(),
        f_mask.clone().detach().require_grad(),
    );
    let f = enc.fuse(leaf_rgb.clone(), leaf_mask.clone(), goal_features);
    let (total, t, g) = losses(policy, f, &batch, loss);
    let mut grads = total.backward();
    let (g_rgb, g_mask) = (
        leaf_rgb.grad_remove(&mut grads),
        leaf_mask.grad_remove(&mut grads),
    );
    let mut params = GradientsParams::from_module(&mut grads, policy);
    let backward = |f: Tensor<2>, g: Option<Tensor<2>>| {
        g.map(|g| (f * Tensor::from_inner(g)).sum().backward())
    };
    let (ga, gm) = branches::join(|| backward(f_rgb, g_rgb), || backward(f_mask, g_mask));
    for (grads, net) in [(ga, enc.rgb()), (gm, enc.mask())] {
        if let Some(mut grads) = grads {
            net.visit(&mut CollectGradients {
                grads: &mut grads,
                into: &mut params,
            });
        }
    }
    (params, t, g)
}

/// Moves a module's parameter gradients from a backward pass's `Gradients` into `into`.
struct CollectGradients<'a> {
    grads: &'a mut burn::tensor::Gradients,
    into: &'a mut GradientsParams,
}

impl ModuleVisitor for CollectGradients<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if !param.is_require_grad() {
            return;
        }
        if let Some(grad) = param.val().grad_remove(self.grads) {
            self.into.register(param.id, grad);
        }
    }
}

/// The frozen encoder's features of every sample, computed once (inference mode).
pub(crate) fn frozen_features(policy: &Policy, data: &Tensors, chunk: usize) -> Tensor<2> {
    let enc = policy.encoder.valid();
    let inner = |t: Tensor<4>| t.inner();
    let mut parts = Vec::new();
    let mut start = 0;
    while start < data.len {
        let end = (start + chunk).min(data.len);
        let r = start..end;
        let f = enc.forward(
            inner(data.image.clone().slice(r.clone())),
            inner(data.mask.clone().slice(r.clone())),
            data.goal.clone().slice(r).inner(),
        );
        parts.push(f);
        start = end;
    }
    Tensor::cat(parts, 0)
}

/// One epoch of the grasp head on cached features.
pub(crate) fn epoch_head(
    head: Head,
    optim: &mut ModuleOptimizer,
    features: &Tensor<2>,
    labels: &Tensor<2>,
    batches: &[Vec<usize>],
    lr: f64,
) -> (Head, f64) {
    let mut head = head;
    let (mut lg, mut count) = (0.0, 0.0);
    let device = features.device();
    for b in batches {
        let ids = Tensor::<1, burn::tensor::Int>::from_data(
            TensorData::new(b.iter().map(|&i| i as i64).collect::<Vec<_>>(), [b.len()]),
            &device,
        );
        let (f, y) = if b.len() == features.dims()[0] {
            (features.clone(), labels.clone())
        } else {
            (
                features.clone().select(0, ids.clone()),
                labels.clone().select(0, ids),
            )
        };
        let (g, reported) = mean_and_reported(bce_terms(head.forward(f), y));
        let grads = GradientsParams::from_grads(g.backward(), &head);
        head = optim.step(lr, head, grads);
        lg += reported * b.len() as f64;
        count += b.len() as f64;
    }
    (head, lg / count)
}

/// The AdamW of the paper's optimiser settings (fused on the CPU backend: [`crate::adamw`]).
pub fn adamw(cfg: &OptimConfig) -> crate::adamw::FusedAdamW {
    crate::adamw::FusedAdamW::new(cfg.weight_decay)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Dataset, TrainingSample};

    /// The reported loss is the f64 mean of the terms in index order, whatever the SIMD width,
    /// and agrees with burn's f32 `mean` (the one the gradients come from) to its rounding.
    #[test]
    fn a_reported_loss_is_the_f64_mean_of_its_terms_in_order() {
        let device = crate::device();
        let terms: Vec<f32> = (0..1344)
            .map(|i| (i as f32 * 0.37).sin().powi(2) / 3.0)
            .collect();
        let in_order = terms.iter().map(|&x| f64::from(x)).sum::<f64>() / terms.len() as f64;
        let t = Tensor::<2>::from_data(TensorData::new(terms, [12, 112]), &device);
        assert_eq!(reported_mean(t.clone()), in_order);
        let burns = f64::from(t.mean().into_data().try_to_vec::<f32>().unwrap()[0]);
        assert!(
            (burns - in_order).abs() <= 1e-6 * in_order,
            "{burns} vs {in_order}"
        );
        let none = Tensor::<2>::from_data(TensorData::new(Vec::<f32>::new(), [0, 112]), &device);
        assert!(reported_mean(none).is_nan());
    }

    #[test]
    fn a_shift_moves_image_mask_and_goal_together() {
        let (w, h) = (8usize, 6usize);
        let mut ds = Dataset {
            width: w,
            height: h,
            anchors: 2,
            robot: Some("xarm7".into()),
            samples: Vec::new(),
        };
        // One red pixel at (2, 1), the object's mask on it, the goal 3 px to its right.
        let mut image = vec![0u8; w * h * 3];
        image[(w + 2) * 3] = 255;
        let mut mask = vec![0u8; w * h];
        mask[w + 2] = 1;
        ds.push(TrainingSample {
            episode: "e".into(),
            task: None,
            source: "ground-truth".into(),
            image,
            mask,
            goal: [5.5 / w as f32, 1.5 / h as f32],
            trajectory: [[0.0, 0.0, 0.0, 0.1, 0.2, 0.3]; WAYPOINTS],
            grasp: vec![1.0, 0.0],
            kept: true,
        })
        .unwrap();
        let cfg = PolicyConfig {
            width: w,
            height: h,
            ..PolicyConfig::default()
        };
        let data = Tensors::new(&ds, &cfg, &crate::device());
        let moved = data.shifted(&[0], &[(2, 3)]);
        let m: Vec<f32> = moved.mask.into_data().try_to_vec::<f32>().unwrap();
        let lit: Vec<usize> = (0..w * h).filter(|&p| m[p] > 0.5).collect();
        assert_eq!(lit, vec![4 * w + 4], "the mask pixel moved by (2, 3)");
        let red: Vec<f32> = moved.image.into_data().try_to_vec::<f32>().unwrap();
        let brightest = (0..w * h)
            .max_by(|&a, &b| red[a].total_cmp(&red[b]))
            .unwrap();
        assert_eq!(brightest, 4 * w + 4, "the image moved with it");
        let g: Vec<f32> = moved.goal.into_data().try_to_vec::<f32>().unwrap();
        assert!(
            (g[0] * w as f32 - 7.5).abs() < 1e-5 && (g[1] * h as f32 - 4.5).abs() < 1e-5,
            "goal {g:?}"
        );
        // The labels do not move.
        let t: Vec<f32> = moved.trajectory.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(&t[..6], &[0.0, 0.0, 0.0, 0.1, 0.2, 0.3]);
        // Border pixels repeat the edge: the top rows copy row 0 (black), nothing wraps around.
        assert!(m[..3 * w].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_goal_skip_starts_at_the_least_squares_line_through_the_training_waypoints() {
        let (w, h) = (8usize, 6usize);
        let mut ds = Dataset {
            width: w,
            height: h,
            anchors: 2,
            robot: None,
            samples: Vec::new(),
        };
        // Six samples: the object at one of two pixels, the goal anywhere; each waypoint's
        // translation is a line in the goal and the goal's offset from the object.
        let line = |g: [f32; 2], c: [f32; 2], i: usize| -> [f32; 6] {
            let (dx, dy) = (g[0] - c[0], g[1] - c[1]);
            let s = (i + 1) as f32 / WAYPOINTS as f32;
            [
                0.0,
                0.0,
                0.01 * s,
                s * (0.3 * dx + 0.02),
                s * (0.2 * dy - 0.1 * g[0]),
                0.05 * s,
            ]
        };
        for k in 0..6usize {
            let px = if k % 2 == 0 { (2, 1) } else { (5, 4) };
            let mut mask = vec![0u8; w * h];
            mask[px.1 * w + px.0] = 1;
            let c = [
                (px.0 as f32 + 0.5) / w as f32,
                (px.1 as f32 + 0.5) / h as f32,
            ];
            let g = [0.1 + 0.13 * k as f32, 0.9 - 0.11 * (k * k % 5) as f32];
            let trajectory = std::array::from_fn(|i| line(g, c, i));
            ds.push(TrainingSample {
                episode: format!("e{k}"),
                task: None,
                source: "ground-truth".into(),
                image: vec![0u8; w * h * 3],
                mask,
                goal: g,
                trajectory,
                grasp: vec![1.0, 0.0],
                kept: true,
            })
            .unwrap();
        }
        let cfg = PolicyConfig {
            width: w,
            height: h,
            base_channels: 4,
            goal_skip: true,
            ..PolicyConfig::default()
        };
        let device = crate::device();
        let data = Tensors::new(&ds, &cfg, &device);
        let policy = fit_goal_skip(Policy::seeded(&cfg, 0, &device), &data);
        let skip = policy.goal_skip.as_ref().expect("a goal skip");
        let predicted: Vec<f32> = skip
            .forward(policy.encoder.goal_features(&data.mask, data.goal.clone()))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let want: Vec<f32> = data
            .trajectory
            .clone()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let worst = predicted
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 2e-3, "the fitted line misses a waypoint by {worst}");
        // Without the option there is no skip, and nothing is fitted.
        let plain = PolicyConfig {
            goal_skip: false,
            ..cfg
        };
        assert!(
            fit_goal_skip(Policy::seeded(&plain, 0, &device), &data)
                .goal_skip
                .is_none()
        );
    }

    /// Every parameter's gradient, flattened, in the module's visiting order.
    fn flat(policy: &Policy, grads: &GradientsParams) -> Vec<(ParamIdOf, Vec<f32>)> {
        struct Flat<'a>(&'a GradientsParams, Vec<(ParamIdOf, Vec<f32>)>);
        impl ModuleVisitor for Flat<'_> {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let g = self
                    .0
                    .get::<D>(param.id)
                    .map(|g| g.into_data().try_to_vec::<f32>().unwrap());
                self.1.push((param.id, g.unwrap_or_default()));
            }
        }
        let mut v = Flat(grads, Vec::new());
        policy.visit(&mut v);
        v.1
    }
    type ParamIdOf = burn::module::ParamId;

    #[test]
    fn the_split_backward_gives_the_whole_networks_gradients() {
        let cfg = PolicyConfig {
            width: 16,
            height: 12,
            base_channels: 4,
            goal_skip: true,
            ..PolicyConfig::default()
        };
        let device = crate::device().autodiff();
        let policy = Policy::seeded(&cfg, 3, &device);
        let n = 5;
        let data = Tensors {
            len: n,
            host: None,
            image: Tensor::random(
                [n, 3, 12, 16],
                burn::tensor::Distribution::Normal(0.0, 1.0),
                &device,
            ),
            mask: Tensor::random(
                [n, 1, 12, 16],
                burn::tensor::Distribution::Bernoulli(0.3),
                &device,
            ),
            goal: Tensor::random(
                [n, 2],
                burn::tensor::Distribution::Uniform(0.0, 1.0),
                &device,
            ),
            trajectory: Tensor::random(
                [n, WAYPOINTS * 6],
                burn::tensor::Distribution::Normal(0.0, 0.1),
                &device,
            ),
            grasp: Tensor::random([n, 8], burn::tensor::Distribution::Bernoulli(0.5), &device),
        };
        let loss = Loss::Both { grasp_weight: 0.5 };
        let (split, t, g) = step_gradients(&policy, data.select(&(0..n).collect::<Vec<_>>()), loss);
        let f = policy
            .encoder
            .forward(data.image.clone(), data.mask.clone(), data.goal.clone());
        let (total, t1, g1) = losses(&policy, f, &data, loss);
        let whole = GradientsParams::from_grads(total.backward(), &policy);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
        assert!(close(t.unwrap(), t1.unwrap()) && close(g.unwrap(), g1.unwrap()));
        let (a, b) = (flat(&policy, &split), flat(&policy, &whole));
        assert_eq!(a.len(), b.len());
        // Every trainable parameter has a gradient both ways, the same (to rounding).
        let with_grad = b.iter().filter(|(_, v)| !v.is_empty()).count();
        assert!(with_grad > 60, "only {with_grad} parameters have gradients");
        for ((id, x), (_, y)) in a.iter().zip(&b) {
            assert_eq!(
                x.len(),
                y.len(),
                "parameter {id}: a gradient one way and not the other"
            );
            let scale = y.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
            let worst = x
                .iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0f32, f32::max);
            assert!(
                worst <= 1e-4 * scale,
                "parameter {id}: gradients differ by {worst} (largest {scale})"
            );
        }
    }
}
