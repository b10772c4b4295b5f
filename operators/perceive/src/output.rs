//! What Perceive hands on: [`ObjectTrack`] messages (every frame's pose and status), the
//! base-frame [`ObjectTrajectory`] the Simulate step labels, and TUM trajectory files.
//!
//! TUM convention (so evo and other tools compare tracks directly): one line per frame,
//! `timestamp tx ty tz qx qy qz qw`, the pose of a frame attached to the object whose origin
//! at frame 0 is u and whose orientation at frame 0 is the reference frame's (camera or
//! robot base); timestamp = frame index / fps.

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use psi_msgs::{EpisodeInfo, ObjectTrack, ObjectTrajectory, Pose, SceneObstacle, TrackedFrame};

use crate::cloud::Point;
use crate::method::Method;
use crate::track::Track;
use psi_geometry::Pinhole;

/// A pose message from an isometry.
pub fn pose(p: &Isometry3<f64>) -> Pose {
    Pose::from_isometry(p)
}

/// An isometry from a pose message.
pub fn iso(p: &Pose) -> Isometry3<f64> {
    p.to_isometry()
}

/// The episode's camera-to-base transform, if it has one.
pub fn camera_to_base(info: &EpisodeInfo) -> Option<Isometry3<f64>> {
    info.camera_to_base_isometry()
}

/// The track as a message, with base-frame poses where the camera-to-base transform is known.
pub fn object_track(track: &Track, info: &EpisodeInfo, method: Method) -> ObjectTrack {
    let u = Isometry3::translation(track.center.x, track.center.y, track.center.z);
    let c2b = camera_to_base(info);
    let frames = track
        .motions
        .iter()
        .zip(&track.frames)
        .enumerate()
        .map(|(f, (m, r))| TrackedFrame {
            frame: f as u32,
            time_s: f as f64 / info.fps,
            status: r.status,
            pose_camera: pose(&(m * u)),
            // The motion seen from the base, applied to u in the base frame.
            pose_base: c2b.map(|c| {
                let ub = c * track.center;
                pose(&(c * m * c.inverse() * Isometry3::translation(ub.x, ub.y, ub.z)))
            }),
            fitness: r.fitness,
            inlier_rmse_m: r.inlier_rmse_m,
            points: r.points as u32,
        })
        .collect::<Vec<_>>();
    let mut flags = Vec::new();
    let n = frames.len().max(1);
    let tracked = frames
        .iter()
        .filter(|f| f.status == psi_msgs::FrameStatus::Tracked)
        .count();
    if tracked * 2 < n {
        flags.push("few-tracked-frames".to_string());
    }
    if frames
        .iter()
        .filter(|f| f.status == psi_msgs::FrameStatus::RejectedJump)
        .count()
        * 10
        > n
    {
        flags.push("many-rejected-jumps".to_string());
    }
    if c2b.is_none() {
        flags.push("no-base-frame".to_string());
    }
    if track.loop_edges > 0 && track.pruned_edges * 2 > track.loop_edges {
        flags.push("inconsistent-registrations".to_string());
    }
    ObjectTrack {
        episode: info.episode,
        name: info.name.clone(),
        task: info.task.clone(),
        method: method.name().to_string(),
        fps: info.fps,
        center_camera_m: [track.center.x, track.center.y, track.center.z],
        center_base_m: c2b.map(|c| {
            let p = c * track.center;
            [p.x, p.y, p.z]
        }),
        frames,
        loop_edges: track.loop_edges as u32,
        pruned_edges: track.pruned_edges as u32,
        flags,
    }
}

/// Why a track could not become a trajectory, or a TUM file could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OutputError {
    #[error(
        "episode `{0}` has no camera-to-base transform: its trajectory cannot be put in the robot's frame"
    )]
    NoBaseTransform(String),
    /// A TUM file at fault: the file, the 1-based line when one is at fault, what is wrong.
    #[error("{}{}: {reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Tum {
        path: std::path::PathBuf,
        line: Option<usize>,
        reason: String,
    },
}

/// The Simulate step's input: the base-frame poses, the object's size and the scene.
pub fn object_trajectory(
    track: &ObjectTrack,
    size: (f64, f64),
    obstacles: Vec<SceneObstacle>,
) -> Result<ObjectTrajectory, OutputError> {
    let poses: Option<Vec<Pose>> = track.frames.iter().map(|f| f.pose_base).collect();
    let poses = poses.ok_or_else(|| OutputError::NoBaseTransform(track.name.clone()))?;
    Ok(ObjectTrajectory {
        episode: track.episode,
        name: track.name.clone(),
        task: track.task.clone(),
        fps: track.fps,
        poses,
        object_radius_m: size.0,
        object_height_m: size.1,
        source: track.method.clone(),
        obstacles,
    })
}

