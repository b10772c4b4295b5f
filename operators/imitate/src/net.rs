//! The PSI policy network (paper §3.4, appendix "Network architecture and optimizer").
//!
//! ```text
//! RGB image  ─ ResNet18 ─ 512 ┐
//! mask       ─ ResNet18 ─ 512 ┼─ concat ─ MLP 512, 512 ─┬─ trajectory head 128, 128 → 16 × 6
//! goal (u,v) ─ Linear  ─  32 ┘                          └─ grasp head 64, 64 → K logits
//! ```
//!
//! The goal embedding sees the goal point and, by default, the goal relative to the mask's
//! centroid (`goal_relative_to_mask`): the trajectory is expressed around the object, and
//! globally pooled ResNet features keep almost nothing of where the object is in the image,
//! so the absolute goal alone leaves the network to guess the displacement it must predict.
//! The paper does not say how the goal point is encoded.
//!
//! With `goal_skip` (not the paper's), a linear map of the goal features is added to the
//! trajectory head's output; training sets it to the least-squares line through the training
//! waypoints before the first epoch (`train::fit_goal_skip`), and the network learns the rest.
//!
//! The network is split where training needs it split: [`Encoder`] (both ResNets, the goal
//! embedding and the fuser) and the trajectory head are what the first stage trains; the grasp
//! head alone is what the second, frozen stage trains. A frozen encoder makes its 512-d
//! features constants, so the frozen stage computes them once and trains the head on them
//! (exactly what running the frozen network every epoch would compute, at a fraction of the
//! cost: see `train`).

use crate::{conv, linear, norm, pool};
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Initializer, Linear, LinearConfig, PaddingConfig2d, Relu,
};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Waypoints per predicted trajectory (the paper's 16).
pub const WAYPOINTS: usize = 16;

/// The network's shape. With `goal_skip` off (the default), everything but the input
/// resolution and K is the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// Input image width and height, pixels (the first frame and the mask are resized to it).
    pub width: usize,
    pub height: usize,
    /// Number of anchor grasps K.
    pub anchors: usize,
    /// Goal-point embedding size (32).
    pub goal_dim: usize,
    /// Fuser MLP width (two layers of 512).
    pub fuser_dim: usize,
    /// Trajectory decoder width (two layers of 128).
    pub trajectory_dim: usize,
    /// Grasp decoder width (two layers of 64).
    pub grasp_dim: usize,
    /// Channels of the ResNet's first stage (64 in ResNet18; the later stages double it).
    pub base_channels: usize,
    /// Embed the goal relative to the mask's centroid too (see the module docs).
    pub goal_relative_to_mask: bool,
    /// Add a linear map of the goal features (the goal point and its offset from the mask
    /// centroid) to the trajectory head's output, zero at initialisation. Not the paper's: with
    /// a dozen demonstrations the network fits each training image and a least-squares line
    /// from the goal predicts held-out waypoints twice as well, so the skip gives that line a
    /// direct path and leaves the network the rest.
    pub goal_skip: bool,
}

impl PolicyConfig {
    /// Whether the sizes are ones a policy can have (they may come from a file's metadata):
    /// input sides 8 to 4096, 1 to 256 anchors, layer widths 1 to 8192, 1 to 512 base channels.
    pub fn check(&self) -> Result<(), String> {
        let within = |name: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("`{name}: {v}` is out of range ({lo} to {hi})"))
            }
        };
        within("width", self.width, 8, 4096)?;
        within("height", self.height, 8, 4096)?;
        within("anchors", self.anchors, 1, 256)?;
        within("goal_dim", self.goal_dim, 1, 8192)?;
        within("fuser_dim", self.fuser_dim, 1, 8192)?;
        within("trajectory_dim", self.trajectory_dim, 1, 8192)?;
        within("grasp_dim", self.grasp_dim, 1, 8192)?;
        within("base_channels", self.base_channels, 1, 512)
    }

    /// A lower bound on the network's parameter count: the 3×3 convolutions of the two
    /// ResNet18 trunks alone (stage `s` has 4 of them of `b·2^s` channels squared, nine
    /// weights each, `b` = `base_channels`, less the first of stages 1–3, which takes
    /// half as many inputs), plus the fuser's second layer (`fuser_dim²`).
    pub fn least_parameters(&self) -> u128 {
        let b = self.base_channels as u128;
        let trunk: u128 = (0..4u32)
            .map(|s| {
                let c = b << s;
                9 * c * c * if s == 0 { 4 } else { 3 }
            })
            .sum();
        2 * trunk + (self.fuser_dim as u128).pow(2)
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            width: 64,
            height: 48,
            anchors: 8,
            goal_dim: 32,
            fuser_dim: 512,
            trajectory_dim: 128,
            grasp_dim: 64,
            base_channels: 64,
            goal_relative_to_mask: true,
            goal_skip: false,
        }
    }
}

