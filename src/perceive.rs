//! `psi perceive …`: the Perceive step from the command line.

use std::process::ExitCode;

use clap::Subcommand;
use psi_capture::scene::Task;
use psi_capture::synth::EpisodeOptions;
mod bench;
mod eval;

use eval::{EpisodeAccuracy, MaskSource, Method};
use psi_perceive::track::TrackSettings;

/// The tracker's paper parameters that depend on the images (their defaults are the
/// paper's, for 640×480 frames).
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct TrackerArgs {
    /// Mask erosion radius, pixels (2: the paper's 5×5).
    #[arg(long, default_value_t = 2)]
    erode_radius: u8,
    /// Frames with fewer object points are skipped (the paper's 500).
    #[arg(long, default_value_t = 500)]
    min_points: usize,
    /// Frames with more object points are thinned to this many, evenly over the mask (0: all
    /// kept, the paper's; the laptop job caps 640×480 frames at 1,500).
    #[arg(long, default_value_t = 0)]
    max_points: usize,
    /// A step moving the centre further per frame is rejected as a jump, metres.
    #[arg(long, default_value_t = 0.02, value_parser = crate::args::factor)]
    max_step_m: f64,
    /// A step turning further per frame is rejected as a jump, radians.
    #[arg(long, default_value_t = 0.2, value_parser = crate::args::factor)]
    max_step_rad: f64,
    /// GICP's motion prior per inlier (0: none; see `psi_perceive::gicp`).
    #[arg(long, default_value_t = 0.5, value_parser = crate::args::non_negative)]
    motion_prior: f64,
}

impl TrackerArgs {
    fn settings(&self) -> TrackSettings {
        let d = TrackSettings::default();
        TrackSettings {
            erode_radius: self.erode_radius,
            min_points: self.min_points,
            max_points: self.max_points,
            max_step_translation_m: self.max_step_m,
            max_step_rotation_rad: self.max_step_rad,
            gicp: psi_perceive::gicp::GicpSettings {
                motion_prior: self.motion_prior,
                ..d.gicp.clone()
            },
            ..d
        }
    }
}