/// The object's collision cylinder (radius, height) from its frame-0 points in the base
/// frame: half the horizontal 5–95 % extent, and the vertical one.
pub fn object_size(points_base: &[Point]) -> (f64, f64) {
    if points_base.len() < 3 {
        return (0.03, 0.12);
    }
    let q = |k: usize| {
        let mut v: Vec<f32> = points_base.iter().map(|p| p[k]).collect();
        v.sort_by(f32::total_cmp);
        (
            crate::cloud::quantile_sorted(&v, 0.05) as f64,
            crate::cloud::quantile_sorted(&v, 0.95) as f64,
        )
    };
    let ((x0, x1), (y0, y1), (z0, z1)) = (q(0), q(1), q(2));
    let radius = (0.5 * (x1 - x0).max(y1 - y0)).clamp(0.005, 0.15);
    let height = (z1 - z0).clamp(0.01, 0.5);
    (radius, height)
}

/// Points moved to the base frame.
pub fn to_base(points: &[Point], c2b: &Isometry3<f64>) -> Vec<Point> {
    points
        .iter()
        .map(|p| {
            let q = c2b * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Write a track as TUM lines, in the camera frame or (`base`) the robot base frame.
pub fn write_tum(track: &ObjectTrack, base: bool, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        out,
        "# {} ({}): object frame at u, {} orientation at frame 0; timestamp tx ty tz qx qy qz qw",
        track.name,
        track.method,
        if base { "robot base" } else { "camera" }
    )?;
    for f in &track.frames {
        let p = if base {
            f.pose_base.ok_or_else(|| {
                std::io::Error::other(format!(
                    "episode `{}` has no camera-to-base transform: use the camera frame",
                    track.name
                ))
            })?
        } else {
            f.pose_camera
        };
        let i = iso(&p);
        let q = i.rotation;
        let t = i.translation.vector;
        writeln!(
            out,
            "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            f.time_s, t.x, t.y, t.z, q.i, q.j, q.k, q.w
        )?;
    }
    Ok(())
}

/// A TUM file (`timestamp tx ty tz qx qy qz qw` per line, `#` comments) as poses and fps;
/// errors name the file and line.
pub fn read_tum(path: &Path) -> Result<(Vec<Pose>, f64), OutputError> {
    let bad = |line: Option<usize>, reason: String| OutputError::Tum {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(None, format!("cannot read: {e}")))?;
    let (mut stamps, mut poses) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e: std::num::ParseFloatError| bad(Some(n + 1), e.to_string()))?;
        let [t, x, y, z, qx, qy, qz, qw] = v[..] else {
            return Err(bad(
                Some(n + 1),
                format!(
                    "expected 8 numbers (timestamp tx ty tz qx qy qz qw), found {}",
                    v.len()
                ),
            ));
        };
        // `nan` and `inf` parse as numbers, and a pose made of them sends the controller that
        // follows it round for ever: refuse them here, naming the line.
        if !v.iter().all(|c| c.is_finite()) {
            return Err(bad(
                Some(n + 1),
                format!("a value that is not a finite number: {line}"),
            ));
        }
        let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        if !(norm > 1e-6) {
            return Err(bad(Some(n + 1), "a zero quaternion".into()));
        }
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
        stamps.push(t);
        poses.push(pose(&Isometry3::from_parts(Translation3::new(x, y, z), q)));
    }
    if poses.len() < 2 {
        return Err(bad(None, "a trajectory needs at least 2 poses".into()));
    }
    let mut dt: Vec<f64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    dt.sort_by(f64::total_cmp);
    let step = dt[dt.len() / 2];
    if !(step > 0.0) {
        return Err(bad(None, "timestamps must increase".into()));
    }
    // A demonstration lasts seconds: a span of more than an hour is a file that is not one
    // (and would have a controller follow it for that long).
    let span = (poses.len() - 1) as f64 * step;
    if !(span <= 3600.0) {
        return Err(bad(
            None,
            format!("the poses span {span:.3e} s at their median step (at most 3600 s)"),
        ));
    }
    Ok((poses, 1.0 / step))
}

/// A cluster whose lowest points are this far above the table floats (see [`scene_obstacles`]).
const FLOATING_M: f32 = 0.03;