/// ResNet's basic block: two 3×3 convolutions with batch norm, and a shortcut (a strided 1×1
/// convolution where the shape changes).
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub(crate) conv1: Conv2d,
    pub(crate) bn1: BatchNorm,
    pub(crate) conv2: Conv2d,
    pub(crate) bn2: BatchNorm,
    pub(crate) downsample: Option<(Conv2d, BatchNorm)>,
    pub(crate) relu: Relu,
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, pad: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(false)
        .init(device)
}

impl BasicBlock {
    fn new(cin: usize, cout: usize, stride: usize, device: &Device) -> BasicBlock {
        let downsample = (stride != 1 || cin != cout).then(|| {
            (
                conv(cin, cout, 1, stride, 0, device),
                BatchNormConfig::new(cout).init(device),
            )
        });
        BasicBlock {
            conv1: conv(cin, cout, 3, stride, 1, device),
            bn1: BatchNormConfig::new(cout).init(device),
            conv2: conv(cout, cout, 3, 1, 1, device),
            bn2: BatchNormConfig::new(cout).init(device),
            downsample,
            relu: Relu::new(),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        // `conv::forward`: on the CPU, tap products without the padding's zeros (`taps`);
        // `norm::batch_norm`: training's batch norm in two passes.
        let shortcut = match &self.downsample {
            Some((c, bn)) => norm::batch_norm(bn, conv::forward(c, x.clone())),
            None => x.clone(),
        };
        let y = self
            .relu
            .forward(norm::batch_norm(&self.bn1, conv::forward(&self.conv1, x)));
        let y = norm::batch_norm(&self.bn2, conv::forward(&self.conv2, y));
        self.relu.forward(y + shortcut)
    }

    /// [`BasicBlock::forward`] on pixel-major maps, `[C, H, W, B]` (see [`ResNet18::forward`]).
    fn forward_pixel_major(&self, x: Tensor<4>) -> Tensor<4> {
        let norm = norm::batch_norm_pixel_major;
        let shortcut = match &self.downsample {
            Some((c, bn)) => norm(bn, conv::forward_pixel_major(c, x.clone())),
            None => x.clone(),
        };
        let y = self
            .relu
            .forward(norm(&self.bn1, conv::forward_pixel_major(&self.conv1, x)));
        let y = norm(&self.bn2, conv::forward_pixel_major(&self.conv2, y));
        self.relu.forward(y + shortcut)
    }
}

/// ResNet18: a 7×7 stride-2 stem, a 3×3 max-pool, four stages of two basic blocks
/// (64, 128, 256, 512 channels), global average pooling.
#[derive(Module, Debug)]
pub struct ResNet18 {
    pub(crate) stem: Conv2d,
    pub(crate) stem_bn: BatchNorm,
    pub(crate) pool: MaxPool2d,
    pub(crate) blocks: Vec<BasicBlock>,
    pub(crate) avg: AdaptiveAvgPool2d,
    pub(crate) relu: Relu,
}

impl ResNet18 {
    /// A ResNet18 over `channels`-channel images; features are `8 × base` wide (512).
    pub fn new(channels: usize, base: usize, device: &Device) -> ResNet18 {
        let mut blocks = Vec::new();
        let mut cin = base;
        for (stage, mult) in [1, 2, 4, 8].into_iter().enumerate() {
            let cout = base * mult;
            blocks.push(BasicBlock::new(
                cin,
                cout,
                if stage == 0 { 1 } else { 2 },
                device,
            ));
            blocks.push(BasicBlock::new(cout, cout, 1, device));
            cin = cout;
        }
        ResNet18 {
            stem: conv(channels, base, 7, 2, 3, device),
            stem_bn: BatchNormConfig::new(base).init(device),
            pool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            blocks,
            avg: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
            relu: Relu::new(),
        }
    }

