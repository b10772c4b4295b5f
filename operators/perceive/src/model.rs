//! Model-based tracking (`perceive.model`), the paper's FoundationPose setting done by
//! registration: the object's mesh, sampled to a point cloud with its surface normals, is
//! registered to each frame's object points.
//!
//! Frame 0 has no previous pose: hypotheses (the model's axes along each camera axis × 6
//! turns about it, centred at u) are each refined by coarse GICP and the best fitting one is
//! kept. Later frames start from the previous pose moved by the previous step. Every frame is
//! registered to the model itself, so nothing drifts and no pose graph is needed. The frame
//! checks (too few points, implausible steps) are the model-free tracker's.
//!
//! The observed points are the source and the model the target: every observed point has a
//! true counterpart on the model, while most model points (the far side) have none.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use psi_capture::Mesh;
use psi_msgs::FrameStatus;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::cloud::{self, Camera, Point};
use crate::gicp::{self, GicpCloud, GicpError, GicpSettings};
use crate::track::{self, FrameData, FrameResult, Track, TrackError, TrackSettings, TrackTimings};

/// An object's model: surface samples and normals in the object frame, ready to register to.
pub struct ObjectModel {
    pub cloud: GicpCloud,
    /// The centre of the model's bounding box (object frame).
    pub center: Point3<f64>,
    /// The bounding box's largest half extent, metres.
    pub radius: f64,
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
    /// Sample `points` points over the mesh's surface, area-weighted (deterministic).
    pub fn from_mesh(mesh: &Mesh, points: usize) -> Result<ObjectModel, ModelError> {
        Self::from_parts(&[(mesh.clone(), Isometry3::identity())], points)
    }

    /// A model of several meshes placed in the object frame (a ladle's handle and bowl).
    pub fn from_parts(parts: &[(Mesh, Isometry3<f32>)], points: usize) -> Result<ObjectModel, ModelError> {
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
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in &pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let center = Point3::new(0.5 * (lo[0] + hi[0]) as f64, 0.5 * (lo[1] + hi[1]) as f64, 0.5 * (lo[2] + hi[2]) as f64);
        let radius = (0..3).map(|k| 0.5 * (hi[k] - lo[k]) as f64).fold(0.0, f64::max);
        let cloud = GicpCloud::with_normals(pts, &normals, &GicpSettings::default())?;
        Ok(ObjectModel { cloud, center, radius })
    }
}

/// The model's pose in the camera frame at frame 0, from the object's points and u: the best
/// of the orientation hypotheses after coarse-to-fine registration.
pub fn initial_pose(observed: &GicpCloud, model: &ObjectModel, u: &Point3<f64>, s: &TrackSettings) -> Option<(Isometry3<f64>, gicp::Registration)> {
    let axes = [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y(), Vector3::z(), -Vector3::z()];
    let quick = GicpSettings { max_iterations: 8, ..s.gicp.clone() };
    let mut best: Option<(Isometry3<f64>, gicp::Registration)> = None;
    for axis in axes {
        // The model's z axis along `axis`, turned about it in 60° steps.
        let align = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        for k in 0..6 {
            let rot = UnitQuaternion::from_scaled_axis(axis * (k as f64 * std::f64::consts::FRAC_PI_3)) * align;
            // Model → camera with the model's centre at u (pushed back half a radius: u is the
            // centre of the visible side).
            let back = u.coords.normalize() * (0.5 * model.radius);
            let m2c = Isometry3::from_parts((u.coords + back - rot * model.center.coords).into(), rot);
            let Ok(r) = gicp::register_coarse_to_fine(observed, &model.cloud, &m2c.inverse(), &s.distances_m, &quick) else { continue };
            let better = best.as_ref().is_none_or(|(_, b)| (r.fitness, -r.inlier_rmse) > (b.fitness, -b.inlier_rmse));
            if better {
                best = Some((r.transform.inverse(), r));
            }
        }
    }
    let (m2c, _) = best?;
    let r = gicp::register_coarse_to_fine(observed, &model.cloud, &m2c.inverse(), &s.distances_m, &s.gicp).ok()?;
    Some((r.transform.inverse(), r))
}

