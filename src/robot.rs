//! `psi robot …`: the shipped robot models, forward and inverse kinematics.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use nalgebra::Isometry3;
use psi_robot::Robot;
use psi_robot::kinematics::pose_from;

#[derive(Subcommand)]
pub enum RobotCommand {
    /// The robots psi ships (robots/<name>/robot.urdf + robot.yaml).
    List {
        #[arg(long)]
        json: bool,
    },
    /// Flange and TCP pose in the base frame for a joint configuration. Quaternions are
    /// printed w, x, y, z (`quaternion_wxyz` in --json), the order `ik --pose` reads.
    Fk {
        /// xarm7, panda, gen3, ur5e, or a folder with robot.urdf and robot.yaml.
        robot: String,
        /// Joint angles in radians, comma-separated (default: the home posture).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        joints: Option<Vec<f64>>,
        #[arg(long)]
        json: bool,
    },
    /// Joint angles that put the TCP at a pose (base frame); exit 1 if it is out of reach.
    /// The pose is what `fk` prints: position, then the quaternion w, x, y, z.
    Ik {
        robot: String,
        /// x,y,z,qw,qx,qy,qz: metres, then a unit quaternion scalar first (normalised if it
        /// is not), as `fk --json` prints it. TUM files keep TUM's own `qx qy qz qw`.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        pose: Vec<f64>,
        #[arg(long)]
        json: bool,
    },
    /// Send joint trajectories (`psi.msgs.JointTrajectory` JSON, one per line or one file, as
    /// `execute.robot` streams them on `commands`) to a ROS 2 arm through rmw_zenoh: its
    /// `JointTrajectoryController` gets each, its joint states are watched; stale feedback
    /// (100 ms) or a joint 0.1 rad off stops it. Unarmed trajectories are only logged unless
    /// `--armed`. Exit 0 if every trajectory completed (or was logged), 1 otherwise.
    Send {
        /// The trajectories file.
        trajectories: PathBuf,
        /// The ROS 2 side's zenoh router (`rmw_zenohd`) or peer.
        #[arg(long, default_value = "tcp/127.0.0.1:7447")]
        connect: Vec<String>,
        #[arg(long, default_value_t = 0)]
        domain_id: u32,
        #[arg(long, default_value = "/joint_trajectory_controller/joint_trajectory")]
        topic: String,
        #[arg(long, default_value = "/joint_states")]
        joint_states: String,
        /// Speak Humble's rmw_zenoh (no type hashes) instead of Jazzy's.
        #[arg(long)]
        humble: bool,
        /// Move the arm even with trajectories that are not armed.
        #[arg(long)]
        armed: bool,
        /// Give up on a trajectory when no joint state arrives within this, seconds.
        #[arg(long, default_value_t = 2.0, value_parser = crate::args::seconds)]
        feedback_timeout: f64,
        /// Stop the arm when its joint states are older than this, seconds.
        #[arg(long, default_value_t = 0.1, value_parser = crate::args::seconds)]
        stale_feedback: f64,
    },
}

