//! `psi-geometry`: the shapes and frames every PSI stage shares, in one place.
//!
//! Capture makes episodes, perceive tracks them, imitate learns from them; each needs the
//! same few things, and this crate is their one home (as parry is for rapier's shapes):
//!
//! * [`Pinhole`] — the camera model every stage computes with (projection, unprojection, and
//!   the pixel-centre convention stated once);
//! * [`RgbdFrame`] — one RGB-D frame: 8-bit RGB, depth in millimetres, the object's mask;
//! * [`Mesh`] and [`meshio`] — triangle meshes, and reading them from OBJ, STL and PLY files;
//! * [`objects`] — the built-in objects of the paper's four tasks (the shapes capture renders
//!   and model-based tracking registers to);
//! * [`assemble`] — putting an episode back together from a capture stream (its
//!   `EpisodeInfo` and per-frame images, in any order).
//!
//! Poses and episode metadata are messages and live in `psi-msgs` (`Pose`, `EpisodeInfo`, and
//! `CameraModel`, the wire form of [`Pinhole`]), which this crate builds on.
//!
//! ```
//! let (parts, height) = psi_geometry::objects::builtin("bottle").unwrap();
//! assert_eq!(parts.len(), 1);
//! assert!((height - 0.22).abs() < 1e-6);
//! ```
//!
//! Crates chosen for mesh files, one maintained reader per format rather than three
//! hand-written parsers: `tobj` (OBJ; triangulates polygons), `stl_io` (ASCII and binary STL;
//! merges the per-facet vertices), `ply-rs-bw` (ASCII and binary PLY; the maintained fork of
//! ply-rs).

pub mod assemble;
pub mod camera;
pub mod frame;
pub mod mesh;
pub mod meshio;
pub mod objects;

pub use assemble::{Episode, EpisodeAssembler, FirstFrame, FirstFrames};
pub use camera::Pinhole;
pub use frame::{Image, RgbdFrame};
pub use mesh::Mesh;
