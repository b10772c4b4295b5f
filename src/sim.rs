//! `psi sim …`: the Simulate step from the command line.

use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;
use nalgebra::{Isometry3, Point3};
use psi_capture::scene::Task;
use psi_capture::synth::{EpisodeOptions, SyntheticEpisode};
use psi_robot::Robot;
use psi_simulate::collision::CollisionWorld;
use psi_simulate::operator::Mode;
use psi_simulate::pair::execute_recorded;
use psi_simulate::{AnchorGrid, HeldObject, PairSettings, TaskCriterion, Trajectory, execute};

#[derive(Subcommand)]
pub enum SimCommand {
    /// Label one trajectory: run it with every anchor grasp on a robot, print each pair's
    /// success or first failure, and whether the trajectory is kept.
    Label {
        /// xarm7, panda, gen3, ur5e, or a folder with robot.urdf and robot.yaml.
        #[arg(long, default_value = "xarm7")]
        robot: String,
        /// An episode folder with ground truth (scene_gt.json) and a camera-to-base transform.
        #[arg(long, conflicts_with = "trajectory")]
        episode: Option<std::path::PathBuf>,
        /// A TUM trajectory file (`t x y z qx qy qz qw`) of the object in the robot base frame.
        #[arg(long, requires = "task")]
        trajectory: Option<std::path::PathBuf>,
        /// Move the TUM trajectory so that its first pose is at this object centre u (x,y,z).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        center: Option<Vec<f64>>,
        /// The task whose criterion applies (with --trajectory; an episode says its own).
        #[arg(long)]
        task: Option<String>,
        /// The object's collision cylinder, radius and height in metres (with --trajectory).
        #[arg(long, value_delimiter = ',', default_value = "0.033,0.22")]
        object_size: Vec<f64>,
        /// The object's collision shape, centred on the trajectory's poses: `cylinder` (upright,
        /// sized by --object-size or the episode), `box:X,Y,Z` (full sides, metres) or
        /// `mesh:FILE` (the convex hull of an OBJ/STL/PLY in metres, in the object's frame).
        #[arg(long, default_value = "cylinder")]
        object_shape: String,
        /// The table top's height in the robot base frame, metres (0: the base stands on the
        /// table; −0.1 for a base on a 10 cm plate).
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = crate::args::table_z)]
        table_z: f64,
        /// `kinematic` (default) or `rapier` (a multibody with joint motors and gravity).
        #[arg(long, default_value = "kinematic", value_parser = parse_mode)]
        physics: Mode,
        /// Write every pair's motion to an MCAP file for Foxglove's 3D panel (link frames and
        /// primitives, the object, the table; the anchors one after another in time).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Time pair execution per robot on synthetic demonstrations of the four tasks (their
    /// ground-truth object trajectories), K = 8 anchors each, one core.
    Bench {
        /// Robots to run (default: all four).
        #[arg(long, value_delimiter = ',')]
        robots: Option<Vec<String>>,
        /// Demonstrations per task.
        #[arg(long, default_value_t = 3)]
        episodes: u64,
        /// Execution modes to time, comma-separated; the agreement of each with the first is
        /// reported.
        #[arg(long, value_delimiter = ',', default_value = "kinematic,rapier", value_parser = parse_mode)]
        modes: Vec<Mode>,
        /// Write every pair's label to this file, one JSON object a line (robot, mode, task,
        /// seed, anchor, success, failure): to see which labels a change moves.
        #[arg(long, value_name = "FILE.jsonl")]
        labels: Option<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Write scene-matched pairs for another simulator (robots/robosuite_agreement.py): per
    /// synthetic demonstration, one JSON line with the object trajectory in the robot base
    /// frame, the object's size, the start posture (and the TCP's pose there), the table, the
    /// anchors in order (each with the posture psi's arm ended each approach leg in), the
    /// tolerances, the catch-up and graze allowances, the task criterion and psi's label of
    /// every pair (no obstacles: the scene is the object on a table at the base's height).
    Scenes {
        #[arg(long, default_value = "xarm7")]
        robot: String,
        /// Tasks, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "pick-place,pour")]
        tasks: Vec<String>,
        /// Demonstrations per task (seeds 0…N−1).
        #[arg(long, default_value_t = 12, value_parser = crate::args::count_u64)]
        episodes: u64,
        #[arg(long, value_name = "FILE.jsonl")]
        out: std::path::PathBuf,
    },
    /// The paper-sized Simulate step (4 tasks × 50 demonstrations × K = 8 = 1,600 pairs)
    /// through a distributed `simulate.label` pool of 1, 2, 4 worker processes (one thread
    /// each) on 127.0.0.1: pairs/s from the first job leased to the last done, optionally with
    /// added link latency between the workers and the coordinator.
    PoolBench {
        /// Demonstrations per task.
        #[arg(long, default_value_t = 50)]
        episodes: u64,
        #[arg(long, default_value = "xarm7")]
        robot: String,
        /// Worker process counts to run.
        #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 4])]
        workers: Vec<usize>,
        /// One-way link latencies to add between the workers and the coordinator, ms (a
        /// delaying TCP relay; 0 = direct).
        #[arg(long, value_delimiter = ',', default_values_t = [0.0f64])]
        latency_ms: Vec<f64>,
        /// Runs of every case, interleaved; the table gives medians.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        #[arg(long)]
        json: bool,
    },
}

