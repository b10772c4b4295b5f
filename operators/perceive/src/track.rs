//! Model-free tracking (`perceive.icp`, paper §3.2 and appendix "ICP implementation").
//!
//! Frame by frame: erode the mask 5×5, unproject, remove statistical outliers, skip the
//! frame if fewer than 500 points remain; register the previous tracked frame's cloud to this
//! one with GICP (8 cm, then 2 cm); a step that moves the centre more than 2 cm or turns more
//! than 0.2 rad is an error and the previous step is repeated instead. Then a pose graph
//! over the tracked frames, with registration edges between frames 32 and 64 apart, removes
//! the drift the chain of steps accumulates.
//!
//! The result is the object's motion since frame 0 (camera frame) per frame: the pose of a
//! frame that sits at u with the camera's orientation at frame 0.

use std::time::Instant;

use nalgebra::{Isometry3, Matrix6, Point3};
use psi_msgs::FrameStatus;

use crate::cloud::{self, Point};
use crate::gicp::{self, GicpCloud, GicpError, GicpSettings};
use crate::mask;
use crate::model::ObjectModel;
use crate::outlier;
use crate::posegraph::{
    Edge, PoseGraph, PoseGraphSettings, PoseGraphSolver, SparseLevenbergMarquardt,
};
use psi_geometry::Pinhole;

/// The tracker's parameters; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackSettings {
    /// Mask erosion for tracking, pixels (2 = 5×5).
    pub erode_radius: u8,
    pub outlier_neighbours: usize,
    pub outlier_std_ratio: f64,
    /// Frames with fewer object points are skipped.
    pub min_points: usize,
    /// Frames with more object points are thinned to this many, evenly over the mask
    /// ([`cloud::subsample`]; 0: all kept, the paper's).
    pub max_points: usize,
    /// GICP's correspondence distances, coarse to fine, metres.
    pub distances_m: Vec<f64>,
    /// A step moving the centre further (per frame elapsed) is rejected.
    pub max_step_translation_m: f64,
    /// A step turning further (per frame elapsed) is rejected.
    pub max_step_rotation_rad: f64,
    /// Start each registration from the previous step (constant velocity) rather than from
    /// no motion.
    pub constant_velocity: bool,
    /// Registration edges between tracked frames this many frames apart (empty: no pose graph).
    pub loop_offsets: Vec<usize>,
    /// A registration edge starts at every `loop_stride`-th tracked frame.
    pub loop_stride: usize,
    /// A registration edge needs at least this inlier share.
    pub loop_min_fitness: f64,
    /// Model-based tracking: a model edge from every n-th tracked frame (1: every frame; the
    /// centre error halves against every 8th, frame-to-frame jitter grows from 0.6 to 1.7 mm).
    pub model_edge_stride: usize,
    pub gicp: GicpSettings,
    pub pose_graph: PoseGraphSettings,
}

impl Default for TrackSettings {
    fn default() -> TrackSettings {
        TrackSettings {
            erode_radius: 2,
            outlier_neighbours: 30,
            outlier_std_ratio: 2.0,
            min_points: 500,
            max_points: 0,
            distances_m: vec![0.08, 0.02],
            max_step_translation_m: 0.02,
            max_step_rotation_rad: 0.2,
            constant_velocity: true,
            loop_offsets: vec![32, 64],
            loop_stride: 8,
            loop_min_fitness: 0.3,
            model_edge_stride: 1,
            gicp: GicpSettings::default(),
            pose_graph: PoseGraphSettings::default(),
        }
    }
}

/// One frame's depth and, where the source has one, its object mask.
#[derive(Clone, Copy, Debug)]
pub struct FrameData<'a> {
    pub depth_mm: &'a [u16],
    pub mask: Option<&'a [u8]>,
}

/// Why an episode could not be tracked.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TrackError {
    #[error("the episode has no frames")]
    NoFrames,
    #[error("frame 0 has no object mask: give one (or a prompt pixel) to start tracking")]
    NoFirstMask,
    #[error("frame 0's mask covers no pixel with depth: the object centre is unknown")]
    NoCenter,
    #[error("frame {frame}: {width}×{height} expected, found {found} depth pixels")]
    FrameSize {
        frame: usize,
        width: u32,
        height: u32,
        found: usize,
    },
}

