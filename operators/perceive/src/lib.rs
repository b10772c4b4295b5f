//! PSI's Perceive step: the manipulated object's 6-DoF trajectory through an RGB-D video.
//!
//! - [`cloud`]: masks → object points; the object centre u (paper, appendix "3D object
//!   center calculation").
//! - [`outlier`]: statistical outlier removal with Open3D's semantics.
//! - [`gicp`]: Generalized ICP between two clouds, coarse to fine.
//!
//! Neighbour search is kiddo (DESIGN §7: the fastest maintained k-d tree measured here, and
//! its immutable tree suits clouds built once and queried thousands of times).
//! Mask erosion is imageproc's (`erode(LInf, 1|2)` = the paper's 3×3 / 5×5 kernels).

pub mod accuracy;
pub mod bench;
pub mod cloud;
pub mod eval;
pub mod gicp;
pub mod knn;
pub mod mask;
pub mod model;
pub mod operator;
pub mod outlier;
pub mod output;
pub mod posegraph;
pub mod track;
