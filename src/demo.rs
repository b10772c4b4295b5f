//! `psi demo …`: synthetic demonstrations on disk, and a look at them.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;
use psi_capture::episode::generate;
use psi_capture::scene::Task;
use psi_capture::synth::{EpisodeOptions, HardCase, ObjectMesh, episode_name};

#[derive(Subcommand)]
pub enum DemoCommand {
    /// Render demonstrations as BOP-style episode folders (rgb/, depth/, mask_visib/,
    /// scene_camera.json, scene_gt.json, psi.json): `OUT/<task>-<seed>/`.
    Generate {
        /// pick-place, pour, stir or draw (ignored with --pretraining).
        #[arg(long, default_value = "pick-place")]
        task: Task,
        #[arg(long, default_value_t = 1, value_parser = crate::args::count_u64)]
        episodes: u64,
        /// Episodes rendered at once, one per thread (default: every core). Each episode's
        /// bytes depend only on its seed, not on this.
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
        jobs: Option<u16>,
        /// Seed of the first episode; episode i uses seed + i (same seed, same bytes).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 640, value_parser = crate::args::image_side)]
        width: u32,
        #[arg(long, default_value_t = 480, value_parser = crate::args::image_side)]
        height: u32,
        /// Fraction of episodes made hard for tracking (fast motion with blur, or heavy
        /// occlusion by the hand), one seed in every 1/rate; the paper lost 3–6 of 50
        /// demonstrations per task (0.08: seeds 6, 18, 31, 43 of 0–49).
        #[arg(long, default_value_t = 0.08)]
        hard_rate: f32,
        /// Make every episode this hard case.
        #[arg(long, value_name = "CASE", value_parser = parse_hard)]
        hard: Option<HardCase>,
        /// The pretraining set: pick-and-place clips of objects of many shapes and sizes
        /// (`OUT/pretrain-<seed>/`).
        #[arg(long)]
        pretraining: bool,
        /// A mesh file (OBJ, STL or PLY, metres) that replaces the task's object.
        #[arg(long, value_name = "FILE")]
        object_mesh: Option<PathBuf>,
        /// Multiplies the mesh's coordinates (0.001 for a file in millimetres).
        #[arg(long, default_value_t = 1.0, value_parser = crate::args::factor_f32)]
        mesh_scale: f32,
    },
    /// Turn a recording into episode folders: a rosbag2 (`.mcap` file or its folder, MCAP
    /// storage) or a RealSense / ROS 1 `.bag`. Color and depth are paired by stamp, depth
    /// becomes millimetres (registered into the color camera when it comes from another),
    /// intrinsics come from the color camera info, the camera's pose from `--base-frame` (tf)
    /// or `--camera-to-base`. Topics default to the RealSense ROS 2 wrapper's (rosbag2) or
    /// the RealSense bag's own; `--list` shows what a bag holds.
    Import(Box<ImportArgs>),
    /// Draw a contact sheet of an episode folder: frames across the demonstration with the
    /// ground-truth pose (object axes), the mask's outline and the goal point, over depth.
    Preview {
        /// An episode folder.
        episode: PathBuf,
        /// The PNG to write.
        #[arg(long, default_value = "preview.png")]
        out: PathBuf,
        /// How many frames to show.
        #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(1..=1000))]
        frames: u16,
    },
}

/// `psi demo import`'s arguments.
#[derive(clap::Args)]
pub struct ImportArgs {
    /// The bag file (or rosbag2 folder).
    pub bag: PathBuf,
    /// Where the episode folders go (`OUT/<name>/`).
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// List the bag's topics, their types and message counts, and stop.
    #[arg(long)]
    pub list: bool,
    /// pick-place, pour, stir or draw.
    #[arg(long)]
    pub task: Option<Task>,
    /// The manipulated object's name.
    #[arg(long)]
    pub object: Option<String>,
    /// A mesh file of the object (model-based tracking uses it).
    #[arg(long, value_name = "FILE")]
    pub mesh: Option<PathBuf>,
    /// The goal point in the first image, pixels: `U,V`.
    #[arg(long, value_name = "U,V", value_parser = parse_point)]
    pub goal: Option<[f64; 2]>,
    #[arg(long, value_name = "TOPIC")]
    pub color_topic: Option<String>,
    #[arg(long, value_name = "TOPIC")]
    pub depth_topic: Option<String>,
    /// The color camera's CameraInfo topic.
    #[arg(long, value_name = "TOPIC")]
    pub camera_info_topic: Option<String>,
    /// The depth camera's CameraInfo topic, when depth is not registered to color.
    #[arg(long, value_name = "TOPIC")]
    pub depth_camera_info_topic: Option<String>,
    /// Look the camera's pose up in the bag's tf, from this frame (the robot base) to the
    /// color camera's frame.
    #[arg(long, value_name = "FRAME")]
    pub base_frame: Option<String>,
    /// The camera's pose in the robot base frame: `X,Y,Z,QX,QY,QZ,QW` (metres).
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", value_parser = parse_pose, conflicts_with = "base_frame")]
    pub camera_to_base: Option<[[f64; 4]; 4]>,
    /// Color and depth further apart than this are not a pair.
    #[arg(long, default_value_t = 15.0, value_parser = crate::args::factor)]
    pub pair_tolerance_ms: f64,
    /// Millimetres per unit of 16-bit depth (default 1, or the RealSense bag's own).
    #[arg(long, value_parser = crate::args::factor)]
    pub depth_unit_mm: Option<f64>,
    /// Cut an episode: `START:END` in seconds from the first color frame (repeat for
    /// more; default: the whole bag is one episode).
    #[arg(long = "episode", value_name = "START:END", value_parser = parse_cut)]
    pub episodes: Vec<(f64, f64)>,
    /// The episode's name (default: the bag's file name; cuts get `-00`, `-01`, …).
    #[arg(long)]
    pub name: Option<String>,
}

