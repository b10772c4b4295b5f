//! `psi-capture`: where episodes come from.
//!
//! * Synthetic human demonstrations ([`synth`]): the table-top scenes of the paper's four tasks
//!   ([`scene`]), human-like motion ([`motion`]), the hand that holds the object, hard cases
//!   (fast motion with blur, heavy occlusion), rendered by a z-buffer rasterizer with D455-like
//!   intrinsics ([`render`]) and depth noise ([`noise`]).
//! * Episode folders, BOP-style ([`folder`]): written by `psi demo generate` ([`episode`]),
//!   read and validated for real recordings and public datasets.
//! * The streaming sources `capture.synthetic` and `capture.folder` ([`operator`]).
//! * Previews ([`preview`]).
//!
//! Frames, meshes and mesh files, the built-in objects and episode assembly live in
//! `psi-geometry`, shared with the other stages (re-exported here as [`assemble`], [`mesh`],
//! [`meshio`]).

pub mod bench;
pub mod episode;
pub mod folder;
pub mod motion;
pub mod noise;
pub mod operator;
pub mod preview;
pub mod render;
pub mod scene;
pub mod synth;

pub use folder::{EpisodeFolder, EpisodeWriter, FolderError};
// Shared with the other stages; re-exported under their old paths.
pub use noise::DepthNoise;
pub use psi_geometry::{Mesh, assemble, mesh, meshio};
pub use render::{Frame, Layer, Material, Object, Pinhole, Rect, Renderer};
pub use synth::{EpisodeOptions, HardCase, RgbdFrame, SyntheticEpisode};
