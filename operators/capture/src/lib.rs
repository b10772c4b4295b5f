//! `psi-capture`: where episodes come from.
//!
//! * Synthetic human demonstrations ([`synth`]): the table-top scenes of the paper's four tasks
//!   ([`scene`]), human-like motion ([`motion`]), the hand that holds the object, hard cases
//!   (fast motion with blur, heavy occlusion), rendered by a z-buffer rasterizer with D455-like
//!   intrinsics ([`render`]) and depth noise ([`noise`]).
//! * Episode folders, BOP-style ([`folder`]): written by `psi demo generate` ([`episode`]),
//!   read and validated for real recordings and public datasets.
//! * The streaming sources `capture.synthetic` and `capture.folder` ([`operator`]), and the
//!   [`assemble::EpisodeAssembler`] a consumer uses to put an episode's frames back together.
//! * Object meshes from OBJ/STL/PLY files ([`meshio`]); previews ([`preview`]).

pub mod assemble;
pub mod bench;
pub mod episode;
pub mod folder;
pub mod mesh;
pub mod meshio;
pub mod motion;
pub mod noise;
pub mod operator;
pub mod preview;
pub mod render;
pub mod scene;
pub mod synth;

pub use folder::{EpisodeFolder, EpisodeWriter, FolderError};
pub use mesh::Mesh;
pub use noise::DepthNoise;
pub use render::{Frame, Intrinsics, Layer, Material, Object, Rect, Renderer};
pub use synth::{EpisodeOptions, HardCase, RgbdFrame, SyntheticEpisode};