    /// `[B, C, H, W]` → `[B, 8 × base]`.
    ///
    /// On the CPU the stages run on pixel-major maps, `[C, H, W, B]`, the layout the tap
    /// products compute in (`taps`): one transpose after the pool instead of two around every
    /// convolution. The values are the same either way, to float rounding.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let pixel_major = conv::pixel_major(&x);
        self.forward_laid_out(x, pixel_major)
    }

    fn forward_laid_out(&self, x: Tensor<4>, pixel_major: bool) -> Tensor<2> {
        let x = pool::max_pool(
            &self.pool,
            self.relu.forward(norm::batch_norm(
                &self.stem_bn,
                conv::forward(&self.stem, x),
            )),
        );
        if pixel_major {
            let mut x = x.permute([1, 2, 3, 0]);
            for b in &self.blocks {
                x = b.forward_pixel_major(x);
            }
            let [c, h, w, b] = x.dims();
            return x
                .reshape([c, h * w, b])
                .mean_dim(1)
                .reshape([c, b])
                .swap_dims(0, 1);
        }
        let mut x = x;
        for b in &self.blocks {
            x = b.forward(x);
        }
        self.avg.forward(x).flatten(1, 3)
    }
}

/// Two linear layers with ReLU, then a linear output (a decoder head).
#[derive(Module, Debug)]
pub struct Head {
    pub(crate) l1: Linear,
    pub(crate) l2: Linear,
    pub(crate) out: Linear,
    pub(crate) relu: Relu,
}

impl Head {
    fn new(input: usize, hidden: usize, output: usize, device: &Device) -> Head {
        Head {
            l1: LinearConfig::new(input, hidden).init(device),
            l2: LinearConfig::new(hidden, hidden).init(device),
            out: LinearConfig::new(hidden, output).init(device),
            relu: Relu::new(),
        }
    }

    /// The same head with its output layer set to `logits` whatever the input: zero weights,
    /// `logits` as the bias (one per output). The hidden layers keep their weights, so the
    /// output weights still get gradients and learn from there.
    pub fn starting_at(mut self, logits: &[f32]) -> Head {
        let weight = self.out.weight.val();
        let device = weight.device();
        let dims = weight.dims();
        self.out.weight = burn::module::Param::from_tensor(Tensor::zeros(dims, &device));
        let bias = TensorData::new(logits.to_vec(), [logits.len()]);
        self.out.bias = Some(burn::module::Param::from_tensor(Tensor::from_data(
            bias, &device,
        )));
        self
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.relu.forward(linear::forward(&self.l1, x));
        let x = self.relu.forward(linear::forward(&self.l2, x));
        linear::forward(&self.out, x)
    }
}

/// Everything before the heads: image and mask features, the goal embedding, the fuser.
#[derive(Module, Debug)]
pub struct Encoder {
    pub(crate) rgb: ResNet18,
    pub(crate) mask: ResNet18,
    pub(crate) goal: Linear,
    pub(crate) goal_relative_to_mask: bool,
    pub(crate) fuse1: Linear,
    pub(crate) fuse2: Linear,
    pub(crate) relu: Relu,
}

impl Encoder {
    /// `image [B,3,H,W]` (normalised), `mask [B,1,H,W]` (0/1), `goal [B,2]` (in [0,1]) →
    /// `[B, fuser_dim]`.
    pub fn forward(&self, image: Tensor<4>, mask: Tensor<4>, goal: Tensor<2>) -> Tensor<2> {
        let goal = self.goal_features(&mask, goal);
        let f_rgb = self.rgb.forward(image);
        let f_mask = self.mask.forward(mask);
        self.fuse(f_rgb, f_mask, goal)
    }

    /// The RGB image's ResNet18.
    pub fn rgb(&self) -> &ResNet18 {
        &self.rgb
    }

    /// The mask's ResNet18.
    pub fn mask(&self) -> &ResNet18 {
        &self.mask
    }

    /// Everything after the two ResNets: the goal embedding of `goal_features` (see
    /// [`Encoder::goal_features`]), the concatenation, the fuser → `[B, fuser_dim]`.
    pub fn fuse(&self, f_rgb: Tensor<2>, f_mask: Tensor<2>, goal_features: Tensor<2>) -> Tensor<2> {
        let g = self
            .relu
            .forward(linear::forward(&self.goal, goal_features));
        let x = Tensor::cat(vec![f_rgb, f_mask, g], 1);
        let x = self.relu.forward(linear::forward(&self.fuse1, x));
        self.relu.forward(linear::forward(&self.fuse2, x))
    }
}

