//! The table-top scenes of the paper's four tasks, sampled per episode.
//!
//! World frame = the robot base: x forward (towards the human across the table), y left, z up;
//! the table top is z = 0. The camera is fixed on the robot's side, looking at the workspace.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::mesh::Mesh;
use crate::render::Material;

/// The four tasks of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    PickPlace,
    Pour,
    Stir,
    Draw,
}

impl Task {
    pub const ALL: [Task; 4] = [Task::PickPlace, Task::Pour, Task::Stir, Task::Draw];

    pub fn name(self) -> &'static str {
        match self {
            Task::PickPlace => "pick-place",
            Task::Pour => "pour",
            Task::Stir => "stir",
            Task::Draw => "draw",
        }
    }

    /// The manipulated object's name.
    pub fn object(self) -> &'static str {
        match self {
            Task::PickPlace => "bottle",
            Task::Pour => "can",
            Task::Stir => "ladle",
            Task::Draw => "marker",
        }
    }

    /// The task's held-out object: another shape and size, which no training episode shows
    /// (a square bottle, a wider and shorter cup, a flat spatula, a thinner and longer pen).
    pub fn held_out_object(self) -> &'static str {
        match self {
            Task::PickPlace => "square-bottle",
            Task::Pour => "cup",
            Task::Stir => "spatula",
            Task::Draw => "pen",
        }
    }
}

/// A task name that is none of the paper's four.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown task `{0}` (pick-place, pour, stir, draw)")]
pub struct UnknownTask(pub String);

impl std::str::FromStr for Task {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Task, UnknownTask> {
        Task::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| UnknownTask(s.to_string()))
    }
}

/// A rigid body of the scene: its mesh parts (in its own frame) and where it is.
#[derive(Clone, Debug)]
pub struct Body {
    pub name: String,
    pub parts: Vec<(Mesh, Isometry3<f32>, Material)>,
    pub pose: Isometry3<f32>,
}

/// One episode's scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub task: Task,
    pub table: Body,
    /// The manipulated object (its frame: origin at the base centre, z along its axis).
    pub object: Body,
    /// Its target: the goal location, the bowl, the pot or the whiteboard.
    pub target: Body,
    pub distractors: Vec<Body>,
    /// The object's height (for grasping and lifting).
    pub object_height: f32,
}

fn solid(rgb: [u8; 3]) -> Material {
    Material::Solid(rgb)
}

fn at(x: f32, y: f32, z: f32, yaw: f32) -> Isometry3<f32> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

fn one(name: &str, mesh: Mesh, material: Material, pose: Isometry3<f32>) -> Body {
    Body {
        name: name.into(),
        parts: vec![(mesh, Isometry3::identity(), material)],
        pose,
    }
}

/// A built-in object's parts (meshes placed in its frame, z up from its base, with their
/// materials) and height: what the scenes render. The shapes are `psi_geometry::objects`'s,
/// which model-based tracking registers to.
pub fn builtin_object(name: &str) -> Option<(Vec<(Mesh, Isometry3<f32>, Material)>, f32)> {
    let (parts, height) = psi_geometry::objects::builtin(name)?;
    let parts = parts
        .into_iter()
        .map(|p| (p.mesh, p.pose, solid(p.rgb)))
        .collect();
    Some((parts, height))
}