/// A synthetic demonstration as the Simulate step sees it: object poses in the robot base
/// frame, centred on the object (u at frame 0), and the object's collision shape.
pub struct Demo {
    pub task: Task,
    pub radius: f64,
    pub height: f64,
    pub poses: Vec<Isometry3<f64>>,
    pub object: HeldObject,
    /// The target and distractors.
    pub obstacles: Vec<psi_simulate::collision::Obstacle>,
}

pub fn synthetic_demo(task: Task, seed: u64) -> Demo {
    let e = SyntheticEpisode::new(
        task,
        seed,
        &EpisodeOptions {
            width: 16,
            height: 16,
            hard_rate: 0.0,
            ..Default::default()
        },
    );
    let h = e.scene.object_height as f64;
    // Synthetic objects have their frame at the base centre; u is mid-height on the axis.
    let centre = Isometry3::translation(0.0, 0.0, h / 2.0);
    let poses = e.poses.iter().map(|p| p.cast::<f64>() * centre).collect();
    let (lo, hi) = e.scene.object.parts[0].0.bounds();
    let radius = ((hi.x - lo.x).max(hi.y - lo.y) / 2.0).max(0.005) as f64;
    let obstacles = e
        .obstacles()
        .iter()
        .map(psi_simulate::collision::Obstacle::from_scene)
        .collect();
    Demo {
        task,
        radius,
        height: h,
        poses,
        object: HeldObject::cylinder(radius, h),
        obstacles,
    }
}

#[derive(serde::Serialize)]
struct RobotBench {
    robot: String,
    mode: &'static str,
    pairs: usize,
    successes: usize,
    trajectories: usize,
    kept: usize,
    median_ms_per_pair: f64,
    p90_ms_per_pair: f64,
    pairs_per_s_per_core: f64,
    /// Controller steps with a position limit binding (active set), and left to clarabel.
    limit_steps_per_pair: f64,
    qp_solves_per_pair: f64,
    steps_per_pair: f64,
    /// Failed pairs by the first failure's kind.
    failures: std::collections::BTreeMap<String, usize>,
    /// Kept trajectories per task.
    kept_per_task: std::collections::BTreeMap<String, String>,
    /// Fraction of pairs this mode labels as the first mode listed does (success or not).
    agreement_with_first_mode: Option<f64>,
}

fn parse_mode(s: &str) -> Result<Mode, String> {
    match s {
        "kinematic" => Ok(Mode::Kinematic),
        "rapier" => Ok(Mode::Rapier),
        _ => Err(format!("unknown mode `{s}` (kinematic, rapier)")),
    }
}

fn fail(code: u8, message: String) -> ExitCode {
    eprintln!("error: {message}");
    ExitCode::from(code)
}