impl Encoder {
    /// What the goal embedding sees: `[B, 4]` (the goal centred, and its offset from the
    /// mask's centroid doubled: inputs of about unit range, so the embedding learns at the
    /// pace of the rest) or `[B, 2]` (the goal alone).
    pub fn goal_features(&self, mask: &Tensor<4>, goal: Tensor<2>) -> Tensor<2> {
        if self.goal_relative_to_mask {
            let offset = (goal.clone() - mask_centroid(mask)).mul_scalar(2.0);
            Tensor::cat(vec![goal.sub_scalar(0.5), offset], 1)
        } else {
            goal
        }
    }
}

/// A point in pixel coordinates (pixel `i`'s centre at `i`, the world's convention) as
/// the network sees it, in image-size units: `((u + ½)/w, (v + ½)/h)`, so pixel `i`'s centre
/// is at `(i + ½)/w` as in [`mask_centroid`] and the image spans [0, 1].
pub fn image_fraction(px: [f64; 2], w: u32, h: u32) -> [f32; 2] {
    [
        ((px[0] + 0.5) / w.max(1) as f64) as f32,
        ((px[1] + 0.5) / h.max(1) as f64) as f32,
    ]
}

/// The centroid of each mask of `[B,1,H,W]` in image-size units (pixel centres at
/// `(i + 0.5) / size`, as the goal point), `[B, 2]`; an empty mask gives (0, 0).
///
/// The sums weigh pixel `i` by the odd integer `2i + 1` and scale by `1 / (2·size)` after: for a
/// 0/1 mask every sum is then an integer below 2²⁴ (at the policy's input sizes), exact in f32
/// in whatever order a backend takes it. burn-flex's sums along the last axis split over as
/// many SIMD lanes as the CPU has, so weights `(i + 0.5) / size` gave centroids that differed in
/// their last bits between CPUs.
pub fn mask_centroid(mask: &Tensor<4>) -> Tensor<2> {
    let [b, _, h, w] = mask.dims();
    let device = mask.device();
    let odd = |n: usize| (0..n).map(|i| (2 * i + 1) as f32).collect::<Vec<f32>>();
    let xs = Tensor::<4>::from_data(TensorData::new(odd(w), [1, 1, 1, w]), &device);
    let ys = Tensor::<4>::from_data(TensorData::new(odd(h), [1, 1, h, 1]), &device);
    let total = |t: Tensor<4>| t.sum_dim(3).sum_dim(2).reshape([b, 1]);
    let area = total(mask.clone()).add_scalar(1e-6);
    let cx = total(mask.clone() * xs).div_scalar((2 * w) as f32) / area.clone();
    let cy = total(mask.clone() * ys).div_scalar((2 * h) as f32) / area;
    Tensor::cat(vec![cx, cy], 1)
}

/// The PSI policy: (first frame, mask, goal point) → (16 waypoints × 6, K grasp logits).
#[derive(Module, Debug)]
pub struct Policy {
    pub encoder: Encoder,
    pub trajectory: Head,
    pub grasp: Head,
    /// The linear goal skip (`PolicyConfig::goal_skip`).
    pub goal_skip: Option<Linear>,
}

impl Policy {
    /// A freshly initialised network (burn's default initialisers), drawing from the backend's
    /// shared generator: use [`Policy::seeded`], which holds the generator while it draws.
    pub fn new(config: &PolicyConfig, device: &Device) -> Policy {
        let feat = 8 * config.base_channels;
        let encoder = Encoder {
            rgb: ResNet18::new(3, config.base_channels, device),
            mask: ResNet18::new(1, config.base_channels, device),
            goal: LinearConfig::new(
                if config.goal_relative_to_mask { 4 } else { 2 },
                config.goal_dim,
            )
            .init(device),
            goal_relative_to_mask: config.goal_relative_to_mask,
            fuse1: LinearConfig::new(2 * feat + config.goal_dim, config.fuser_dim).init(device),
            fuse2: LinearConfig::new(config.fuser_dim, config.fuser_dim).init(device),
            relu: Relu::new(),
        };
        let goal_inputs = if config.goal_relative_to_mask { 4 } else { 2 };
        Policy {
            encoder,
            trajectory: Head::new(
                config.fuser_dim,
                config.trajectory_dim,
                WAYPOINTS * 6,
                device,
            ),
            grasp: Head::new(config.fuser_dim, config.grasp_dim, config.anchors, device),
            goal_skip: config.goal_skip.then(|| {
                LinearConfig::new(goal_inputs, WAYPOINTS * 6)
                    .with_initializer(Initializer::Zeros)
                    .init(device)
            }),
        }
    }