/// Track the object through `frames` with its model.
pub fn track(frames: &[FrameData], camera: &Camera, model: &ObjectModel, s: &TrackSettings) -> Result<Track, TrackError> {
    let first = frames.first().ok_or(TrackError::NoFrames)?;
    let mask0 = first.mask.ok_or(TrackError::NoFirstMask)?;
    let u = cloud::object_center(first.depth_mm, mask0, camera).ok_or(TrackError::NoCenter)?;
    let center = Point3::new(u.x as f64, u.y as f64, u.z as f64);
    let mut timings = TrackTimings::default();
    // Model → camera per frame; motions relative to the first tracked pose.
    let mut poses: Vec<Option<Isometry3<f64>>> = vec![None; frames.len()];
    let mut results = Vec::with_capacity(frames.len());
    let mut last: Option<(usize, Isometry3<f64>)> = None;
    let mut last_step = Isometry3::identity();
    let mut mask_prev = mask0.to_vec();
    for (f, fr) in frames.iter().enumerate() {
        let t0 = Instant::now();
        let mask_f = match fr.mask {
            Some(m) => m.to_vec(),
            None => {
                let step = if f > 0 { last_step } else { Isometry3::identity() };
                crate::mask::propagate(&mask_prev, frames[f.saturating_sub(1)].depth_mm, fr.depth_mm, &step, camera)
            }
        };
        let pts: Vec<Point> = track::preprocess(fr.depth_mm, &mask_f, camera, s);
        timings.preprocess_s += t0.elapsed().as_secs_f64();
        mask_prev = mask_f;
        let n_pts = pts.len();
        let skip = FrameResult { status: FrameStatus::Skipped, fitness: 0.0, inlier_rmse_m: 0.0, points: n_pts };
        if n_pts < s.min_points.max(gicp::MIN_POINTS) {
            results.push(skip);
            continue;
        }
        let t1 = Instant::now();
        let Ok(observed) = GicpCloud::new(pts, &s.gicp) else {
            results.push(skip);
            continue;
        };
        let result = match last {
            None => match initial_pose(&observed, model, &center, s) {
                Some((m2c, r)) => {
                    poses[f] = Some(m2c);
                    last = Some((f, m2c));
                    FrameResult { status: FrameStatus::Tracked, fitness: r.fitness, inlier_rmse_m: r.inlier_rmse, points: n_pts }
                }
                None => skip,
            },
            Some((lf, prev)) => {
                let gap = f - lf;
                let mut step_pred = Isometry3::identity();
                for _ in 0..gap {
                    step_pred = last_step * step_pred;
                }
                let guess = if s.constant_velocity { step_pred * prev } else { prev };
                let reg = gicp::register_coarse_to_fine(&observed, &model.cloud, &guess.inverse(), &s.distances_m, &s.gicp);
                let c_last = prev * model.center;
                let (pose, status, fit, rmse) = match reg {
                    Ok(r) => {
                        let m2c = r.transform.inverse();
                        let step = m2c * prev.inverse();
                        if track::plausible_step(&step, &c_last, gap, s) {
                            if gap == 1 {
                                last_step = step;
                            }
                            (m2c, FrameStatus::Tracked, r.fitness, r.inlier_rmse)
                        } else {
                            (step_pred * prev, FrameStatus::RejectedJump, r.fitness, r.inlier_rmse)
                        }
                    }
                    Err(_) => (step_pred * prev, FrameStatus::RejectedJump, 0.0, 0.0),
                };
                poses[f] = Some(pose);
                last = Some((f, pose));
                FrameResult { status, fitness: fit, inlier_rmse_m: rmse, points: n_pts }
            }
        };
        timings.register_s += t1.elapsed().as_secs_f64();
        results.push(result);
    }
    // Motions since frame 0 (or the first tracked frame); untracked frames hold the last.
    let reference = poses.iter().flatten().next().copied().unwrap_or_else(Isometry3::identity);
    let reference_inv = reference.inverse();
    let mut held = Isometry3::identity();
    let motions = poses
        .iter()
        .map(|p| {
            if let Some(p) = p {
                held = p * reference_inv;
            }
            held
        })
        .collect();
    Ok(Track { center, motions, frames: results, loop_edges: 0, pruned_edges: 0, timings })
}
