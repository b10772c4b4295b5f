//! Which tracker, and where its masks come from: the names graphs and the command line use.

/// Which tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Model-free: GICP between frames and a pose graph.
    Icp,
    /// Model-based: the object's mesh registered to each frame.
    Model,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Icp => "icp",
            Method::Model => "model",
        }
    }
}

/// Where the tracker's masks come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskSource {
    /// Every frame's mask from the episode (a segmentation model's, or ground truth).
    Given,
    /// Frame 0's mask from the episode; later ones carried along by the tracked motion.
    First,
    /// Frame 0's mask grown from a prompt pixel (the given mask's centroid, as a user would
    /// click on the object); later ones carried along.
    Prompt,
}

impl MaskSource {
    pub fn name(self) -> &'static str {
        match self {
            MaskSource::Given => "given",
            MaskSource::First => "first",
            MaskSource::Prompt => "prompt",
        }
    }
}

/// The centroid pixel of a mask.
pub fn mask_centroid(mask: &[u8], width: u32) -> Option<(u32, u32)> {
    let (mut su, mut sv, mut n) = (0u64, 0u64, 0u64);
    for (i, &m) in mask.iter().enumerate() {
        if m != 0 {
            su += i as u64 % width as u64;
            sv += i as u64 / width as u64;
            n += 1;
        }
    }
    (n > 0).then(|| ((su / n) as u32, (sv / n) as u32))
}
