//! Model-based tracking (`perceive.model`), the paper's FoundationPose setting done by
//! registration: the object's mesh, sampled to a point cloud with its surface normals, is
//! registered to each frame's object points.
//!
//! The first tracked frame has no previous pose: hypotheses (the model's axes along each camera axis × 6
//! turns about it, centred at u) are each refined by coarse GICP and the best fitting one is
//! kept. Later frames start from the previous pose moved by the previous step. Every frame is
//! registered to the model itself, so nothing drifts and no pose graph is needed. The frame
//! checks (too few points, implausible steps) are the model-free tracker's.
//!
//! The observed points are the source and the model the target: every observed point has a
//! true counterpart on the model, while most model points (the far side) have none.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use psi_geometry::Mesh;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::cloud::Point;
use crate::gicp::{self, GicpCloud, GicpError, GicpSettings};
use crate::track::{self, FrameData, Track, TrackError, TrackSettings};
use psi_geometry::Pinhole;

/// An object's model: surface samples and normals in the object frame, ready to register to.
pub struct ObjectModel {
    pub cloud: GicpCloud,
    /// The centre of the model's bounding box (object frame).
    pub center: Point3<f64>,
    /// The bounding box's largest half extent, metres.
    pub radius: f64,
    /// The axis (object frame, through `center`) the model is symmetric about, if any: a
    /// bottle's or a can's. The turn about it cannot be seen, so the tracker holds it.
    pub symmetry_axis: Option<Vector3<f64>>,
}

/// Why a model cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("the mesh has no triangles with area")]
    Empty,
    #[error(transparent)]
    Gicp(#[from] GicpError),
}

impl ObjectModel {
    /// Surface samples of a model unless configured (`model_points`). With 2,000 a can's
    /// samples are ~4 mm apart and each one's plane, fitted to 20 neighbours, spans a curved
    /// 2 cm patch: pour's median centre error was 1.22 mm (model-free: 0.45); with 4,000 it is
    /// 0.31 mm, and 8,000 gains nothing more (`psi perceive eval --episodes 5 --min-points
    /// 150 --erode-radius 0`, 640×480).
    pub const DEFAULT_POINTS: usize = 4000;

    /// Sample `points` points over the mesh's surface, area-weighted (deterministic).
    pub fn from_mesh(mesh: &Mesh, points: usize) -> Result<ObjectModel, ModelError> {
        Self::from_parts(&[(mesh.clone(), Isometry3::identity())], points)
    }

    /// A model of several meshes placed in the object frame (a ladle's handle and bowl).
    pub fn from_parts(
        parts: &[(Mesh, Isometry3<f32>)],
        points: usize,
    ) -> Result<ObjectModel, ModelError> {
        let mut tris: Vec<([Point3<f32>; 3], f32)> = Vec::new();
        for (mesh, pose) in parts {
            for t in &mesh.triangles {
                let [a, b, c] = t.map(|i| pose * mesh.vertices[i as usize]);
                let area = (b - a).cross(&(c - a)).norm() * 0.5;
                if area > 0.0 {
                    tris.push(([a, b, c], area));
                }
            }
        }
        let total: f32 = tris.iter().map(|t| t.1).sum();
        if tris.is_empty() || !(total > 0.0) {
            return Err(ModelError::Empty);
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0x6d6f_6465);
        let mut cumulative = Vec::with_capacity(tris.len());
        let mut acc = 0.0;
        for t in &tris {
            acc += t.1 / total;
            cumulative.push(acc);
        }
        let sample = |rng: &mut Xoshiro256PlusPlus, points: usize| {
            let (mut pts, mut normals) = (Vec::with_capacity(points), Vec::with_capacity(points));
            for _ in 0..points {
                let x: f32 = rng.random();
                let k = cumulative.partition_point(|&c| c < x).min(tris.len() - 1);
                let [a, b, c] = tris[k].0;
                let (mut r1, mut r2): (f32, f32) = (rng.random(), rng.random());
                if r1 + r2 > 1.0 {
                    (r1, r2) = (1.0 - r1, 1.0 - r2);
                }
                let p = a + (b - a) * r1 + (c - a) * r2;
                let n = (b - a).cross(&(c - a)).normalize();
                pts.push([p.x, p.y, p.z]);
                normals.push([n.x, n.y, n.z]);
            }
            (pts, normals)
        };
        let (pts, normals) = sample(&mut rng, points);
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in &pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let center = Point3::new(
            0.5 * (lo[0] + hi[0]) as f64,
            0.5 * (lo[1] + hi[1]) as f64,
            0.5 * (lo[2] + hi[2]) as f64,
        );
        let radius = (0..3)
            .map(|k| 0.5 * (hi[k] - lo[k]) as f64)
            .fold(0.0, f64::max);
        let cloud = GicpCloud::with_normals(pts, &normals, &GicpSettings::default())?;
        let (fresh, _) = sample(&mut rng, points);
        let symmetry_axis = symmetry_axis(&cloud, &fresh, &center);
        Ok(ObjectModel {
            cloud,
            center,
            radius,
            symmetry_axis,
        })
    }
}