/// The scene's other objects seen in the first frame, as boxes in the base frame: points
/// above the table plane (RANSAC) outside the object's mask (dilated, so the hand holding it
/// goes with it), grouped into 2 cm voxel clusters. The cluster under the goal point is the
/// task's target (the held object may touch it). A cluster that floats (its lowest points 3 cm
/// or more above the table) is the demonstrator's hand and arm where they do not touch the
/// object: gone when the robot acts, and not an obstacle.
pub fn scene_obstacles(
    depth_mm: &[u16],
    object_mask: &[u8],
    camera: &Pinhole,
    c2b: &Isometry3<f64>,
    goal_px: Option<[f64; 2]>,
) -> Vec<SceneObstacle> {
    let Ok(plane) = crate::mask::table_plane(depth_mm, camera, 0.01, 7) else {
        return Vec::new();
    };
    let (w, h) = (camera.width as usize, camera.height as usize);
    // The object and whatever touches it in the image (its hand and arm): grown from the
    // mask over depth-continuous pixels above the table.
    let seeds: Vec<usize> = (0..w * h)
        .filter(|&i| object_mask[i] != 0 && depth_mm[i] != 0)
        .collect();
    let held = crate::mask::grow_above(depth_mm, camera, &seeds, &plane, 0.015, 0.02);
    let mut voxels: std::collections::HashMap<(i32, i32, i32), Vec<usize>> =
        std::collections::HashMap::new();
    let cell = 0.02f32;
    // A 160-wide grid of pixels whatever the resolution, so that a cluster's pixel count (and
    // the noise that bridges clusters) means the same at 320×240 and 640×480.
    let stride = (w / 160).max(1);
    for i in (0..w * h).filter(|i| i % stride == 0 && (i / w) % stride == 0) {
        if depth_mm[i] == 0 || held[i] != 0 {
            continue;
        }
        let p = camera.pixel_point((i % w) as f32, (i / w) as f32, depth_mm[i] as f32 * 1e-3);
        if plane.height(&p) < 0.015 {
            continue;
        }
        voxels
            .entry((
                (p[0] / cell).floor() as i32,
                (p[1] / cell).floor() as i32,
                (p[2] / cell).floor() as i32,
            ))
            .or_default()
            .push(i);
    }
    // Connected components of occupied voxels (26-neighbourhood).
    // In a fixed order: a HashMap's would number the clusters differently from run to run.
    let mut keys: Vec<(i32, i32, i32)> = voxels.keys().copied().collect();
    keys.sort_unstable();
    let mut label: std::collections::HashMap<(i32, i32, i32), usize> =
        std::collections::HashMap::new();
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    for k in keys {
        if label.contains_key(&k) {
            continue;
        }
        let id = clusters.len();
        let mut stack = vec![k];
        let mut pixels = Vec::new();
        label.insert(k, id);
        while let Some(c) = stack.pop() {
            pixels.extend(&voxels[&c]);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = (c.0 + dx, c.1 + dy, c.2 + dz);
                        if voxels.contains_key(&n) && !label.contains_key(&n) {
                            label.insert(n, id);
                            stack.push(n);
                        }
                    }
                }
            }
        }
        clusters.push(pixels);
    }
    let goal = goal_px.map(|g| (g[0] as f32, g[1] as f32));
    let normal = nalgebra::Vector3::new(
        plane.normal.x as f64,
        plane.normal.y as f64,
        plane.normal.z as f64,
    );
    let table_z = (c2b * Point3::from(-(plane.d as f64) * normal)).z as f32;
    let mut out: Vec<(SceneObstacle, f32)> = clusters
        .iter()
        .filter(|c| c.len() >= 20)
        .filter_map(|pixels| {
            let pts: Vec<Point> = pixels
                .iter()
                .map(|&i| {
                    camera.pixel_point((i % w) as f32, (i / w) as f32, depth_mm[i] as f32 * 1e-3)
                })
                .collect();
            let base = to_base(&pts, c2b);
            // The 2nd–98th percentile box: depth noise and flying pixels at the edges would
            // otherwise inflate it.
            let (mut lo, mut hi) = ([0.0f32; 3], [0.0f32; 3]);
            for k in 0..3 {
                let mut v: Vec<f32> = base.iter().map(|p| p[k]).collect();
                v.sort_by(f32::total_cmp);
                (lo[k], hi[k]) = (
                    crate::cloud::quantile_sorted(&v, 0.02),
                    crate::cloud::quantile_sorted(&v, 0.98),
                );
            }
            if lo[2] > table_z + FLOATING_M {
                return None;
            }
            // Down to the table: the camera sees tops and fronts, and objects stand on it.
            lo[2] = lo[2].min(table_z);
            let centre = [
                (lo[0] + hi[0]) as f64 / 2.0,
                (lo[1] + hi[1]) as f64 / 2.0,
                (lo[2] + hi[2]) as f64 / 2.0,
            ];
            let half = [
                ((hi[0] - lo[0]) / 2.0) as f64,
                ((hi[1] - lo[1]) / 2.0) as f64,
                ((hi[2] - lo[2]) / 2.0) as f64,
            ];
            let dist = goal
                .map(|(gu, gv)| {
                    pixels
                        .iter()
                        .map(|&i| ((i % w) as f32 - gu).powi(2) + ((i / w) as f32 - gv).powi(2))
                        .fold(f32::INFINITY, f32::min)
                })
                .unwrap_or(f32::INFINITY);
            Some((
                SceneObstacle {
                    name: String::new(),
                    pose: pose(&Isometry3::translation(centre[0], centre[1], centre[2])),
                    half_extents_m: half,
                    target: false,
                },
                dist,
            ))
        })
        .collect();
    for (n, (o, _)) in out.iter_mut().enumerate() {
        o.name = format!("seen-{n}");
    }
    // The target: the cluster the goal point falls on (within 10 px).
    if let Some((best, d)) = out
        .iter_mut()
        .map(|(o, d)| (o, *d))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        && d < 100.0
    {
        best.target = true;
    }
    out.into_iter().map(|(o, _)| o).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use psi_capture::scene::Task;
    use psi_capture::synth::{EpisodeOptions, SyntheticEpisode};

    /// Every box seen in the first frame is one of the scene's objects, named in a fixed order,
    /// and the one under the goal point is the target. In stir-000000 the demonstrator's
    /// forearm hangs over the table near the ladle; extended down to the table it was a 28 cm
    /// pillar in the robot's way.
    #[test]
    fn the_obstacles_seen_are_the_scenes_objects_not_the_demonstrators_arm() {
        for (width, height) in [(640, 480), (320, 240)] {
            let options = EpisodeOptions {
                width,
                height,
                hard_rate: 0.0,
                ..Default::default()
            };
            let mut ep = SyntheticEpisode::new(Task::Stir, 0, &options);
            let mut frame = psi_capture::synth::RgbdFrame {
                width: 0,
                height: 0,
                color: Vec::new(),
                depth_mm: Vec::new(),
                mask: None,
            };
            ep.render(0, &mut frame);
            let info = ep.info(0, 0);
            let k = ep.intrinsics();
            let camera = Pinhole {
                width: k.width,
                height: k.height,
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            };
            let c2b = camera_to_base(&info).unwrap();
            let seen = scene_obstacles(
                &frame.depth_mm,
                frame.mask.as_ref().unwrap(),
                &camera,
                &c2b,
                info.goal_point_px,
            );
            let truth = ep.obstacles();
            assert!(!seen.is_empty(), "{width}×{height}: nothing seen");
            for o in &seen {
                let c = o.pose.translation;
                let near = truth.iter().any(|t| {
                    (0..2)
                        .all(|k| (c[k] - t.pose.translation[k]).abs() < t.half_extents_m[k] + 0.03)
                });
                assert!(
                    near,
                    "{width}×{height}: {} at {c:?} (half {:?}) is none of the scene's objects {truth:?}",
                    o.name, o.half_extents_m
                );
                assert!(
                    o.half_extents_m[2] < 0.1,
                    "{width}×{height}: {} is {:.2} m tall",
                    o.name,
                    2.0 * o.half_extents_m[2]
                );
            }
            let target: Vec<_> = seen.iter().filter(|o| o.target).collect();
            let pot = truth.iter().find(|t| t.target).unwrap();
            assert_eq!(target.len(), 1, "{width}×{height}: {seen:?}");
            assert!(
                (0..2).all(
                    |k| (target[0].pose.translation[k] - pot.pose.translation[k]).abs() < 0.02
                ),
                "{width}×{height}: target {:?}, pot {:?}",
                target[0].pose.translation,
                pot.pose.translation
            );
            let names: Vec<String> = seen.iter().map(|o| o.name.clone()).collect();
            assert_eq!(
                names,
                (0..seen.len())
                    .map(|n| format!("seen-{n}"))
                    .collect::<Vec<_>>()
            );
            // The same frame gives the same boxes under the same names.
            assert_eq!(
                seen,
                scene_obstacles(
                    &frame.depth_mm,
                    frame.mask.as_ref().unwrap(),
                    &camera,
                    &c2b,
                    info.goal_point_px
                )
            );
        }
    }
}