fn load(name: &str) -> Result<Robot, ExitCode> {
    Robot::load(name).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

fn pose_json(p: &Isometry3<f64>) -> serde_json::Value {
    let q = p.rotation.into_inner();
    // w ≥ 0, as the reference vectors write quaternions.
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    serde_json::json!({"position": [p.translation.x, p.translation.y, p.translation.z], "quaternion_wxyz": [s * q.w, s * q.i, s * q.j, s * q.k]})
}

fn pose_text(p: &Isometry3<f64>) -> String {
    let q = p.rotation.into_inner();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    format!(
        "xyz [{:.6}, {:.6}, {:.6}]  quat wxyz [{:.6}, {:.6}, {:.6}, {:.6}]",
        p.translation.x,
        p.translation.y,
        p.translation.z,
        s * q.w,
        s * q.i,
        s * q.j,
        s * q.k
    )
}

#[allow(clippy::too_many_arguments)]
fn send(
    file: &std::path::Path,
    connect: Vec<String>,
    domain_id: u32,
    topic: String,
    joint_states: String,
    humble: bool,
    armed: bool,
    feedback_timeout: f64,
    stale_feedback: f64,
) -> ExitCode {
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot read `{}`: {e}", file.display());
            return ExitCode::from(2);
        }
    };
    // One JSON document, or one per line.
    let mut trajectories: Vec<psi_msgs::JointTrajectory> = Vec::new();
    let whole = serde_json::from_str::<psi_msgs::JointTrajectory>(&text);
    match whole {
        Ok(t) => trajectories.push(t),
        Err(_) => {
            for (i, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                match serde_json::from_str(line) {
                    Ok(t) => trajectories.push(t),
                    Err(e) => {
                        eprintln!(
                            "error: {}:{}:{}: not a psi.msgs.JointTrajectory: {e}",
                            file.display(),
                            i + 1,
                            e.column()
                        );
                        return ExitCode::from(2);
                    }
                }
            }
        }
    }
    let mut config = psi_ros2::ArmConfig {
        trajectory_topic: topic,
        joint_states_topic: joint_states,
        feedback_timeout_s: feedback_timeout,
        ..Default::default()
    };
    config.safety.stale_feedback_s = stale_feedback;
    config.node.connect = connect;
    config.node.domain_id = domain_id;
    if humble {
        config.node.distro = psi_ros2::names::Distro::Humble;
    }
    let arm = match psi_ros2::Arm::connect(&config) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut all_ok = true;
    for mut t in trajectories {
        t.armed |= armed;
        match arm.run(&t, &|| false) {
            Ok(outcome) => {
                let ok = matches!(
                    outcome,
                    psi_ros2::Outcome::Completed { .. } | psi_ros2::Outcome::Logged
                );
                all_ok &= ok;
                println!(
                    "{}",
                    serde_json::json!({"name": t.name, "episode": t.episode, "result": outcome})
                );
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

pub fn run(command: RobotCommand) -> ExitCode {
    match command {
        RobotCommand::Send {
            trajectories,
            connect,
            domain_id,
            topic,
            joint_states,
            humble,
            armed,
            feedback_timeout,
            stale_feedback,
        } => send(
            &trajectories,
            connect,
            domain_id,
            topic,
            joint_states,
            humble,
            armed,
            feedback_timeout,
            stale_feedback,
        ),
        RobotCommand::List { json } => {
            let mut rows = Vec::new();
            for name in psi_robot::ROBOTS {
                let r = match load(name) {
                    Ok(r) => r,
                    Err(code) => return code,
                };
                rows.push(serde_json::json!({"name": name, "title": r.config.title, "dof": r.dof(), "base_link": r.base_link, "urdf": r.urdf.display().to_string(), "joints": r.joints.iter().map(|j| &j.name).collect::<Vec<_>>()}));
                if !json {
                    println!("{name:<6} {} DoF  {}", r.dof(), r.config.title);
                }
            }
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&rows).unwrap_or_default()
                );
            }
            ExitCode::SUCCESS
        }
        RobotCommand::Fk {
            robot,
            joints,
            json,
        } => {
            let r = match load(&robot) {
                Ok(r) => r,
                Err(code) => return code,
            };
            let q = joints.unwrap_or_else(|| r.home().to_vec());
            if q.len() != r.dof() {
                eprintln!(
                    "error: {robot} has {} joints, --joints gives {}",
                    r.dof(),
                    q.len()
                );
                return ExitCode::from(2);
            }
            let outside: Vec<String> = r
                .joints
                .iter()
                .zip(&q)
                .filter(|(j, v)| **v < j.lower || **v > j.upper)
                .map(|(j, v)| format!("{} = {v} outside [{}, {}]", j.name, j.lower, j.upper))
                .collect();
            let (flange, tcp) = (r.flange_pose(&q), r.tcp_pose(&q));
            if json {
                println!("{}", serde_json::to_string_pretty(&serde_json::json!({"robot": robot, "joints": q, "flange": pose_json(&flange), "tcp": pose_json(&tcp), "outside_limits": outside})).unwrap_or_default());
            } else {
                println!("flange  {}", pose_text(&flange));
                println!("tcp     {}", pose_text(&tcp));
                for o in &outside {
                    println!("warning: {o}");
                }
            }
            ExitCode::SUCCESS
        }
        RobotCommand::Ik { robot, pose, json } => {
            let r = match load(&robot) {
                Ok(r) => r,
                Err(code) => return code,
            };
            let [x, y, z, qw, qx, qy, qz] = pose[..] else {
                eprintln!(
                    "error: --pose takes 7 numbers x,y,z,qw,qx,qy,qz; got {}",
                    pose.len()
                );
                return ExitCode::from(2);
            };
            if [qw, qx, qy, qz].iter().all(|v| *v == 0.0) || pose.iter().any(|v| !v.is_finite()) {
                eprintln!("error: --pose must be finite with a non-zero quaternion");
                return ExitCode::from(2);
            }
            let target = pose_from([x, y, z], [qw, qx, qy, qz]);
            let mut stats = Default::default();
            let t = std::time::Instant::now();
            let result = psi_robot::ik::solve(&r, &target, None, &mut stats);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            match result {
                Ok(q) => {
                    if json {
                        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"robot": robot, "reachable": true, "joints": q, "tcp": pose_json(&r.tcp_pose(&q)), "steps": stats.steps, "qp_solves": stats.qp_solves, "ms": ms})).unwrap_or_default());
                    } else {
                        println!(
                            "joints  [{}]",
                            q.iter()
                                .map(|v| format!("{v:.6}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        );
                        println!("tcp     {}", pose_text(&r.tcp_pose(&q)));
                        println!(
                            "({} controller steps, {} QP solves, {ms:.1} ms)",
                            stats.steps, stats.qp_solves
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(u) => {
                    if json {
                        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"robot": robot, "reachable": false, "closest_joints": u.q, "position_error_m": u.position_m, "rotation_error_rad": u.rotation_rad})).unwrap_or_default());
                    } else {
                        eprintln!(
                            "unreachable: the closest configuration found misses by {:.4} m and {:.4} rad",
                            u.position_m, u.rotation_rad
                        );
                    }
                    ExitCode::FAILURE
                }
            }
        }
    }
}
