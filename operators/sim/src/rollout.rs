//! A pair's motion as Foxglove messages, so a user can watch why it failed: per instant, the
//! transforms from the robot base to every link and to the object (`FrameTransforms`), and
//! once, the primitives attached to those frames (`SceneUpdate`: link cylinders, boxes and
//! spheres; the object; the table). Open the recording in Foxglove's 3D panel.

use nalgebra::{Isometry3, UnitQuaternion};
use psi_msgs::sensor::{FrameTransforms, SceneUpdate, schemas, timestamp};
use psi_robot::{Robot, Shape};

use crate::pair::Rollout;

fn fx_pose(p: &Isometry3<f64>) -> schemas::Pose {
    let q = p.rotation.into_inner();
    schemas::Pose {
        position: Some(schemas::Vector3 {
            x: p.translation.x,
            y: p.translation.y,
            z: p.translation.z,
        }),
        orientation: Some(schemas::Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> Option<schemas::Color> {
    Some(schemas::Color { r, g, b, a })
}

/// The frame id of `link` in the rollout of anchor `anchor`.
pub fn frame(anchor: usize, link: &str) -> String {
    format!("anchor-{anchor}/{link}")
}

/// The scene of one rollout: every link's primitives in its frame (green for a successful
/// pair, red for a failed one), the object (a cylinder of `radius` × `height`) and the table.
pub fn scene(
    robot: &Robot,
    anchor: usize,
    success: bool,
    radius: f64,
    height: f64,
    stamp_ns: u64,
) -> SceneUpdate {
    let tint = if success {
        colour(0.35, 0.75, 0.4, 0.9)
    } else {
        colour(0.85, 0.3, 0.25, 0.9)
    };
    let mut entities = Vec::new();
    for link in &robot.links {
        let mut e = schemas::SceneEntity {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: frame(anchor, &link.name),
            id: frame(anchor, &link.name),
            frame_locked: true,
            ..Default::default()
        };
        for (pose, shape) in &link.shapes {
            match shape {
                &Shape::Cuboid(h) => e.cubes.push(schemas::CubePrimitive {
                    pose: Some(fx_pose(pose)),
                    size: Some(schemas::Vector3 {
                        x: 2.0 * h.x,
                        y: 2.0 * h.y,
                        z: 2.0 * h.z,
                    }),
                    color: tint,
                }),
                &Shape::Cylinder {
                    radius,
                    half_length,
                }
                | &Shape::Capsule {
                    radius,
                    half_length,
                } => e.cylinders.push(schemas::CylinderPrimitive {
                    pose: Some(fx_pose(pose)),
                    size: Some(schemas::Vector3 {
                        x: 2.0 * radius,
                        y: 2.0 * radius,
                        z: 2.0 * half_length,
                    }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: tint,
                }),
                &Shape::Sphere(r) => e.spheres.push(schemas::SpherePrimitive {
                    pose: Some(fx_pose(pose)),
                    size: Some(schemas::Vector3 {
                        x: 2.0 * r,
                        y: 2.0 * r,
                        z: 2.0 * r,
                    }),
                    color: tint,
                }),
                Shape::ConvexHull(points) => {
                    // Its hull's triangles, as parry builds them.
                    let p: Vec<parry3d::math::Vector> = points
                        .iter()
                        .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
                        .collect();
                    let (vertices, triangles) = parry3d::transformation::convex_hull(&p);
                    e.triangles.push(schemas::TriangleListPrimitive {
                        pose: Some(fx_pose(pose)),
                        points: vertices
                            .iter()
                            .map(|v| schemas::Point3 {
                                x: v.x as f64,
                                y: v.y as f64,
                                z: v.z as f64,
                            })
                            .collect(),
                        color: tint,
                        colors: Vec::new(),
                        indices: triangles.iter().flatten().copied().collect(),
                    });
                }
            }
        }
        entities.push(e);
    }
    let mut object = schemas::SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame(anchor, "object"),
        id: frame(anchor, "object"),
        frame_locked: true,
        ..Default::default()
    };
    object.cylinders.push(schemas::CylinderPrimitive {
        pose: Some(fx_pose(&Isometry3::identity())),
        size: Some(schemas::Vector3 {
            x: 2.0 * radius,
            y: 2.0 * radius,
            z: height,
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: colour(0.2, 0.45, 0.85, 1.0),
    });
    entities.push(object);
    let mut table = schemas::SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: "base".into(),
        id: "table".into(),
        frame_locked: true,
        ..Default::default()
    };
    table.cubes.push(schemas::CubePrimitive {
        pose: Some(fx_pose(&Isometry3::translation(0.5, 0.0, -0.01))),
        size: Some(schemas::Vector3 {
            x: 1.6,
            y: 1.4,
            z: 0.02,
        }),
        color: colour(0.69, 0.52, 0.35, 1.0),
    });
    entities.push(table);
    SceneUpdate::from(schemas::SceneUpdate {
        deletions: Vec::new(),
        entities,
    })
}

/// The transforms at instant `i` of the rollout, stamped `stamp_ns`.
pub fn transforms(
    robot: &Robot,
    anchor: usize,
    rollout: &Rollout,
    i: usize,
    stamp_ns: u64,
) -> FrameTransforms {
    let k = robot.forward(&rollout.joints[i]);
    let poses = robot.link_poses(&k);
    let tf = |child: String, p: &Isometry3<f64>| {
        let q: UnitQuaternion<f64> = p.rotation;
        schemas::FrameTransform {
            timestamp: Some(timestamp(stamp_ns)),
            parent_frame_id: "base".into(),
            child_frame_id: child,
            translation: Some(schemas::Vector3 {
                x: p.translation.x,
                y: p.translation.y,
                z: p.translation.z,
            }),
            rotation: Some(schemas::Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            }),
        }
    };
    let mut transforms: Vec<schemas::FrameTransform> = robot
        .links
        .iter()
        .zip(&poses)
        .map(|(l, p)| tf(frame(anchor, &l.name), p))
        .collect();
    transforms.push(tf(frame(anchor, "object"), &rollout.object[i]));
    FrameTransforms::from(schemas::FrameTransforms { transforms })
}