    /// The trajectory `[B, 16·6]` from the encoder's features, plus the goal skip if any.
    pub fn trajectory_of(
        &self,
        features: Tensor<2>,
        mask: &Tensor<4>,
        goal: Tensor<2>,
    ) -> Tensor<2> {
        let t = self.trajectory.forward(features);
        match &self.goal_skip {
            Some(skip) => t + linear::forward(skip, self.encoder.goal_features(mask, goal)),
            None => t,
        }
    }

    /// `(trajectory [B, 16·6], grasp logits [B, K])`.
    pub fn forward(
        &self,
        image: Tensor<4>,
        mask: Tensor<4>,
        goal: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let f = self.encoder.forward(image, mask.clone(), goal.clone());
        (
            self.trajectory_of(f.clone(), &mask, goal),
            self.grasp.forward(f),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_have_the_papers_shapes() {
        let device = Device::flex();
        let cfg = PolicyConfig {
            width: 32,
            height: 24,
            base_channels: 8,
            ..PolicyConfig::default()
        };
        let p = Policy::seeded(&cfg, 0, &device);
        let (t, g) = p.forward(
            Tensor::zeros([3, 3, 24, 32], &device),
            Tensor::zeros([3, 1, 24, 32], &device),
            Tensor::zeros([3, 2], &device),
        );
        assert_eq!(t.dims(), [3, WAYPOINTS * 6]);
        assert_eq!(g.dims(), [3, 8]);
    }

    /// The CPU's pixel-major stages compute what the batch-major ones do: features, the
    /// input's gradient and a layer's weights' gradient, within float rounding.
    #[test]
    fn pixel_major_stages_are_the_batch_major_ones() {
        use burn::tensor::Distribution;
        let device = crate::device().autodiff();
        let net = ResNet18::new(3, 16, &device);
        let x = Tensor::<4>::random([3, 3, 24, 32], Distribution::Normal(0.0, 1.0), &device)
            .require_grad();
        assert!(
            conv::pixel_major(&x),
            "the CPU takes the pixel-major stages"
        );
        let probe = Tensor::<2>::random([3, 128], Distribution::Normal(0.0, 1.0), &device);
        let run = |pixel_major: bool| {
            let f = net.forward_laid_out(x.clone(), pixel_major);
            let grads = (f.clone() * probe.clone()).sum().backward();
            let dx = x.grad(&grads).expect("x's gradient");
            let dw = net.blocks[3]
                .conv1
                .weight
                .val()
                .grad(&grads)
                .expect("a weight gradient");
            (f, dx, dw)
        };
        let ((f, dx, dw), (f0, dx0, dw0)) = (run(true), run(false));
        let close = |a: Tensor<1>, b: Tensor<1>, what: &str| {
            let scale = b.clone().abs().max().into_scalar::<f32>().max(1e-3);
            let diff = (a - b).abs().max().into_scalar::<f32>();
            assert!(diff <= 1e-4 * scale, "{what}: {diff} (scale {scale})");
        };
        close(f.flatten(0, 1), f0.flatten(0, 1), "features");
        close(dx.flatten(0, 3), dx0.flatten(0, 3), "input gradient");
        close(dw.flatten(0, 3), dw0.flatten(0, 3), "weight gradient");
    }

    #[test]
    fn mask_centroid_is_the_mean_pixel_centre() {
        let device = Device::flex();
        // 4 × 2 masks: the right column of the first row; the whole second image; nothing.
        let mut m = vec![0f32; 3 * 2 * 4];
        m[3] = 1.0;
        m[8..16].iter_mut().for_each(|v| *v = 1.0);
        let c = mask_centroid(&Tensor::from_data(
            TensorData::new(m, [3, 1, 2, 4]),
            &device,
        ));
        let c: Vec<f32> = c.into_data().try_to_vec::<f32>().unwrap();
        let want = [0.875, 0.25, 0.5, 0.5, 0.0, 0.0];
        for (a, b) in c.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{c:?}");
        }
    }
}
