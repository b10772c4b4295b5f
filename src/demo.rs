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