#[allow(clippy::too_many_arguments)]
fn label(
    robot: String,
    episode: Option<std::path::PathBuf>,
    trajectory: Option<std::path::PathBuf>,
    center: Option<Vec<f64>>,
    task: Option<String>,
    size: Vec<f64>,
    object_shape: String,
    table_z: f64,
    mode: Mode,
    record: Option<std::path::PathBuf>,
    json: bool,
) -> ExitCode {
    let t = match (episode, trajectory) {
        (Some(dir), _) => {
            let folder = match psi_capture::EpisodeFolder::open(&dir) {
                Ok(f) => f,
                Err(e) => return fail(2, e.to_string()),
            };
            let Some(gt) = &folder.ground_truth else {
                return fail(
                    2,
                    format!(
                        "`{}` has no scene_gt.json: label a tracked trajectory with --trajectory",
                        dir.display()
                    ),
                );
            };
            match psi_simulate::operator::ground_truth_trajectory(&folder.info, gt, None) {
                Ok(t) => t,
                Err(e) => return fail(2, format!("{}: {e}", dir.display())),
            }
        }
        (None, Some(path)) => {
            let (mut poses, fps) = match psi_perceive::output::read_tum(&path) {
                Ok(p) => p,
                Err(e) => return fail(2, e.to_string()),
            };
            if let Some(c) = center {
                let [cx, cy, cz] = c[..] else {
                    return fail(2, "--center takes x,y,z".into());
                };
                let d = [
                    cx - poses[0].translation[0],
                    cy - poses[0].translation[1],
                    cz - poses[0].translation[2],
                ];
                for p in &mut poses {
                    for k in 0..3 {
                        p.translation[k] += d[k];
                    }
                }
            }
            let [radius, height] = size[..] else {
                return fail(2, "--object-size takes radius,height".into());
            };
            let name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            psi_msgs::ObjectTrajectory {
                episode: 0,
                name,
                task,
                fps,
                poses,
                object_radius_m: radius,
                object_height_m: height,
                source: "file".into(),
                obstacles: Vec::new(),
            }
        }
        (None, None) => return fail(2, "give --episode DIR or --trajectory FILE.tum".into()),
    };
    if mode == Mode::Rapier && record.is_some() {
        return fail(
            2,
            "--record shows kinematic rollouts; drop --physics rapier".into(),
        );
    }
    let mut labeler =
        match psi_simulate::operator::Labeler::new(&psi_simulate::operator::LabelConfig {
            robot: robot.clone(),
            mode,
            table_z_m: table_z,
            ..Default::default()
        }) {
            Ok(l) => l,
            Err(e) => return fail(2, e.to_string()),
        };
    match object_from_arg(&object_shape) {
        Ok(Some(object)) => labeler = labeler.with_object(object),
        Ok(None) => {}
        Err(e) => return fail(2, format!("--object-shape {object_shape}: {e}")),
    }
    let started = Instant::now();
    let (labels, rollouts) = match labeler.label_recorded(&t) {
        Ok(l) => l,
        Err(e) => return fail(1, e.to_string()),
    };
    let ms = started.elapsed().as_secs_f64() * 1e3;
    if let Some(path) = &record
        && let Err(e) = write_rollouts(path, &labeler, &t, &labels, &rollouts)
    {
        return fail(1, e);
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&labels).unwrap_or_default()
        );
    } else {
        println!(
            "{} on {} ({} poses at {} fps, task {}), {} anchors in {ms:.0} ms",
            t.name,
            robot,
            t.poses.len(),
            t.fps,
            t.task.as_deref().unwrap_or("none"),
            labels.labels.len()
        );
        for l in &labels.labels {
            let what = if l.success {
                "success".to_string()
            } else {
                l.reason.clone().unwrap_or_default()
            };
            println!(
                "  anchor {} (azimuth {:>3.0}°, elevation {:>2.0}°): {what}",
                l.anchor, l.azimuth_deg, l.elevation_deg
            );
        }
        println!(
            "{}",
            if labels.kept {
                "kept: some grasp performs it"
            } else {
                "discarded: no grasp performs it"
            }
        );
    }
    ExitCode::SUCCESS
}