fn numbers(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{s}`: {e}"))?;
    if v.len() != n || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "`{s}`: need {n} finite numbers separated by commas"
        ));
    }
    Ok(v)
}

fn parse_point(s: &str) -> Result<[f64; 2], String> {
    let v = numbers(s, 2)?;
    Ok([v[0], v[1]])
}

fn parse_pose(s: &str) -> Result<[[f64; 4]; 4], String> {
    let v = numbers(s, 7)?;
    let q = nalgebra::Quaternion::new(v[6], v[3], v[4], v[5]);
    if !(q.norm() > 1e-9) {
        return Err(format!("`{s}`: the quaternion is zero"));
    }
    let iso = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(v[0], v[1], v[2]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    );
    let m = iso.to_homogeneous();
    Ok(std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])))
}

fn parse_cut(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("`{s}`: need START:END in seconds"))?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|e| format!("`{s}`: {e}"))?,
        b.trim().parse().map_err(|e| format!("`{s}`: {e}"))?,
    );
    if !(a >= 0.0 && b > a && b.is_finite()) {
        return Err(format!("`{s}`: need 0 ≤ START < END"));
    }
    Ok((a, b))
}

fn parse_hard(s: &str) -> Result<HardCase, String> {
    match s {
        "fast-motion" => Ok(HardCase::FastMotion),
        "occlusion" => Ok(HardCase::Occlusion),
        _ => Err(format!("unknown hard case `{s}` (fast-motion, occlusion)")),
    }
}

pub fn run(command: DemoCommand) -> ExitCode {
    match command {
        DemoCommand::Generate {
            task,
            episodes,
            jobs,
            seed,
            out,
            width,
            height,
            hard_rate,
            hard,
            pretraining,
            object_mesh,
            mesh_scale,
        } => {
            if !(0.0..=1.0).contains(&hard_rate) {
                eprintln!("error: --hard-rate must be within [0, 1], not {hard_rate}");
                return ExitCode::from(2);
            }
            if !(16..=4096).contains(&width) || !(16..=4096).contains(&height) {
                eprintln!("error: --width and --height must be within 16..=4096");
                return ExitCode::from(2);
            }
            let object_mesh = match object_mesh {
                Some(p) => match psi_capture::meshio::load(&p, mesh_scale) {
                    Ok(mesh) => Some(ObjectMesh {
                        path: p.display().to_string(),
                        mesh,
                    }),
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(2);
                    }
                },
                None => None,
            };
            let options = EpisodeOptions {
                width,
                height,
                hard_rate,
                force_hard: hard,
                pretraining,
                object_mesh,
                ..Default::default()
            };
            let jobs = jobs
                .map(usize::from)
                .unwrap_or_else(|| {
                    std::thread::available_parallelism()
                        .map(|n| n.get())
                        .unwrap_or(1)
                })
                .max(1);
            generate_all(task, episodes, seed, &out, &options, jobs)
        }
        DemoCommand::Preview {
            episode,
            out,
            frames,
        } => preview(&episode, &out, usize::from(frames)),
        DemoCommand::Import(args) => {
            let ImportArgs {
                bag,
                out,
                list,
                task,
                object,
                mesh,
                goal,
                color_topic,
                depth_topic,
                camera_info_topic,
                depth_camera_info_topic,
                base_frame,
                camera_to_base,
                pair_tolerance_ms,
                depth_unit_mm,
                episodes,
                name,
            } = *args;
            if list {
                return list_topics(&bag);
            }
            let config = psi_ros::ImportConfig {
                path: bag,
                topics: psi_ros::import::TopicNames {
                    color: color_topic,
                    depth: depth_topic,
                    camera_info: camera_info_topic,
                    depth_camera_info: depth_camera_info_topic,
                },
                pair_tolerance_ms,
                depth_unit_mm,
                camera_to_base,
                base_frame,
                episodes: episodes
                    .into_iter()
                    .map(|(start_s, end_s)| psi_ros::import::Cut {
                        name: None,
                        start_s,
                        end_s,
                    })
                    .collect(),
                name,
                task: task.map(|t| t.name().to_string()),
                object,
                mesh: mesh.map(|m| m.display().to_string()),
                goal_point_px: goal,
            };
            import(&config, out.as_deref().unwrap_or(Path::new(".")))
        }
    }
}

fn generate_all(
    task: Task,
    episodes: u64,
    seed: u64,
    out: &Path,
    options: &EpisodeOptions,
    jobs: usize,
) -> ExitCode {
    use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
    let t = Instant::now();
    let (next, done, frames, failed) = (
        AtomicU64::new(0),
        AtomicU64::new(0),
        AtomicUsize::new(0),
        AtomicBool::new(false),
    );
    // Threads pull episodes one at a time until all are written or one fails.
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(episodes.max(1) as usize) {
            scope.spawn(|| {
                while !failed.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= episodes {
                        break;
                    }
                    let s = seed + i;
                    let dir = out.join(episode_name(task, s, options.pretraining));
                    match generate(task, s, options, &dir) {
                        Ok(e) => {
                            frames.fetch_add(e.frames, Ordering::Relaxed);
                            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                            let hard = e
                                .hard_case
                                .map(|h| format!(", hard case: {h}"))
                                .unwrap_or_default();
                            eprintln!(
                                "{n:>4}/{episodes} {}: {} frames, goal ({:.0}, {:.0}) px{hard}",
                                dir.display(),
                                e.frames,
                                e.goal_px[0],
                                e.goal_px[1]
                            );
                        }
                        Err(e) => {
                            eprintln!("error: {e}");
                            failed.store(true, Ordering::Relaxed);
                        }
                    }
                }
            });
        }
    });
    if failed.load(Ordering::Relaxed) {
        return ExitCode::FAILURE;
    }
    let s = t.elapsed().as_secs_f64();
    let frames = frames.load(Ordering::Relaxed);
    eprintln!(
        "{episodes} episodes, {frames} frames in {s:.1} s ({:.0} frames/s, {jobs} threads)",
        frames as f64 / s.max(1e-9)
    );
    ExitCode::SUCCESS
}

fn list_topics(bag: &Path) -> ExitCode {
    let opened = psi_ros::Bag::open(bag);
    let bag = match opened {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let ending = bag.topics();
    match ending {
        Ok((topics, end)) => {
            println!("{} ({})", bag.path().display(), bag.format().name());
            for (topic, (ty, n)) in &topics {
                println!("  {n:>7}  {topic}  {ty}");
            }
            if let psi_ros::bag::Ending::CutShort(why) = end {
                eprintln!("warning: the bag is cut short: {why}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn import(config: &psi_ros::ImportConfig, out: &Path) -> ExitCode {
    let t = Instant::now();
    let survey = match psi_ros::Survey::of(config) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    eprintln!(
        "{} ({}): color `{}`, depth `{}`{}: {} pairs within {} ms ({} color and {} depth \
         frames unmatched)",
        config.path.display(),
        survey.format().name(),
        survey.color_topic(),
        survey.depth_topic(),
        if survey.depth_to_color.is_some() {
            " (registered into the color camera)"
        } else {
            ""
        },
        survey.pairs.len(),
        config.pair_tolerance_ms,
        survey.unmatched_color,
        survey.unmatched_depth,
    );
    for w in &survey.warnings {
        eprintln!("warning: {w}");
    }
    let mut last = 0u64;
    let written = psi_ros::import::import_folders(&survey, out, &mut |done, total| {
        if done == total || done >= last + 100 {
            last = done;
            eprintln!("  {done}/{total} frames");
        }
    });
    match written {
        Ok(w) => {
            for e in &w {
                let i = &e.info;
                eprintln!(
                    "{}: {} frames at {:.1} fps, {}×{}, fx {:.1}{}",
                    e.dir.display(),
                    i.frames,
                    i.fps,
                    i.camera.width,
                    i.camera.height,
                    i.camera.fx,
                    if i.camera_to_base.is_some() {
                        ", camera-to-base known"
                    } else {
                        ", no camera-to-base (`--base-frame` or `--camera-to-base`)"
                    }
                );
            }
            eprintln!("{} episodes in {:.1} s", w.len(), t.elapsed().as_secs_f64());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn preview(episode: &Path, out: &Path, frames: usize) -> ExitCode {
    let folder = match psi_capture::EpisodeFolder::open(episode) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    match psi_capture::preview::contact_sheet(&folder, frames, 0.05, out) {
        Ok(()) => {
            let i = &folder.info;
            let task = i.task.as_deref().unwrap_or("unknown task");
            eprintln!(
                "{}: {task}, {} frames at {} fps → {}",
                episode.display(),
                i.frames,
                i.fps,
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