#[derive(Subcommand)]
pub enum PerceiveCommand {
    /// Track the object through one episode folder and write its trajectory (TUM: one line
    /// per frame, `t tx ty tz qx qy qz qw`, an object frame at u with the reference frame's
    /// orientation at frame 0; evo reads it).
    Track {
        /// A BOP-style episode folder (`psi demo generate` writes them).
        episode: std::path::PathBuf,
        /// `icp` (model-free) or `model` (the object's mesh: the episode's, --mesh, or the
        /// built-in model of its object).
        #[arg(long, default_value = "icp", value_parser = parse_method)]
        method: Method,
        /// The reference frame of the poses: `camera` or `base` (the robot's).
        #[arg(long, default_value = "camera", value_parser = ["camera", "base"])]
        frame: String,
        /// Write the TUM trajectory here (`-` for standard output).
        #[arg(long, value_name = "FILE.tum")]
        out: Option<std::path::PathBuf>,
        /// A mesh file for `--method model` (OBJ, STL, PLY).
        #[arg(long)]
        mesh: Option<std::path::PathBuf>,
        /// Make frame 0's mask from this pixel on the object (U,V: region growing above the
        /// table plane), and carry it to later frames by the tracked motion.
        #[arg(long, value_delimiter = ',', num_args = 2, value_names = ["U", "V"])]
        prompt: Option<Vec<u32>>,
        /// Use only frame 0's mask from the folder and carry it to later frames.
        #[arg(long)]
        propagate: bool,
        #[command(flatten)]
        tracker: TrackerArgs,
        /// Print the whole track (every frame's poses, status and fit) as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Accuracy of the trackers against ground truth on synthetic episodes: per task and
    /// method, centre and rotation errors (median, ATE, RPE), frames skipped and rejected,
    /// and how many trajectories are grossly wrong (the ones Simulate should discard).
    Eval {
        /// Tasks (default: all four).
        #[arg(long, value_delimiter = ',')]
        tasks: Option<Vec<String>>,
        /// Episodes per task (seeds seed, seed+1, …).
        #[arg(long, default_value_t = 5, value_parser = crate::args::count_u64)]
        episodes: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Trackers to compare.
        #[arg(long, value_delimiter = ',', default_value = "icp,model", value_parser = parse_method)]
        methods: Vec<Method>,
        /// Hard-case rate of the generated episodes (fast motion, occlusion).
        #[arg(long, default_value_t = 0.08)]
        hard_rate: f32,
        /// Masks: `given` (every frame's), `first` (frame 0's, then carried by the tracked
        /// motion), `prompt` (frame 0's grown from a pixel on the object, then carried).
        #[arg(long, default_value = "given", value_parser = parse_masks)]
        masks: MaskSource,
        /// Frame size of the generated episodes (the laptop job uses 320×240).
        #[arg(long, default_value_t = 640, value_parser = crate::args::image_side)]
        width: u32,
        #[arg(long, default_value_t = 480, value_parser = crate::args::image_side)]
        height: u32,
        #[command(flatten)]
        tracker: TrackerArgs,
        /// Print one JSON object per episode instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Time one GICP registration (coarse 8 cm → fine 2 cm, one thread) of a rendered object
    /// seen twice with D455-like noise, at each cloud size, and its centre error.
    Bench {
        /// Points per cloud, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "5000,1000")]
        points: Vec<usize>,
        /// Pairs per size (the medians are reported).
        #[arg(long, default_value_t = 20, value_parser = crate::args::count)]
        pairs: usize,
        #[arg(long)]
        json: bool,
    },
}

fn parse_masks(s: &str) -> Result<MaskSource, String> {
    match s {
        "given" => Ok(MaskSource::Given),
        "first" => Ok(MaskSource::First),
        "prompt" => Ok(MaskSource::Prompt),
        _ => Err(format!(
            "unknown mask source `{s}` (given, first or prompt)"
        )),
    }
}

pub fn parse_method(s: &str) -> Result<Method, String> {
    match s {
        "icp" => Ok(Method::Icp),
        "model" => Ok(Method::Model),
        _ => Err(format!("unknown method `{s}` (icp or model)")),
    }
}

fn parse_task(s: &str) -> Result<Task, String> {
    Task::ALL
        .into_iter()
        .find(|t| t.name() == s)
        .ok_or_else(|| format!("unknown task `{s}` (pick-place, pour, stir, draw)"))
}

pub fn run(command: PerceiveCommand) -> ExitCode {
    match command {
        PerceiveCommand::Eval {
            tasks,
            episodes,
            seed,
            methods,
            hard_rate,
            masks,
            width,
            height,
            tracker,
            json,
        } => {
            let tasks: Vec<Task> = match tasks
                .unwrap_or_else(|| Task::ALL.iter().map(|t| t.name().to_string()).collect())
                .iter()
                .map(|t| parse_task(t))
                .collect()
            {
                Ok(t) => t,
                Err(e) => return fail(2, e),
            };
            let options = EpisodeOptions {
                hard_rate,
                width,
                height,
                ..Default::default()
            };
            let settings = tracker.settings();
            evaluate(
                &tasks, episodes, seed, &methods, &options, &settings, masks, json,
            )
        }
        PerceiveCommand::Bench {
            points,
            pairs,
            json,
        } => bench(&points, pairs, json),
        PerceiveCommand::Track {
            episode,
            method,
            frame,
            out,
            mesh,
            prompt,
            propagate,
            tracker,
            json,
        } => track(
            &episode,
            method,
            frame == "base",
            out,
            mesh,
            prompt,
            propagate,
            tracker,
            json,
        ),
    }
}

fn fail(code: u8, message: String) -> ExitCode {
    eprintln!("error: {message}");
    ExitCode::from(code)
}

#[allow(clippy::too_many_arguments)]
fn evaluate(
    tasks: &[Task],
    episodes: u64,
    seed: u64,
    methods: &[Method],
    options: &EpisodeOptions,
    settings: &TrackSettings,
    masks: MaskSource,
    json: bool,
) -> ExitCode {
    let mut rows: Vec<EpisodeAccuracy> = Vec::new();
    let total = tasks.len() as u64 * episodes;
    let bar = indicatif::ProgressBar::new(total).with_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix("tracking");
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    for &task in tasks {
        for e in 0..episodes {
            let (ep, frames) = eval::render_episode(task, seed + e, options);
            for &m in methods {
                match eval::measure(&ep, &frames, m, masks, settings) {
                    Ok((_, acc)) => {
                        if json {
                            println!("{}", serde_json::to_string(&acc).unwrap_or_default());
                        }
                        rows.push(acc);
                    }
                    Err(err) => bar.println(format!("{}: {}: {err}", ep.name(), m.name())),
                }
            }
            bar.set_message(ep.name());
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if !json {
        println!(
            "{:<11} {:<6} {:>4} {:>9} {:>9} {:>8} {:>8} {:>9} {:>8} {:>6} {:>6} {:>6}",
            "task",
            "method",
            "n",
            "centre mm",
            "rot deg",
            "ATE mm",
            "RPE mm",
            "RPE deg",
            "skipped",
            "rej",
            "gross",
            "s/ep"
        );
        for &task in tasks {
            for &m in methods {
                let r: Vec<&EpisodeAccuracy> = rows
                    .iter()
                    .filter(|r| r.task == task.name() && r.method == m.name())
                    .collect();
                if r.is_empty() {
                    continue;
                }
                let med = |f: &dyn Fn(&EpisodeAccuracy) -> f64| {
                    psi_perceive::accuracy::median(&r.iter().map(|x| f(x)).collect::<Vec<_>>())
                };
                let frames: usize = r.iter().map(|x| x.frames).sum();
                let pct = |n: usize| 100.0 * n as f64 / frames.max(1) as f64;
                println!(
                    "{:<11} {:<6} {:>4} {:>9.2} {:>9.2} {:>8.2} {:>8.2} {:>9.2} {:>7.1}% {:>5.1}% {:>6} {:>6.2}",
                    task.name(),
                    m.name(),
                    r.len(),
                    med(&|x| x.median_center_mm),
                    med(&|x| x.median_rotation_deg),
                    med(&|x| x.ate_mm),
                    med(&|x| x.rpe_translation_mm),
                    med(&|x| x.rpe_rotation_deg),
                    pct(r.iter().map(|x| x.skipped).sum()),
                    pct(r.iter().map(|x| x.rejected).sum()),
                    r.iter().filter(|x| x.gross).count(),
                    med(&|x| x.track_s),
                );
            }
        }
        let gross: Vec<String> = rows
            .iter()
            .filter(|r| r.gross)
            .map(|r| {
                format!(
                    "{} ({}, {}{})",
                    r.name,
                    r.method,
                    r.max_center_mm.round(),
                    r.hard_case
                        .as_ref()
                        .map(|h| format!(" mm, {h}"))
                        .unwrap_or(" mm".into())
                )
            })
            .collect();
        if !gross.is_empty() {
            println!("grossly wrong: {}", gross.join(", "));
        }
        println!(
            "centre, rot: per-episode medians over frames, then the median over episodes; rotation about a bottle's or can's axis is not counted."
        );
    }
    ExitCode::SUCCESS
}

fn bench(sizes: &[usize], pairs: usize, json: bool) -> ExitCode {
    use psi_perceive::accuracy::median;
    let settings = psi_perceive::gicp::GicpSettings::default();
    if !json {
        println!(
            "{:>7} {:>6} {:>11} {:>11} {:>12} {:>12} {:>6} {:>10} {:>9}",
            "points",
            "pairs",
            "outlier ms",
            "prepare ms",
            "register ms",
            "total ms",
            "iters",
            "centre mm",
            "rot deg"
        );
    }
    for &n in sizes {
        let rows = bench::run(n, pairs.max(1), &settings);
        let m =
            |f: &dyn Fn(&bench::PairTiming) -> f64| median(&rows.iter().map(f).collect::<Vec<_>>());
        let (pts, out, prep, reg, it, ce, re) = (
            m(&|r| r.points as f64),
            m(&|r| r.outlier_ms),
            m(&|r| r.prepare_ms),
            m(&|r| r.register_ms),
            m(&|r| r.iterations as f64),
            m(&|r| r.center_error_mm),
            m(&|r| r.rotation_error_deg),
        );
        let total = m(&|r| r.prepare_ms + r.register_ms);
        if json {
            println!(
                "{}",
                serde_json::json!({"points": pts, "pairs": rows.len(), "outlier_ms": out, "prepare_ms": prep, "register_ms": reg, "total_ms": total, "iterations": it, "center_error_mm": ce, "rotation_error_deg": re})
            );
        } else {
            println!(
                "{pts:>7.0} {:>6} {out:>11.2} {prep:>11.2} {reg:>12.2} {total:>12.2} {it:>6.0} {ce:>10.3} {re:>9.3}",
                rows.len()
            );
        }
    }
    if !json {
        println!(
            "medians; prepare = k-d trees and covariances of both clouds; total = prepare + register (what a lone registration costs; a tracker prepares each frame once)."
        );
    }
    ExitCode::SUCCESS
}

#[allow(clippy::too_many_arguments)]
fn track(
    dir: &std::path::Path,
    method: Method,
    base: bool,
    out: Option<std::path::PathBuf>,
    mesh: Option<std::path::PathBuf>,
    prompt: Option<Vec<u32>>,
    propagate: bool,
    tracker: TrackerArgs,
    json: bool,
) -> ExitCode {
    let folder = match psi_capture::EpisodeFolder::open(dir) {
        Ok(f) => f,
        Err(e) => return fail(2, e.to_string()),
    };
    let n = folder.info.frames as usize;
    let bar = indicatif::ProgressBar::new(n as u64).with_style(
        indicatif::ProgressStyle::with_template("reading {bar:30} {pos}/{len} frames")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut frames = Vec::with_capacity(n);
    for f in 0..n {
        match folder.read_frame(f) {
            Ok(fr) => frames.push(fr),
            Err(e) => return fail(2, e.to_string()),
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    // With a prompt the tracker grows frame 0's mask and carries it (`prompt_px`).
    if propagate {
        for f in frames.iter_mut().skip(1) {
            f.mask = None;
        }
    }
    let episode = psi_capture::assemble::Episode {
        info: folder.info.clone(),
        frames,
    };
    let config = psi_perceive::operator::TrackConfig {
        mesh,
        erode_radius: tracker.erode_radius,
        min_points: tracker.min_points,
        max_points: tracker.max_points,
        max_step_translation_m: tracker.max_step_m,
        max_step_rotation_rad: tracker.max_step_rad,
        motion_prior: tracker.motion_prior,
        prompt_px: prompt.as_ref().map(|p| [p[0], p[1]]),
        ..Default::default()
    };
    let started = std::time::Instant::now();
    let (track, trajectory) = match psi_perceive::operator::track_episode(&episode, method, &config)
    {
        Ok(t) => t,
        Err(e) => return fail(1, format!("{}: {e}", dir.display())),
    };
    let seconds = started.elapsed().as_secs_f64();
    if let Some(path) = &out {
        let mut buf = Vec::new();
        if let Err(e) = psi_perceive::output::write_tum(&track, base, &mut buf) {
            return fail(2, e.to_string());
        }
        let written = if path.as_os_str() == "-" {
            std::io::Write::write_all(&mut std::io::stdout(), &buf)
        } else {
            std::fs::write(path, &buf)
        };
        if let Err(e) = written {
            return fail(2, format!("cannot write `{}`: {e}", path.display()));
        }
    }
    if json {
        println!("{}", serde_json::to_string(&track).unwrap_or_default());
    } else if out.as_deref().is_none_or(|p| p.as_os_str() != "-") {
        use psi_msgs::FrameStatus::*;
        let c = track.center_camera_m;
        println!(
            "{}: {} frames tracked with {} in {seconds:.2} s: {} tracked, {} skipped (too few points), {} rejected jumps",
            track.name,
            track.frames.len(),
            track.method,
            track.count(Tracked),
            track.count(Skipped),
            track.count(RejectedJump)
        );
        println!(
            "u = ({:.4}, {:.4}, {:.4}) m in the camera frame{}",
            c[0],
            c[1],
            c[2],
            track
                .center_base_m
                .map(|b| format!(
                    ", ({:.4}, {:.4}, {:.4}) m in the robot base frame",
                    b[0], b[1], b[2]
                ))
                .unwrap_or_default()
        );
        println!(
            "pose graph: {} registration edges, {} dropped as inconsistent",
            track.loop_edges, track.pruned_edges
        );
        if let Some(t) = trajectory {
            println!(
                "object size {:.3} m radius × {:.3} m, {} obstacles seen in frame 0{}",
                t.object_radius_m,
                t.object_height_m,
                t.obstacles.len(),
                if t.obstacles.iter().any(|o| o.target) {
                    " (one is the target)"
                } else {
                    ""
                }
            );
        }
        if !track.flags.is_empty() {
            println!("warnings: {}", track.flags.join(", "));
        }
        if let Some(p) = &out {
            println!("wrote {}", p.display());
        }
    }
    ExitCode::SUCCESS
}