/// `--object-shape`: `cylinder` (`None`: the trajectory's own), `box:X,Y,Z` or `mesh:FILE`.
fn object_from_arg(arg: &str) -> Result<Option<HeldObject>, String> {
    let (kind, rest) = arg.split_once(':').unwrap_or((arg, ""));
    match kind {
        "cylinder" if rest.is_empty() => Ok(None),
        "box" => {
            let sides: Vec<f64> = rest
                .split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("`{rest}`: {e} (expected box:X,Y,Z in metres)"))?;
            let [x, y, z] = sides[..] else {
                return Err(format!("`{rest}`: expected three sides, X,Y,Z in metres"));
            };
            if ![x, y, z]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0 && *v <= 2.0)
            {
                return Err("each side must be in (0, 2] m".into());
            }
            Ok(Some(HeldObject::cuboid([x, y, z])))
        }
        "mesh" if !rest.is_empty() => {
            let mesh = psi_geometry::meshio::load(std::path::Path::new(rest), 1.0)
                .map_err(|e| e.to_string())?;
            let points: Vec<Point3<f64>> = mesh.vertices.iter().map(|p| p.cast()).collect();
            HeldObject::convex_hull(&points)
                .map(Some)
                .ok_or_else(|| format!("`{rest}`: its vertices span no volume (no convex hull)"))
        }
        _ => Err("expected `cylinder`, `box:X,Y,Z` or `mesh:FILE`".into()),
    }
}

/// The rollouts as an MCAP file: `sim/transforms`, `sim/scene`, `sim/labels`.
fn write_rollouts(
    path: &std::path::Path,
    labeler: &psi_simulate::operator::Labeler,
    t: &psi_msgs::ObjectTrajectory,
    labels: &psi_msgs::PairLabels,
    rollouts: &[psi_simulate::pair::Rollout],
) -> Result<(), String> {
    use psi_dataflow::{Header, Message, Payload, StreamInfo};
    use psi_msgs::sensor::{FrameTransforms, SceneUpdate};
    let err = |e: psi_record::RecordError| e.to_string();
    let mut rec =
        psi_record::Recorder::create(path, "psi-sim-label", &Default::default()).map_err(err)?;
    let info = |stream: &str, encoding: &'static str, schema: psi_dataflow::SchemaDef| StreamInfo {
        stream: stream.into(),
        key: stream.into(),
        encoding,
        schema,
    };
    rec.add_stream(&info(
        "sim/transforms",
        FrameTransforms::ENCODING,
        FrameTransforms::schema(),
    ))
    .map_err(err)?;
    rec.add_stream(&info(
        "sim/scene",
        SceneUpdate::ENCODING,
        SceneUpdate::schema(),
    ))
    .map_err(err)?;
    rec.add_stream(&info(
        "sim/labels",
        psi_msgs::PairLabels::ENCODING,
        psi_msgs::PairLabels::schema(),
    ))
    .map_err(err)?;
    let mut seq = 0u64;
    let mut put = |rec: &mut psi_record::Recorder,
                   stream: &str,
                   schema: &'static str,
                   encoding: &'static str,
                   ns: u64,
                   body: Vec<u8>| {
        seq += 1;
        rec.write(&Message {
            header: Header {
                stream: stream.into(),
                seq,
                timestamp_ns: ns,
                schema: schema.into(),
                encoding: encoding.into(),
            },
            body: body.into(),
        })
    };
    let mut start_ns = 1_000_000_000u64;
    let mut body = Vec::new();
    labels.encode(&mut body);
    put(
        &mut rec,
        "sim/labels",
        psi_msgs::PairLabels::SCHEMA,
        psi_msgs::PairLabels::ENCODING,
        start_ns,
        body,
    )
    .map_err(err)?;
    for (k, (r, l)) in rollouts.iter().zip(&labels.labels).enumerate() {
        if r.joints.is_empty() {
            continue;
        }
        let mut body = Vec::new();
        psi_simulate::rollout::scene(
            &labeler.robot,
            k,
            l.success,
            t.object_radius_m,
            t.object_height_m,
            start_ns,
        )
        .encode(&mut body);
        put(
            &mut rec,
            "sim/scene",
            SceneUpdate::SCHEMA,
            SceneUpdate::ENCODING,
            start_ns,
            body,
        )
        .map_err(err)?;
        for i in 0..r.joints.len() {
            let ns = start_ns + (r.times[i] * 1e9) as u64;
            let mut body = Vec::new();
            psi_simulate::rollout::transforms(&labeler.robot, k, r, i, ns).encode(&mut body);
            put(
                &mut rec,
                "sim/transforms",
                FrameTransforms::SCHEMA,
                FrameTransforms::ENCODING,
                ns,
                body,
            )
            .map_err(err)?;
        }
        start_ns += ((r.times.last().copied().unwrap_or(0.0) + 1.0) * 1e9) as u64;
    }
    rec.finish().map(drop).map_err(err)
}