/// One frame's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameResult {
    pub status: FrameStatus,
    pub fitness: f64,
    pub inlier_rmse_m: f64,
    pub points: usize,
}

/// Where the time went, seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackTimings {
    pub preprocess_s: f64,
    pub register_s: f64,
    pub loop_edges_s: f64,
    pub pose_graph_s: f64,
}

/// A tracked episode.
#[derive(Clone, Debug)]
pub struct Track {
    /// u, camera frame, metres.
    pub center: Point3<f64>,
    /// The object's motion since frame 0, per frame (camera frame).
    pub motions: Vec<Isometry3<f64>>,
    pub frames: Vec<FrameResult>,
    pub loop_edges: usize,
    pub pruned_edges: usize,
    pub timings: TrackTimings,
}

/// A frame's object points for tracking: eroded mask, unprojected, thinned to `max_points`.
fn frame_points(depth_mm: &[u16], mask: &[u8], camera: &Pinhole, s: &TrackSettings) -> Vec<Point> {
    cloud::subsample(
        cloud::object_points(depth_mm, mask, camera, s.erode_radius),
        s.max_points,
    )
}

/// A frame's cloud for tracking: eroded mask, unprojected, thinned, outliers removed.
pub fn preprocess(
    depth_mm: &[u16],
    mask: &[u8],
    camera: &Pinhole,
    s: &TrackSettings,
) -> Vec<Point> {
    let pts = frame_points(depth_mm, mask, camera, s);
    outlier::remove_statistical_outliers(&pts, s.outlier_neighbours, s.outlier_std_ratio)
}

fn rotation_angle(t: &Isometry3<f64>) -> f64 {
    t.rotation.angle()
}

/// Whether a step (over `gap` frames) is plausible for a hand: the centre moves at most
/// `max_step_translation_m` and the object turns at most `max_step_rotation_rad` per frame.
pub fn plausible_step(
    step: &Isometry3<f64>,
    center: &Point3<f64>,
    gap: usize,
    s: &TrackSettings,
) -> bool {
    let moved = (step * center - center).norm();
    moved <= s.max_step_translation_m * gap as f64
        && rotation_angle(step) <= s.max_step_rotation_rad * gap as f64
}

fn repeat(step: &Isometry3<f64>, times: usize) -> Isometry3<f64> {
    (0..times).fold(Isometry3::identity(), |acc, _| step * acc)
}

/// Track the object through `frames` (model-free).
pub fn track(
    frames: &[FrameData],
    camera: &Pinhole,
    s: &TrackSettings,
) -> Result<Track, TrackError> {
    track_with(frames, camera, s, None)
}

