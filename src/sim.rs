//! `psi sim …`: the Simulate step from the command line.

use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;
use nalgebra::{Isometry3, Point3};
use psi_capture::scene::Task;
use psi_capture::synth::{EpisodeOptions, SyntheticEpisode};
use psi_robot::Robot;
use psi_simulate::collision::{upright_cylinder, CollisionWorld};
use psi_simulate::{execute, AnchorGrid, HeldObject, PairSettings, TaskCriterion, Trajectory};

#[derive(Subcommand)]
pub enum SimCommand {
    /// Time pair execution per robot on synthetic demonstrations of the four tasks (their
    /// ground-truth object trajectories), K = 8 anchors each, one core.
    Bench {
        /// Robots to run (default: all four).
        #[arg(long, value_delimiter = ',')]
        robots: Option<Vec<String>>,
        /// Demonstrations per task.
        #[arg(long, default_value_t = 3)]
        episodes: u64,
        #[arg(long)]
        json: bool,
    },
}

/// A synthetic demonstration as the Simulate step sees it: object poses in the robot base
/// frame, centred on the object (u at frame 0), and the object's collision shape.
pub struct Demo {
    pub task: Task,
    pub poses: Vec<Isometry3<f64>>,
    pub object: HeldObject,
}

pub fn synthetic_demo(task: Task, seed: u64) -> Demo {
    let e = SyntheticEpisode::new(task, seed, &EpisodeOptions { width: 16, height: 16, hard_rate: 0.0, ..Default::default() });
    let h = e.scene.object_height as f64;
    // Synthetic objects have their frame at the base centre; u is mid-height on the axis.
    let centre = Isometry3::translation(0.0, 0.0, h / 2.0);
    let poses = e.poses.iter().map(|p| p.cast::<f64>() * centre).collect();
    let (lo, hi) = e.scene.object.parts[0].0.bounds();
    let radius = ((hi.x - lo.x).max(hi.y - lo.y) / 2.0).max(0.005) as f64;
    let (shape, offset) = upright_cylinder(radius, h / 2.0);
    Demo { task, poses, object: HeldObject { shape, offset } }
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
    qp_solves_per_pair: f64,
    steps_per_pair: f64,
    /// Failed pairs by the first failure's kind.
    failures: std::collections::BTreeMap<String, usize>,
}

pub fn run(command: SimCommand) -> ExitCode {
    match command {
        SimCommand::Bench { robots, episodes, json } => {
            let names: Vec<String> = robots.unwrap_or_else(|| psi_robot::ROBOTS.iter().map(|s| s.to_string()).collect());
            let demos: Vec<Demo> = Task::ALL.iter().flat_map(|&t| (0..episodes).map(move |s| synthetic_demo(t, s))).collect();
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
                let world = CollisionWorld::new(&robot, Vec::new());
                let (mut times, mut successes, mut kept, mut qp, mut steps) = (Vec::new(), 0, 0, 0u64, 0u64);
                let mut failures = std::collections::BTreeMap::new();
                let total = Instant::now();
                for d in &demos {
                    let traj = Trajectory { poses: &d.poses, fps: 30.0 };
                    let criterion = criteria.iter().find(|(t, _)| *t == d.task).map(|(_, c)| c);
                    let mut any = false;
                    for a in grid.grasps(&Point3::from(d.poses[0].translation.vector)) {
                        let t = Instant::now();
                        let (label, _) = execute(&robot, &world, &traj, &d.object, &a, criterion, &PairSettings::default());
                        times.push(t.elapsed().as_secs_f64() * 1e3);
                        successes += label.success as usize;
                        if let Some(f) = &label.failure {
                            let kind = match f {
                                psi_simulate::Failure::Unreachable { phase, .. } => format!("unreachable ({phase})"),
                                psi_simulate::Failure::JointLimit { .. } => "joint limit".into(),
                                psi_simulate::Failure::Collision { link, with, .. } => format!("collision {link}–{with}"),
                                psi_simulate::Failure::Criterion { .. } => "criterion".into(),
                            };
                            *failures.entry(kind).or_insert(0usize) += 1;
                        }
                        any |= label.success;
                        qp += label.qp_solves;
                        steps += label.controller_steps;
                    }
                    kept += any as usize;
                }
                let wall = total.elapsed().as_secs_f64();
                times.sort_by(f64::total_cmp);
                let n = times.len().max(1);
                rows.push(RobotBench {
                    robot: name.clone(),
                    mode: "kinematic",
                    pairs: times.len(),
                    successes,
                    trajectories: demos.len(),
                    kept,
                    median_ms_per_pair: times.get(n / 2).copied().unwrap_or(0.0),
                    p90_ms_per_pair: times.get(n * 9 / 10).copied().unwrap_or(0.0),
                    pairs_per_s_per_core: times.len() as f64 / wall,
                    qp_solves_per_pair: qp as f64 / n as f64,
                    steps_per_pair: steps as f64 / n as f64,
                    failures,
                });
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
            } else {
                println!("Simulate: {} demonstrations ({} per task) × K = {}, one core", demos.len(), episodes, grid.len());
                println!("{:<6} {:<9} {:>6} {:>9} {:>7} {:>10} {:>9} {:>10} {:>8} {:>7}", "robot", "mode", "pairs", "succeed", "kept", "median ms", "p90 ms", "pairs/s", "QP/pair", "steps");
                for r in &rows {
                    println!(
                        "{:<6} {:<9} {:>6} {:>9} {:>7} {:>10.2} {:>9.2} {:>10.0} {:>8.1} {:>7.0}",
                        r.robot, r.mode, r.pairs, r.successes, format!("{}/{}", r.kept, r.trajectories), r.median_ms_per_pair, r.p90_ms_per_pair, r.pairs_per_s_per_core, r.qp_solves_per_pair, r.steps_per_pair
                    );
                    let f: Vec<String> = r.failures.iter().map(|(k, v)| format!("{k}: {v}")).collect();
                    println!("       failures: {}", f.join(", "));
                }
            }
            ExitCode::SUCCESS
        }
    }
}