/// `psi sim scenes`.
fn scenes(robot: &str, tasks: &[String], episodes: u64, out: &std::path::Path) -> ExitCode {
    let robot = match Robot::load(robot) {
        Ok(r) => r,
        Err(e) => return fail(2, e.to_string()),
    };
    let world = CollisionWorld::new(&robot, Vec::new());
    let settings = PairSettings::default();
    let grid = AnchorGrid::default();
    let pose7 = |p: &Isometry3<f64>| {
        let (t, q) = (p.translation.vector, p.rotation.coords);
        [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
    };
    let mut lines = String::new();
    for name in tasks {
        let Some(task) = Task::ALL.iter().copied().find(|t| t.name() == name) else {
            return fail(
                2,
                format!("unknown task `{name}` (pick-place, pour, stir, draw)"),
            );
        };
        let criterion = match TaskCriterion::shipped(name) {
            Ok(c) => c,
            Err(e) => return fail(2, e.to_string()),
        };
        for seed in 0..episodes {
            let d = synthetic_demo(task, seed);
            let traj = Trajectory {
                poses: &d.poses,
                fps: 30.0,
            };
            let anchors = grid.grasps(&Point3::from(d.poses[0].translation.vector));
            let mut postures = Vec::new();
            let labels: Vec<serde_json::Value> = anchors
                .iter()
                .map(|a| {
                    let (l, rollout) = execute_recorded(
                        &robot,
                        &world,
                        &traj,
                        &d.object,
                        a,
                        Some(&criterion),
                        &settings,
                    );
                    postures.push(rollout.leg_postures);
                    serde_json::json!({
                        "anchor": a.index,
                        "success": l.success,
                        "failure": l.failure.as_ref().map(|f| f.kind()),
                        "reason": l.failure.as_ref().map(|f| f.to_string()),
                    })
                })
                .collect();
            let line = serde_json::json!({
                "robot": robot.name,
                "task": name,
                "seed": seed,
                "fps": 30.0,
                "home": robot.home(),
                "tcp_at_home": pose7(&robot.tcp_pose(robot.home())),
                "table_z_m": world.table_z_m,
                "graze_m": world.graze_m,
                "object": {"radius_m": d.radius, "height_m": d.height},
                "poses": d.poses.iter().map(pose7).collect::<Vec<_>>(),
                "anchors": anchors.iter().zip(&postures).map(|(a, legs)| serde_json::json!({
                    "index": a.index,
                    "leg_postures": legs,
                    "azimuth_deg": a.azimuth_rad.to_degrees(),
                    "elevation_deg": a.elevation_rad.to_degrees(),
                    "grasp": pose7(&a.grasp),
                    "pregrasp": pose7(&a.pregrasp),
                })).collect::<Vec<_>>(),
                "via_height_m": settings.via_height_m,
                "catch_up": settings.catch_up,
                "tolerance": {
                    "follow_m": settings.tolerance_m, "follow_rad": settings.tolerance_rad,
                    "grasp_m": settings.grasp_tolerance_m, "grasp_rad": settings.grasp_tolerance_rad,
                },
                "criterion": criterion,
                "psi": labels,
            });
            lines.push_str(&line.to_string());
            lines.push('\n');
        }
    }
    if let Err(e) = std::fs::write(out, lines) {
        return fail(1, format!("cannot write `{}`: {e}", out.display()));
    }
    eprintln!(
        "{} scenes × {} anchors on {} written to {}",
        tasks.len() as u64 * episodes,
        grid.len(),
        robot.name,
        out.display()
    );
    ExitCode::SUCCESS
}

pub fn run(command: SimCommand) -> ExitCode {
    match command {
        SimCommand::Scenes {
            robot,
            tasks,
            episodes,
            out,
        } => scenes(&robot, &tasks, episodes, &out),
        SimCommand::PoolBench {
            episodes,
            robot,
            workers,
            latency_ms,
            repeat,
            json,
        } => {
            if workers.contains(&0) || latency_ms.iter().any(|l| !(0.0..=1000.0).contains(l)) {
                eprintln!("error: --workers must be ≥ 1 and --latency-ms within 0..=1000");
                return ExitCode::from(2);
            }
            if !latency_ms.contains(&0.0) && latency_ms.len() > 1 {
                eprintln!("note: without a 0 in --latency-ms there is no column to compare with");
            }
            crate::pool_bench::run(
                crate::pool_bench::Plan {
                    episodes,
                    robot,
                    workers,
                    latency_ms,
                    repeat,
                },
                json,
            )
        }
        SimCommand::Label {
            robot,
            episode,
            trajectory,
            center,
            task,
            object_size,
            object_shape,
            table_z,
            physics,
            record,
            json,
        } => label(
            robot,
            episode,
            trajectory,
            center,
            task,
            object_size,
            object_shape,
            table_z,
            physics,
            record,
            json,
        ),
        SimCommand::Bench {
            robots,
            episodes,
            modes,
            labels,
            json,
        } => {
            let mut pair_lines = String::new();
            let modes_text: Vec<&str> = modes
                .iter()
                .map(|m| {
                    if *m == Mode::Kinematic {
                        "kinematic"
                    } else {
                        "rapier"
                    }
                })
                .collect();
            let names: Vec<String> =
                robots.unwrap_or_else(|| psi_robot::ROBOTS.iter().map(|s| s.to_string()).collect());
            let demos: Vec<(u64, Demo)> = Task::ALL
                .iter()
                .flat_map(|&t| (0..episodes).map(move |s| (s, synthetic_demo(t, s))))
                .collect();
            let mut criteria = Vec::new();
            for t in Task::ALL {
                match TaskCriterion::shipped(t.name()) {
                    Ok(c) => criteria.push((t, c)),
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            let grid = AnchorGrid::default();
            let mut rows = Vec::new();
            for name in &names {
                let robot = match Robot::load(name) {
                    Ok(r) => r,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(2);
                    }
                };
                let empty = CollisionWorld::new(&robot, Vec::new());
                let mut outcomes: Vec<Vec<bool>> = Vec::new();
                for &mode in &modes {
                    let (mut times, mut successes, mut kept, mut qp, mut steps, mut active) =
                        (Vec::new(), 0, 0, 0u64, 0u64, 0u64);
                    let mut failures = std::collections::BTreeMap::new();
                    let mut per_task: std::collections::BTreeMap<String, (usize, usize)> =
                        std::collections::BTreeMap::new();
                    let mut outcome = Vec::new();
                    let total = Instant::now();
                    for (seed, d) in &demos {
                        let traj = Trajectory {
                            poses: &d.poses,
                            fps: 30.0,
                        };
                        let world = empty.with_obstacles(d.obstacles.clone());
                        let criterion = criteria.iter().find(|(t, _)| *t == d.task).map(|(_, c)| c);
                        let mut any = false;
                        for a in grid.grasps(&Point3::from(d.poses[0].translation.vector)) {
                            let t = Instant::now();
                            let (label, _) = match mode {
                                Mode::Kinematic => execute(
                                    &robot,
                                    &world,
                                    &traj,
                                    &d.object,
                                    &a,
                                    criterion,
                                    &PairSettings::default(),
                                ),
                                Mode::Rapier => psi_simulate::physics::execute_physics(
                                    &robot,
                                    &world,
                                    &traj,
                                    d.radius,
                                    d.height,
                                    &d.object,
                                    &a,
                                    criterion,
                                    &PairSettings::default(),
                                    &Default::default(),
                                ),
                            };
                            times.push(t.elapsed().as_secs_f64() * 1e3);
                            pair_lines.push_str(&serde_json::json!({
                                "robot": name,
                                "mode": if mode == Mode::Kinematic { "kinematic" } else { "rapier" },
                                "task": d.task.name(),
                                "seed": seed,
                                "anchor": a.index,
                                "success": label.success,
                                "failure": label.failure.as_ref().map(|f| f.to_string()),
                            }).to_string());
                            pair_lines.push('\n');
                            successes += label.success as usize;
                            outcome.push(label.success);
                            if let Some(f) = &label.failure {
                                let kind = match f {
                                    psi_simulate::Failure::Unreachable { phase, .. } => {
                                        format!("unreachable ({phase})")
                                    }
                                    psi_simulate::Failure::JointLimit { .. } => {
                                        "joint limit".into()
                                    }
                                    psi_simulate::Failure::Collision { link, with, .. } => {
                                        format!("collision {link}–{with}")
                                    }
                                    psi_simulate::Failure::Criterion { .. } => "criterion".into(),
                                };
                                *failures.entry(kind).or_insert(0usize) += 1;
                            }
                            any |= label.success;
                            qp += label.qp_solves;
                            active += label.active_set_solves;
                            steps += label.controller_steps;
                        }
                        kept += any as usize;
                        let e = per_task.entry(d.task.name().to_string()).or_default();
                        e.0 += any as usize;
                        e.1 += 1;
                    }
                    let wall = total.elapsed().as_secs_f64();
                    times.sort_by(f64::total_cmp);
                    let n = times.len().max(1);
                    // How often this mode labels a pair as the first mode did.
                    let agreement = outcomes.first().map(|first| {
                        first.iter().zip(&outcome).filter(|(a, b)| a == b).count() as f64 / n as f64
                    });
                    outcomes.push(outcome);
                    rows.push(RobotBench {
                        robot: name.clone(),
                        mode: match mode {
                            Mode::Kinematic => "kinematic",
                            Mode::Rapier => "rapier",
                        },
                        pairs: times.len(),
                        successes,
                        trajectories: demos.len(),
                        kept,
                        median_ms_per_pair: times.get(n / 2).copied().unwrap_or(0.0),
                        p90_ms_per_pair: times.get(n * 9 / 10).copied().unwrap_or(0.0),
                        pairs_per_s_per_core: times.len() as f64 / wall,
                        limit_steps_per_pair: active as f64 / n as f64,
                        qp_solves_per_pair: qp as f64 / n as f64,
                        steps_per_pair: steps as f64 / n as f64,
                        failures,
                        kept_per_task: per_task
                            .into_iter()
                            .map(|(k, (a, b))| (k, format!("{a}/{b}")))
                            .collect(),
                        agreement_with_first_mode: agreement,
                    });
                }
            }
            if let Some(path) = &labels
                && let Err(e) = std::fs::write(path, &pair_lines)
            {
                eprintln!("error: cannot write `{}`: {e}", path.display());
                return ExitCode::FAILURE;
            }
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&rows).unwrap_or_default()
                );
            } else {
                println!(
                    "Simulate: {} demonstrations ({} per task) × K = {}, one core",
                    demos.len(),
                    episodes,
                    grid.len()
                );
                println!(
                    "{:<6} {:<9} {:>6} {:>9} {:>7} {:>10} {:>9} {:>10} {:>10} {:>8} {:>7}",
                    "robot",
                    "mode",
                    "pairs",
                    "succeed",
                    "kept",
                    "median ms",
                    "p90 ms",
                    "pairs/s",
                    "limit/pair",
                    "QP/pair",
                    "steps"
                );
                for r in &rows {
                    println!(
                        "{:<6} {:<9} {:>6} {:>9} {:>7} {:>10.2} {:>9.2} {:>10.0} {:>10.1} {:>8.1} {:>7.0}",
                        r.robot,
                        r.mode,
                        r.pairs,
                        r.successes,
                        format!("{}/{}", r.kept, r.trajectories),
                        r.median_ms_per_pair,
                        r.p90_ms_per_pair,
                        r.pairs_per_s_per_core,
                        r.limit_steps_per_pair,
                        r.qp_solves_per_pair,
                        r.steps_per_pair
                    );
                    let f: Vec<String> = r
                        .failures
                        .iter()
                        .map(|(k, v)| format!("{k}: {v}"))
                        .collect();
                    println!("       failures: {}", f.join(", "));
                    let k: Vec<String> = r
                        .kept_per_task
                        .iter()
                        .map(|(t, v)| format!("{t} {v}"))
                        .collect();
                    println!("       kept per task: {}", k.join(", "));
                    if let Some(a) = r.agreement_with_first_mode {
                        println!(
                            "       agrees with {} on {:.1} % of pairs",
                            modes_text[0],
                            100.0 * a
                        );
                    }
                }
            }
            ExitCode::SUCCESS
        }
    }
}