/// Track the object through `frames`; with a model, the pose graph's extra edges are
/// registrations of frames to the model (see [`crate::model`]) instead of to frames 32 and
/// 64 frames later.
pub fn track_with(
    frames: &[FrameData],
    camera: &Pinhole,
    s: &TrackSettings,
    model: Option<&ObjectModel>,
) -> Result<Track, TrackError> {
    let first = frames.first().ok_or(TrackError::NoFrames)?;
    let n_px = (u64::from(camera.width) * u64::from(camera.height)) as usize;
    for (f, fr) in frames.iter().enumerate() {
        if fr.depth_mm.len() != n_px || fr.mask.is_some_and(|m| m.len() != n_px) {
            return Err(TrackError::FrameSize {
                frame: f,
                width: camera.width,
                height: camera.height,
                found: fr.depth_mm.len(),
            });
        }
    }
    let mask0 = first.mask.ok_or(TrackError::NoFirstMask)?;
    let u = cloud::object_center(first.depth_mm, mask0, camera).ok_or(TrackError::NoCenter)?;
    let center = Point3::new(u.x as f64, u.y as f64, u.z as f64);
    let mut timings = TrackTimings::default();

    let mut motions = vec![Isometry3::identity(); frames.len()];
    let mut results = Vec::with_capacity(frames.len());
    // Tracked frames: (frame, cloud); odometry edges between consecutive ones.
    let mut tracked: Vec<(usize, GicpCloud)> = Vec::new();
    let mut odometry: Vec<(Isometry3<f64>, Matrix6<f64>)> = Vec::new();
    let mut last_step = Isometry3::identity();
    let mut mask_prev: Vec<u8> = mask0.to_vec();
    // The table plane bounds propagated masks (only needed when some frame lacks a mask).
    let table = if frames.iter().any(|f| f.mask.is_none()) {
        mask::table_plane(first.depth_mm, camera, 0.01, 7).ok()
    } else {
        None
    };
    for (f, fr) in frames.iter().enumerate() {
        let t0 = Instant::now();
        // The mask: the source's, or the previous one carried along by the predicted motion.
        let predicted = match tracked.last() {
            Some((lf, _)) => repeat(&last_step, f - lf) * motions[*lf],
            None => Isometry3::identity(),
        };
        let mask_f: Vec<u8> = match fr.mask {
            Some(m) => m.to_vec(),
            None => {
                let prev_motion = if f > 0 {
                    motions[f - 1]
                } else {
                    Isometry3::identity()
                };
                let step = predicted * prev_motion.inverse();
                mask::propagate(
                    &mask_prev,
                    frames[f.saturating_sub(1)].depth_mm,
                    fr.depth_mm,
                    &step,
                    camera,
                    table.as_ref(),
                )
            }
        };
        // Erode, unproject, remove outliers and prepare for GICP (one neighbour pass).
        let raw = frame_points(fr.depth_mm, &mask_f, camera, s);
        let prepared = GicpCloud::new_filtered(
            &raw,
            s.outlier_neighbours,
            s.outlier_std_ratio,
            s.min_points,
            &s.gicp,
        );
        timings.preprocess_s += t0.elapsed().as_secs_f64();
        mask_prev = mask_f;
        let cloud_f = match prepared {
            Ok(c) => c,
            Err(e) => {
                let points = if let GicpError::TooFewPoints(n) = e {
                    n
                } else {
                    0
                };
                motions[f] = if f > 0 {
                    motions[f - 1]
                } else {
                    Isometry3::identity()
                };
                results.push(FrameResult {
                    status: FrameStatus::Skipped,
                    fitness: 0.0,
                    inlier_rmse_m: 0.0,
                    points,
                });
                continue;
            }
        };
        let n_pts = cloud_f.len();
        let t1 = Instant::now();
        let result = match tracked.last() {
            None => FrameResult {
                status: FrameStatus::Tracked,
                fitness: 1.0,
                inlier_rmse_m: 0.0,
                points: n_pts,
            },
            Some((lf, prev)) => {
                let gap = f - lf;
                let init = if s.constant_velocity {
                    repeat(&last_step, gap)
                } else {
                    Isometry3::identity()
                };
                let c_last = motions[*lf] * center;
                let reg =
                    gicp::register_coarse_to_fine(prev, &cloud_f, &init, &s.distances_m, &s.gicp);
                match &reg {
                    Ok(r) => {
                        tracing::trace!(target: "psi::perceive", "frame {f}: {n_pts} points, turned {:.3} rad, moved {:.4} m, fitness {:.2}, {} iterations", r.transform.rotation.angle(), (r.transform * c_last - c_last).norm(), r.fitness, r.iterations)
                    }
                    Err(e) => tracing::trace!(target: "psi::perceive", "frame {f}: {e}"),
                }
                let (step, info, status, fit, rmse) = match reg {
                    Ok(r) if plausible_step(&r.transform, &c_last, gap, s) => (
                        r.transform,
                        r.information,
                        FrameStatus::Tracked,
                        r.fitness,
                        r.inlier_rmse,
                    ),
                    Ok(r) => (
                        repeat(&last_step, gap),
                        Matrix6::identity(),
                        FrameStatus::RejectedJump,
                        r.fitness,
                        r.inlier_rmse,
                    ),
                    Err(
                        GicpError::NoCorrespondences(_)
                        | GicpError::Degenerate(_)
                        | GicpError::TooFewPoints(_),
                    ) => (
                        repeat(&last_step, gap),
                        Matrix6::identity(),
                        FrameStatus::RejectedJump,
                        0.0,
                        0.0,
                    ),
                };
                motions[f] = step * motions[*lf];
                odometry.push((step, info));
                if status == FrameStatus::Tracked {
                    // The per-frame velocity for the next prediction.
                    last_step = if gap == 1 {
                        step
                    } else {
                        Isometry3::from_parts(
                            (step.translation.vector / gap as f64).into(),
                            nalgebra::UnitQuaternion::identity()
                                .slerp(&step.rotation, 1.0 / gap as f64),
                        )
                    };
                }
                FrameResult {
                    status,
                    fitness: fit,
                    inlier_rmse_m: rmse,
                    points: n_pts,
                }
            }
        };
        timings.register_s += t1.elapsed().as_secs_f64();
        results.push(result);
        tracked.push((f, cloud_f));
    }

    // The pose graph over tracked frames.
    let (mut loop_edges, mut pruned_edges) = (0, 0);
    if !s.loop_offsets.is_empty() && tracked.len() > 2 {
        let t2 = Instant::now();
        let mut graph = PoseGraph {
            nodes: tracked.iter().map(|(f, _)| motions[*f]).collect(),
            edges: Vec::new(),
        };
        for (k, (step, info)) in odometry.iter().enumerate() {
            graph.edges.push(Edge {
                from: k,
                to: k + 1,
                measurement: *step,
                information: *info,
                uncertain: false,
            });
        }
        let stride = s.loop_stride.max(1);
        let fine = s
            .distances_m
            .last()
            .map(std::slice::from_ref)
            .unwrap_or(&[0.02]);
        let refine = GicpSettings {
            max_iterations: s.gicp.max_iterations.min(10),
            ..s.gicp.clone()
        };
        let anchor = model.and_then(|m| {
            crate::model::initial_pose(&tracked[0].1, m, &(motions[tracked[0].0] * center), s)
                .map(|(m2c, _)| (m, m2c))
        });
        if let Some((m, m2c0)) = anchor {
            // Model edges: frame k's points registered to the model from the pose the chain
            // predicts, as a measured motion from the first tracked frame.
            for k in (1..tracked.len()).step_by(s.model_edge_stride.max(1)) {
                let guess = graph.nodes[k] * graph.nodes[0].inverse() * m2c0;
                let Ok(r) = gicp::register_coarse_to_fine(
                    &tracked[k].1,
                    &m.cloud,
                    &guess.inverse(),
                    fine,
                    &refine,
                ) else {
                    continue;
                };
                if r.fitness < s.loop_min_fitness {
                    continue;
                }
                let m2c = crate::model::hold_spin(&r.transform.inverse(), &guess, m);
                graph.edges.push(Edge {
                    from: 0,
                    to: k,
                    measurement: m2c * m2c0.inverse(),
                    information: r.information,
                    uncertain: true,
                });
                loop_edges += 1;
            }
        }
        for a in (0..tracked.len())
            .step_by(stride)
            .filter(|_| anchor.is_none())
        {
            let fa = tracked[a].0;
            for &off in &s.loop_offsets {
                // The first tracked frame at least `off` after a, if not much further.
                let Some(b) = (a + 1..tracked.len()).find(|&b| tracked[b].0 >= fa + off) else {
                    continue;
                };
                if tracked[b].0 > fa + off + off / 4 {
                    continue;
                }
                // The chain already knows the motion to within millimetres: only the fine stage
                // runs, and briefly.
                let init = graph.nodes[b] * graph.nodes[a].inverse();
                if let Ok(r) = gicp::register_coarse_to_fine(
                    &tracked[a].1,
                    &tracked[b].1,
                    &init,
                    fine,
                    &refine,
                ) && r.fitness >= s.loop_min_fitness
                {
                    graph.edges.push(Edge {
                        from: a,
                        to: b,
                        measurement: r.transform,
                        information: r.information,
                        uncertain: true,
                    });
                    loop_edges += 1;
                }
            }
        }
        timings.loop_edges_s = t2.elapsed().as_secs_f64();
        let t3 = Instant::now();
        if loop_edges > 0 {
            let summary = SparseLevenbergMarquardt.optimize(&mut graph, &s.pose_graph);
            pruned_edges = summary.pruned_edges;
            // Tracked frames take the optimised poses; skipped ones hold the last tracked pose.
            let mut k = 0;
            let mut held = Isometry3::identity();
            for (f, m) in motions.iter_mut().enumerate() {
                if k < tracked.len() && tracked[k].0 == f {
                    held = graph.nodes[k];
                    k += 1;
                }
                *m = held;
            }
        }
        timings.pose_graph_s = t3.elapsed().as_secs_f64();
    }
    Ok(Track {
        center,
        motions,
        frames: results,
        loop_edges,
        pruned_edges,
        timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use psi_capture::{DepthNoise, Frame, Material, Mesh, Object, Pinhole, Renderer};

    /// A box sliding 3 mm per frame along x at 0.7 m, rendered with D455-like noise; frame
    /// `teleport` shows it 5 cm off its path, frame `hidden` keeps only a sliver of its mask.
    fn frames(n: usize, teleport: usize, hidden: usize) -> (Vec<(Vec<u16>, Vec<u8>)>, Pinhole) {
        let k = Pinhole::d455(640, 480);
        let renderer = Renderer::new(k);
        let mesh = Mesh::cuboid(Vector3::new(0.06, 0.05, 0.07));
        let tilt = UnitQuaternion::from_euler_angles(0.5, 0.6, 0.2);
        let out = (0..n)
            .map(|f| {
                let x = 0.003 * f as f32 + if f == teleport { 0.05 } else { 0.0 };
                let pose = Isometry3::from_parts(Vector3::new(x, 0.0, 0.7).into(), tilt);
                let mut frame = Frame::new(640, 480);
                renderer.render_into(
                    &[Object {
                        mesh: &mesh,
                        pose,
                        material: Material::Solid([200, 100, 50]),
                        label: 1,
                    }],
                    &mut frame,
                );
                let mut depth = Vec::new();
                DepthNoise::default().apply(&frame.depth, 640, f as u64 + 1, &mut depth);
                let mut mask: Vec<u8> = frame
                    .label
                    .iter()
                    .map(|&l| if l == 1 { 255 } else { 0 })
                    .collect();
                if f == hidden {
                    // Occluded: only a 10-pixel-high strip remains.
                    let rows: Vec<usize> = (0..480)
                        .filter(|v| mask[v * 640..(v + 1) * 640].iter().any(|&m| m != 0))
                        .collect();
                    for v in rows.iter().skip(10) {
                        mask[v * 640..(v + 1) * 640].fill(0);
                    }
                }
                (depth, mask)
            })
            .collect();
        (
            out,
            Pinhole {
                width: 640,
                height: 480,
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            },
        )
    }

    #[test]
    fn sparse_frames_are_skipped_and_jumps_are_replaced_by_the_previous_step() {
        let (data, cam) = frames(12, 7, 4);
        let fd: Vec<FrameData> = data
            .iter()
            .map(|(d, m)| FrameData {
                depth_mm: d,
                mask: Some(m),
            })
            .collect();
        let s = TrackSettings {
            loop_offsets: Vec::new(),
            ..TrackSettings::default()
        };
        let t = track(&fd, &cam, &s).unwrap();
        let status: Vec<FrameStatus> = t.frames.iter().map(|f| f.status).collect();
        assert_eq!(status[4], FrameStatus::Skipped, "{status:?}");
        assert!(t.frames[4].points < 500);
        assert_eq!(status[7], FrameStatus::RejectedJump, "{status:?}");
        // Frame 8 registers against the teleported frame 7: also a jump, also replaced.
        assert_eq!(status[8], FrameStatus::RejectedJump, "{status:?}");
        for f in [1, 2, 3, 5, 6, 9, 10, 11] {
            assert_eq!(status[f], FrameStatus::Tracked, "frame {f}: {status:?}");
        }
        // Skipped frame 4 holds frame 3's pose; the replaced steps keep the track on the path.
        assert_eq!(t.motions[4], t.motions[3]);
        let moved = (t.motions[11] * t.center - t.center).x;
        assert!(
            (moved - 0.033).abs() < 0.003,
            "moved {moved} m along x, 0.033 m true"
        );
    }

    #[test]
    fn frame_size_mismatches_and_a_missing_first_mask_are_errors() {
        let cam = Pinhole {
            width: 4,
            height: 4,
            fx: 4.0,
            fy: 4.0,
            cx: 2.0,
            cy: 2.0,
        };
        let depth = vec![700u16; 16];
        let short = vec![700u16; 15];
        let s = TrackSettings::default();
        assert_eq!(
            track(
                &[FrameData {
                    depth_mm: &depth,
                    mask: None
                }],
                &cam,
                &s
            )
            .err(),
            Some(TrackError::NoFirstMask)
        );
        assert!(matches!(
            track(
                &[FrameData {
                    depth_mm: &short,
                    mask: None
                }],
                &cam,
                &s
            ),
            Err(TrackError::FrameSize { frame: 0, .. })
        ));
        assert_eq!(track(&[], &cam, &s).err(), Some(TrackError::NoFrames));
    }
}