/// The axis of rotational symmetry of a sampled surface, if one of its principal axes is:
/// the samples turned by 1/7, 2/7 and 3/7 of a turn about it lie as close to the surface as
/// an independent sample of the same surface does (`fresh`).
fn symmetry_axis(cloud: &GicpCloud, fresh: &[Point], center: &Point3<f64>) -> Option<Vector3<f64>> {
    let mean_nn = |pts: &mut dyn Iterator<Item = Point3<f64>>| {
        let (mut sum, mut n) = (0.0, 0usize);
        for p in pts {
            sum += (cloud.nearest(&[p.x as f32, p.y as f32, p.z as f32]).1 as f64).sqrt();
            n += 1;
        }
        sum / n.max(1) as f64
    };
    let as_point = |p: &Point| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let reference = mean_nn(&mut fresh.iter().map(as_point));
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for p in &cloud.points {
        let d = as_point(p) - center;
        cov += d * d.transpose();
    }
    let e = cov.symmetric_eigen();
    (0..3)
        .map(|i| e.eigenvectors.column(i).into_owned())
        .find(|axis| {
            (1..4).all(|k| {
                let turn = Isometry3::rotation_wrt_point(
                    UnitQuaternion::from_scaled_axis(
                        axis * (k as f64 * std::f64::consts::TAU / 7.0),
                    ),
                    *center,
                );
                mean_nn(&mut fresh.iter().map(|p| turn * as_point(p))) < 1.15 * reference
            })
        })
}

/// `pose` with the turn about the model's symmetry axis it made since `from` taken out: the
/// model turned only as far as the visible surface says.
pub fn hold_spin(
    pose: &Isometry3<f64>,
    from: &Isometry3<f64>,
    model: &ObjectModel,
) -> Isometry3<f64> {
    let Some(axis) = model.symmetry_axis else {
        return *pose;
    };
    let a = from.rotation * axis;
    let q = pose.rotation * from.rotation.inverse();
    // Swing–twist: the twist is q's rotation about `a`.
    let v = q.quaternion().imag();
    let proj = a * v.dot(&a);
    let twist =
        UnitQuaternion::new_normalize(nalgebra::Quaternion::from_parts(q.quaternion().w, proj));
    let rotation = q * twist.inverse() * from.rotation;
    let c = pose * model.center;
    Isometry3::from_parts((c.coords - rotation * model.center.coords).into(), rotation)
}

/// The model's pose in the camera frame at frame 0, from the object's points and u: the best
/// of the orientation hypotheses after coarse-to-fine registration.
pub fn initial_pose(
    observed: &GicpCloud,
    model: &ObjectModel,
    u: &Point3<f64>,
    s: &TrackSettings,
) -> Option<(Isometry3<f64>, gicp::Registration)> {
    let axes = [
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ];
    let quick = GicpSettings {
        max_iterations: 8,
        ..s.gicp.clone()
    };
    let mut best: Option<(Isometry3<f64>, gicp::Registration)> = None;
    for axis in axes {
        // The model's z axis along `axis`, turned about it in 60° steps.
        let align = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        for k in 0..6 {
            let rot =
                UnitQuaternion::from_scaled_axis(axis * (k as f64 * std::f64::consts::FRAC_PI_3))
                    * align;
            // Model → camera with the model's centre at u (pushed back half a radius: u is the
            // centre of the visible side).
            let back = u.coords.normalize() * (0.5 * model.radius);
            let m2c =
                Isometry3::from_parts((u.coords + back - rot * model.center.coords).into(), rot);
            let Ok(r) = gicp::register_coarse_to_fine(
                observed,
                &model.cloud,
                &m2c.inverse(),
                &s.distances_m,
                &quick,
            ) else {
                continue;
            };
            let better = best
                .as_ref()
                .is_none_or(|(_, b)| (r.fitness, -r.inlier_rmse) > (b.fitness, -b.inlier_rmse));
            if better {
                best = Some((r.transform.inverse(), r));
            }
        }
    }
    let (m2c, _) = best?;
    let r = gicp::register_coarse_to_fine(
        observed,
        &model.cloud,
        &m2c.inverse(),
        &s.distances_m,
        &s.gicp,
    )
    .ok()?;
    Some((r.transform.inverse(), r))
}

