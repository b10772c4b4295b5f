//! `psi-capture`: where episodes come from. This first part is the RGB-D renderer the
//! synthetic human demonstrations are drawn with: procedural meshes ([`mesh`]), a z-buffer
//! rasterizer with D455-like intrinsics ([`render`]) and a D455-like depth noise model
//! ([`noise`]).

pub mod bench;
pub mod episode;
pub mod mesh;
pub mod motion;
pub mod noise;
pub mod preview;
pub mod render;
pub mod scene;

pub use mesh::Mesh;
pub use noise::DepthNoise;
pub use render::{Frame, Intrinsics, Material, Object, Renderer};
