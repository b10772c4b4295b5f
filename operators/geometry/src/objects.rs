//! The built-in objects of the paper's four tasks: a bottle (pick-and-place), a can (pour), a
//! ladle (stir) and a marker (draw). Capture renders them; model-based tracking registers to
//! the same shapes when an episode names no mesh file.

use nalgebra::{Isometry3, Vector3};

use crate::Mesh;

/// One part of an object: a mesh placed in the object's frame, and its colour.
#[derive(Clone, Debug)]
pub struct Part {
    pub mesh: Mesh,
    pub pose: Isometry3<f32>,
    /// Flat RGB colour (a renderer's solid material).
    pub rgb: [u8; 3],
}

impl Part {
    pub fn new(mesh: Mesh, pose: Isometry3<f32>, rgb: [u8; 3]) -> Part {
        Part { mesh, pose, rgb }
    }
}

/// A built-in object's parts (meshes placed in its frame, z up from its base) and height:
/// what the scenes use and what model-based tracking registers to.
pub fn builtin(name: &str) -> Option<(Vec<Part>, f32)> {
    Some(match name {
        "bottle" => (
            vec![Part::new(
                Mesh::cylinder(0.033, 0.22, 40),
                Isometry3::identity(),
                [40, 110, 190],
            )],
            0.22,
        ),
        "can" => (
            vec![Part::new(
                Mesh::cylinder(0.033, 0.122, 40),
                Isometry3::identity(),
                [190, 40, 40],
            )],
            0.122,
        ),
        "ladle" => (
            vec![
                Part::new(
                    Mesh::cylinder(0.04, 0.03, 32),
                    Isometry3::identity(),
                    [200, 200, 210],
                ),
                Part::new(
                    Mesh::cuboid(Vector3::new(0.008, 0.008, 0.13)),
                    Isometry3::translation(0.0, 0.0, 0.15),
                    [60, 60, 70],
                ),
            ],
            0.28,
        ),
        "marker" => (
            vec![Part::new(
                Mesh::cylinder(0.01, 0.13, 20),
                Isometry3::identity(),
                [30, 30, 30],
            )],
            0.13,
        ),
        // The held-out objects (capture's `objects: held-out`): one per task, of another shape
        // and size than the object the policies train on, for the generalisation rows.
        "square-bottle" => (
            vec![Part::new(
                Mesh::cuboid(Vector3::new(0.028, 0.028, 0.09)),
                Isometry3::translation(0.0, 0.0, 0.09),
                [60, 150, 90],
            )],
            0.18,
        ),
        "cup" => (
            vec![Part::new(
                Mesh::cylinder(0.04, 0.095, 40),
                Isometry3::identity(),
                [230, 150, 40],
            )],
            0.095,
        ),
        "spatula" => (
            vec![
                Part::new(
                    Mesh::cuboid(Vector3::new(0.035, 0.012, 0.02)),
                    Isometry3::translation(0.0, 0.0, 0.02),
                    [210, 190, 150],
                ),
                Part::new(
                    Mesh::cuboid(Vector3::new(0.009, 0.009, 0.12)),
                    Isometry3::translation(0.0, 0.0, 0.16),
                    [120, 70, 40],
                ),
            ],
            0.28,
        ),
        "pen" => (
            vec![Part::new(
                Mesh::cylinder(0.008, 0.15, 20),
                Isometry3::identity(),
                [20, 40, 160],
            )],
            0.15,
        ),
        _ => return None,
    })
}