impl Scene {
    /// Sample the scene of episode `seed` of `task`.
    pub fn sample(task: Task, seed: u64) -> Scene {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5ce4e);
        let mut u = |a: f32, b: f32| a + (b - a) * rng.random::<f32>();
        let table = Body {
            name: "table".into(),
            parts: vec![(
                Mesh::plane(1.6, 1.4, 12),
                Isometry3::identity(),
                Material::Checker {
                    a: [176, 134, 90],
                    b: [150, 108, 70],
                    cell_m: 0.06,
                },
            )],
            pose: at(0.55, 0.0, 0.0, 0.0),
        };
        let start = (u(0.40, 0.55), u(-0.20, 0.05));
        let name = task.object();
        let yaw = if task == Task::Stir {
            u(-0.5, 0.5)
        } else {
            0.0
        };
        let (parts, height) = builtin_object(name).unwrap_or_default();
        let object = Body {
            name: name.into(),
            parts,
            pose: at(start.0, start.1, 0.0, yaw),
        };
        let goal = (u(0.40, 0.60), u(0.12, 0.30));
        // The marker starts on the table beside the board (16 cm to its edge), not on it.
        let goal = if task == Task::Draw {
            (goal.0, goal.1.max(start.1 + 0.2))
        } else {
            goal
        };
        let target = match task {
            Task::PickPlace => one(
                "goal",
                Mesh::cylinder(0.045, 0.002, 32),
                solid([230, 220, 60]),
                at(goal.0, goal.1, 0.0, 0.0),
            ),
            Task::Pour => one(
                "bowl",
                Mesh::cylinder(0.08, 0.06, 40),
                solid([235, 235, 225]),
                at(goal.0, goal.1, 0.0, 0.0),
            ),
            Task::Stir => one(
                "pot",
                Mesh::cylinder(0.12, 0.12, 48),
                solid([90, 90, 100]),
                at(goal.0, goal.1, 0.0, 0.0),
            ),
            // Lying on the table, 26 × 32 cm, 1 cm thick (its pose is its centre).
            Task::Draw => one(
                "whiteboard",
                Mesh::cuboid(Vector3::new(0.13, 0.16, 0.005)),
                solid([245, 245, 245]),
                at(goal.0, goal.1, 0.005, 0.0),
            ),
        };
        let n = 1 + (u(0.0, 4.0) as usize).min(3);
        let mut distractors = Vec::new();
        // Distractors stand clear of the object, its target and the way between them (real
        // objects do not overlap, and the human's path goes around them): up to 50 draws each.
        let (a, b) = (
            nalgebra::Vector2::new(start.0, start.1),
            nalgebra::Vector2::new(goal.0, goal.1),
        );
        let clear = |x: f32, y: f32| {
            let p = nalgebra::Vector2::new(x, y);
            let t = ((p - a).dot(&(b - a)) / (b - a).norm_squared().max(1e-9)).clamp(0.0, 1.0);
            (p - (a + (b - a) * t)).norm() > 0.16
                && (p - b).norm() > if task == Task::Draw { 0.25 } else { 0.2 }
        };
        for i in 0..n {
            let (mut x, mut y) = (u(0.25, 0.75), u(-0.45, 0.45));
            for _ in 0..50 {
                if clear(x, y) {
                    break;
                }
                (x, y) = (u(0.25, 0.75), u(-0.45, 0.45));
            }
            if !clear(x, y) {
                continue;
            }
            let c = [
                u(40.0, 220.0) as u8,
                u(40.0, 220.0) as u8,
                u(40.0, 220.0) as u8,
            ];
            let mesh = if u(0.0, 1.0) < 0.5 {
                let half = Vector3::new(u(0.02, 0.06), u(0.02, 0.06), u(0.02, 0.07));
                let z = half.z;
                (Mesh::cuboid(half), z)
            } else {
                (Mesh::cylinder(u(0.02, 0.05), u(0.04, 0.15), 28), 0.0)
            };
            distractors.push(one(
                &format!("distractor-{i}"),
                mesh.0,
                solid(c),
                at(x, y, mesh.1, u(-3.0, 3.0)),
            ));
        }
        Scene {
            task,
            table,
            object,
            target,
            distractors,
            object_height: height,
        }
    }

    /// Replace the manipulated object by the built-in `name`, keeping where it starts.
    pub fn with_builtin_object(mut self, name: &str) -> Scene {
        if let Some((parts, height)) = builtin_object(name) {
            self.object.name = name.into();
            self.object.parts = parts;
            self.object_height = height;
        }
        self
    }

    /// Replace the manipulated object by `mesh` (recentred so it stands on its base, centred
    /// on its axis), keeping where it starts.
    pub fn with_object_mesh(mut self, name: &str, mesh: Mesh) -> Scene {
        let mesh = mesh.standing();
        self.object_height = mesh.height();
        let colour = match &self.object.parts[0].2 {
            Material::Solid(c) => *c,
            Material::Checker { a, .. } => *a,
        };
        self.object.name = name.into();
        self.object.parts = vec![(mesh, Isometry3::identity(), solid(colour))];
        self
    }

    /// A pick-and-place scene of the pretraining set (the paper's HOI4D clips): the object is
    /// drawn from a family of shapes and sizes — cylinders, boxes, prisms, mugs — instead of
    /// the bottle.
    pub fn sample_pretraining(seed: u64) -> Scene {
        let scene = Scene::sample(Task::PickPlace, seed);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9e7a);
        let mut u = |a: f32, b: f32| a + (b - a) * rng.random::<f32>();
        let colour = [
            u(30.0, 230.0) as u8,
            u(30.0, 230.0) as u8,
            u(30.0, 230.0) as u8,
        ];
        let (name, parts, height) = match (u(0.0, 4.0) as usize).min(3) {
            0 => {
                let (r, h) = (u(0.02, 0.05), u(0.06, 0.25));
                (
                    "cylinder",
                    vec![(
                        Mesh::cylinder(r, h, 32),
                        Isometry3::identity(),
                        solid(colour),
                    )],
                    h,
                )
            }
            1 => {
                let half = Vector3::new(u(0.02, 0.05), u(0.02, 0.05), u(0.03, 0.11));
                (
                    "box",
                    vec![(
                        Mesh::cuboid(half),
                        Isometry3::translation(0.0, 0.0, half.z),
                        solid(colour),
                    )],
                    2.0 * half.z,
                )
            }
            2 => {
                let (r, h, n) = (u(0.025, 0.05), u(0.06, 0.2), 3 + (u(0.0, 4.0) as usize));
                (
                    "prism",
                    vec![(
                        Mesh::cylinder(r, h, n),
                        Isometry3::identity(),
                        solid(colour),
                    )],
                    h,
                )
            }
            _ => {
                let (r, h) = (u(0.03, 0.045), u(0.07, 0.12));
                let handle = (
                    Mesh::cuboid(Vector3::new(0.012, 0.006, 0.3 * h)),
                    Isometry3::translation(-(r + 0.012), 0.0, 0.5 * h),
                    solid(colour),
                );
                (
                    "mug",
                    vec![
                        (
                            Mesh::cylinder(r, h, 32),
                            Isometry3::identity(),
                            solid(colour),
                        ),
                        handle,
                    ],
                    h,
                )
            }
        };
        let object = Body {
            name: name.into(),
            parts,
            pose: scene.object.pose,
        };
        Scene {
            object,
            object_height: height,
            ..scene
        }
    }
}

/// The fixed camera's pose in the world (robot base) frame: on the robot's side, looking at
/// the workspace (image y points down).
pub fn camera_pose() -> Isometry3<f32> {
    crate::render::look_at(Point3::new(0.12, -0.38, 0.5), Point3::new(0.5, 0.05, 0.04))
}
