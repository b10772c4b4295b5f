//! PSI's Perceive step: the manipulated object's 6-DoF trajectory through an RGB-D video
//! (paper §3.2 and appendix "ICP implementation", "3D object center calculation").
//!
//! The pieces, in the order a frame meets them:
//! - [`cloud`]: masks → object points; the object centre u.
//! - [`mask`]: masks from a prompt pixel (RANSAC table plane, region growing) and carried
//!   from frame to frame by the tracked motion.
//! - [`outlier`]: statistical outlier removal with Open3D's semantics.
//! - [`knn`], [`gicp`]: exact k-NN sets and Generalized ICP between two clouds, coarse to fine.
//! - [`posegraph`]: SE(3) pose graphs solved by Levenberg–Marquardt (factrs, sparse; a dense
//!   reference solver beside it).
//! - [`track`]: the model-free tracker (skips, jump rejection, pose graph); [`model`]: the
//!   model-based one (the object's mesh).
//! - [`output`]: `ObjectTrack` / `ObjectTrajectory` messages, TUM files, obstacles seen in the
//!   first frame; [`operator`]: `perceive.icp` and `perceive.model`.
//! - [`accuracy`]: errors against ground truth (the accuracy report on synthetic episodes and
//!   the registration benchmark are `psi perceive eval` and `bench`, in the CLI, which renders
//!   the episodes with capture; this crate reads episodes, it does not make them);
//!   [`method`]: the trackers' and mask sources' names.
//!
//! ```no_run
//! use psi_geometry::Pinhole;
//! use psi_perceive::track::{track, FrameData, TrackSettings};
//! # let (depth, mask) = (vec![0u16; 640 * 480], vec![0u8; 640 * 480]);
//! let camera = Pinhole { width: 640, height: 480, fx: 390.0, fy: 390.0, cx: 319.5, cy: 239.5 };
//! let frames = [FrameData { depth_mm: &depth, mask: Some(&mask) }];
//! let t = track(&frames, &camera, &TrackSettings::default()).unwrap();
//! println!("u = {}, {} frames", t.center, t.motions.len());
//! ```
//!
//! Crates: kiddo for nearest-point queries (DESIGN §7: the fastest maintained k-d tree
//! measured here; its immutable tree suits clouds built once and queried thousands of times;
//! the k-nearest sets for covariances use a uniform grid of psi's own, [`knn`], faster on the
//! dense, even clouds of a depth camera); factrs
//! for the pose graph (measured here against tiny-solver and a dense LM: same optimum, 33 ms
//! vs 130 ms vs 500 ms on a 150-node graph; tiny-solver has no information matrices);
//! imageproc for mask erosion (`erode(LInf, 1|2)` = the paper's 3×3 / 5×5 kernels).

pub mod accuracy;
pub mod cloud;
pub mod gicp;
pub mod knn;
pub mod mask;
pub mod method;
pub mod model;
pub mod operator;
pub mod outlier;
pub mod output;
pub mod posegraph;
pub mod track;

pub use method::{MaskSource, Method, mask_centroid};