/// Track the object through `frames` with its model: the model-free tracker's chain of
/// frame-to-frame registrations, held to the model by registration edges from every
/// `model_edge_stride`-th tracked frame (default: every one) to the model (robust, pruned when they disagree with the
/// chain, as a slide along a cylinder whose ends are hidden would).
pub fn track(
    frames: &[FrameData],
    camera: &Pinhole,
    model: &ObjectModel,
    s: &TrackSettings,
) -> Result<Track, TrackError> {
    track::track_with(frames, camera, s, Some(model))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::iso as to_iso;
    use psi_capture::scene::Task;
    use psi_capture::{EpisodeOptions, RgbdFrame, SyntheticEpisode};

    /// A synthetic episode rendered in memory (capture is a dev-dependency: the fixtures).
    fn render_episode(
        task: Task,
        seed: u64,
        options: &EpisodeOptions,
    ) -> (SyntheticEpisode, Vec<RgbdFrame>) {
        let mut ep = SyntheticEpisode::new(task, seed, options);
        let frames = ep.render_all();
        (ep, frames)
    }

    #[test]
    fn cylinders_are_found_symmetric_and_boxes_are_not() {
        let bottle = ObjectModel::from_mesh(&Mesh::cylinder(0.033, 0.22, 40), 2000).unwrap();
        let axis = bottle.symmetry_axis.expect("a cylinder is symmetric");
        assert!(axis.z.abs() > 0.99, "{axis}");
        let block =
            ObjectModel::from_mesh(&Mesh::cuboid(Vector3::new(0.03, 0.05, 0.08)), 2000).unwrap();
        assert_eq!(block.symmetry_axis, None);
    }

    #[test]
    fn holding_the_spin_keeps_the_centre_and_drops_only_the_turn_about_the_axis() {
        let bottle = ObjectModel::from_mesh(&Mesh::cylinder(0.033, 0.22, 40), 2000).unwrap();
        let from = Isometry3::new(Vector3::new(0.1, -0.05, 0.7), Vector3::new(0.4, 0.1, -0.2));
        let axis = from.rotation * bottle.symmetry_axis.unwrap();
        let c0 = from * bottle.center;
        let spin = Isometry3::rotation_wrt_point(UnitQuaternion::from_scaled_axis(axis * 0.6), c0);
        let tilt = Isometry3::rotation_wrt_point(
            UnitQuaternion::from_scaled_axis(axis.cross(&Vector3::x()).normalize() * 0.05),
            c0,
        );
        let pose = Isometry3::translation(0.01, 0.0, 0.0) * tilt * spin * from;
        let held = hold_spin(&pose, &from, &bottle);
        let want = Isometry3::translation(0.01, 0.0, 0.0) * tilt * from;
        assert!((held * bottle.center - want * bottle.center).norm() < 1e-9);
        assert!(
            (held.rotation.inverse() * want.rotation).angle() < 1e-6,
            "{held} vs {want}"
        );
    }

    #[test]
    fn the_first_pose_puts_the_model_where_the_object_is() {
        let options = EpisodeOptions {
            width: 640,
            height: 480,
            hard_rate: 0.0,
            ..Default::default()
        };
        let (ep, frames) = render_episode(Task::PickPlace, 3, &options);
        let k = ep.intrinsics();
        let cam = Pinhole {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        };
        let s = TrackSettings::default();
        let parts: Vec<_> = ep
            .scene
            .object
            .parts
            .iter()
            .map(|(m, p, _)| (m.clone(), *p))
            .collect();
        let model = ObjectModel::from_parts(&parts, 2000).unwrap();
        let f0 = &frames[0];
        let mask = f0.mask.as_ref().unwrap();
        let pts = track::preprocess(&f0.depth_mm, mask, &cam, &s);
        let observed = GicpCloud::new(pts, &s.gicp).unwrap();
        let u = crate::cloud::object_center(&f0.depth_mm, mask, &cam).unwrap();
        let (m2c, r) = initial_pose(
            &observed,
            &model,
            &Point3::new(u.x as f64, u.y as f64, u.z as f64),
            &s,
        )
        .unwrap();
        let truth = to_iso(ep.ground_truth(0).object_to_camera[0].as_ref().unwrap());
        let err = (m2c * model.center - truth * model.center).norm();
        // The bottle is a plain cylinder: up and down look alike.
        let axis = (m2c.rotation * Vector3::z()).angle(&(truth.rotation * Vector3::z()));
        let axis = axis.min(std::f64::consts::PI - axis);
        assert!(
            err < 0.004 && axis < 0.05,
            "centre off by {err} m, axis by {axis} rad ({r:?})"
        );
    }
}
