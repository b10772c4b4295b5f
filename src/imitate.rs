//! `psi train` and `psi predict`: the Imitate step from the command line.

/// The command line's edge: any library error, or a message, printed as `error: …`.
type CliError = Box<dyn std::error::Error>;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};
use psi_imitate::dataset::Dataset;
use psi_imitate::eval::held_out;
use psi_imitate::infer::Predictor;
use psi_imitate::net::PolicyConfig;
use psi_imitate::operator::JobConfig;
use psi_imitate::trainer::{Start, train};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// The dataset file (safetensors) that an `imitate.dataset` node wrote.
    #[arg(long, required_unless_present = "bench")]
    dataset: Option<PathBuf>,
    /// The checkpoint folder to write (policy.safetensors, checkpoint.json, loss.png).
    #[arg(long, default_value = "out/policy")]
    out: PathBuf,
    /// `task` (1000 epochs L_traj, then 500 L_grasp on the grasp head at 0.1× lr) or
    /// `pretrain` (800 L_traj, then 200 L_traj + 0.01 L_grasp).
    #[arg(long, default_value = "task", value_parser = ["task", "pretrain"])]
    schedule: String,
    /// Scale every stage's epochs (0.1 for a quick run).
    #[arg(long, default_value_t = 1.0, value_parser = crate::args::factor)]
    epochs_scale: f64,
    /// Start from this checkpoint (a pretrained policy).
    #[arg(long, conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Continue the run in this checkpoint folder where it stopped.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Train on every trajectory, also those Simulate discarded (the "no filtering" ablation).
    #[arg(long)]
    unfiltered: bool,
    /// Network input size (default 64×48; the dataset's images are resized to it).
    #[arg(long, value_parser = crate::args::image_side_usize)]
    width: Option<usize>,
    #[arg(long, value_parser = crate::args::image_side_usize)]
    height: Option<usize>,
    /// The ResNet18s' base width (default 64, the standard ResNet18; 16 for quick runs).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=512))]
    channels: Option<u16>,
    /// Embed the goal point alone, not also its offset from the first frame's object mask
    /// centroid (the default gives the network where the goal is relative to the object).
    #[arg(long)]
    absolute_goal: bool,
    /// Add a linear path from the goal features to the predicted waypoints (not the paper's;
    /// helps from a dozen demonstrations, see the README's Imitate section).
    #[arg(long)]
    goal_skip: bool,
    /// Move each training image, its mask and goal point by up to this many pixels each way,
    /// anew every epoch [default: 4; 0 = off].
    #[arg(long)]
    shift_px: Option<usize>,
    /// AdamW's learning rate [default: 1e-4, the paper's]; quick runs (`--epochs-scale 0.1`)
    /// learn the goal better at 1e-3.
    #[arg(long, value_parser = crate::args::factor)]
    lr: Option<f64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hold out the last N samples (by episode name): train on the rest, then report the
    /// held-out trajectory error beside the mean training trajectory's.
    #[arg(long, default_value_t = 0)]
    holdout: usize,
    /// Only the samples of this task (a dataset may hold several).
    #[arg(long)]
    task: Option<String>,
    /// Train on at most this many samples (after filtering and hold-out; data-scaling runs).
    #[arg(long, value_parser = crate::args::count)]
    demos: Option<usize>,
    /// `flex` (CPU, default), or `cuda` / `wgpu` in a build with `--features psi-imitate/cuda`
    /// (or `wgpu`), to train on a GPU box.
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Time training and inference at the network's input size instead of training.
    #[arg(long)]
    bench: bool,
    /// With --bench: samples per step (the paper's task sets have 35 demonstrations).
    #[arg(long, default_value_t = 35, value_parser = clap::value_parser!(u16).range(1..=4096))]
    batch: u16,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

pub fn train_command(a: TrainArgs) -> ExitCode {
    match run_train(a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run_train(a: TrainArgs) -> Result<(), CliError> {
    let op = JobConfig {
        key: "policy".into(),
        schedule: a.schedule.clone(),
        epochs_scale: a.epochs_scale,
        init: a.init.clone(),
        unfiltered: a.unfiltered,
        width: a.width,
        height: a.height,
        channels: a.channels.map(usize::from),
        absolute_goal: a.absolute_goal,
        goal_skip: a.goal_skip,
        shift_px: a.shift_px,
        lr: a.lr,
        seed: a.seed,
    };
    if a.bench {
        let cfg = op.train_config(8)?.policy;
        return Ok(bench(
            &cfg,
            usize::from(a.batch),
            &psi_imitate::device_named(&a.backend)?,
            a.json,
        )?);
    }
    let path = a.dataset.as_deref().ok_or("--dataset is required")?;
    let mut ds = Dataset::load(path).map_err(|e| e.to_string())?;
    if let Some(t) = &a.task {
        let tasks = ds.tasks();
        ds.samples.retain(|s| s.task.as_deref() == Some(t.as_str()));
        if ds.samples.is_empty() {
            return Err(format!("{}: no `{t}` samples (it has {tasks:?})", path.display()).into());
        }
    }
    let all = ds.samples.len();
    let n_test = a.holdout.min(all);
    let (train_part, test) = (
        ds.subset(&(0..all - n_test).collect::<Vec<_>>()),
        ds.subset(&(all - n_test..all).collect::<Vec<_>>()),
    );
    let mut train_set = if a.unfiltered {
        train_part.clone()
    } else {
        train_part.kept()
    };
    if let Some(d) = a.demos {
        train_set.samples.truncate(d);
    }
    if train_set.samples.is_empty() {
        return Err(format!(
            "{}: no samples to train on ({all} in the file, {n_test} held out, {} kept by Simulate)",
            path.display(),
            train_part.kept().samples.len()
        ).into());
    }
    let cfg = op.train_config(ds.anchors)?;
    let total: u64 = cfg.schedule.stages.iter().map(|s| s.epochs as u64).sum();
    let bar = if a.quiet || a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} epochs {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix(format!(
        "train ({} samples, {}×{})",
        train_set.samples.len(),
        cfg.policy.width,
        cfg.policy.height
    ));
    let start = match (&a.resume, &a.init) {
        (Some(r), _) => Start::Resume(r.clone()),
        (None, Some(i)) => Start::From(i.clone()),
        _ => Start::Fresh,
    };
    let out = a.resume.clone().unwrap_or(a.out.clone());
    let device = psi_imitate::device_named(&a.backend)?;
    let t0 = std::time::Instant::now();
    // Ctrl-C stops after the current epoch with a resumable checkpoint.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
    // Without a terminal (a log file, CI) the bar is invisible: a line every 30 s instead.
    let log_lines = !(a.quiet || a.json || std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let mut last_line = std::time::Instant::now();
    // The time left, from the full-network epochs: a grasp-head-only epoch costs next to nothing.
    let full_epochs: Vec<u64> = cfg
        .schedule
        .stages
        .iter()
        .map(|s| {
            if s.grasp_head_only {
                0
            } else {
                s.epochs as u64
            }
        })
        .collect();
    let full_total: u64 = full_epochs.iter().sum();
    let mut full_done = 0u64;
    let trained = train(&cfg, &train_set, start, Some(&out), &device, |p| {
        bar.inc(1);
        let done = bar.position();
        full_done += u64::from(full_epochs.get(p.stage).is_some_and(|&e| e > 0));
        let fmt = |v: Option<f64>| v.map(|v| format!("{v:.5}")).unwrap_or_else(|| "-".into());
        let status = format!("stage {}/{} L_traj {} L_grasp {}", p.stage + 1, p.stages, fmt(p.loss.trajectory), fmt(p.loss.grasp));
        if log_lines && last_line.elapsed() >= std::time::Duration::from_secs(30) {
            last_line = std::time::Instant::now();
            let elapsed = t0.elapsed().as_secs_f64();
            let left = elapsed / full_done.max(1) as f64 * full_total.saturating_sub(full_done) as f64;
            eprintln!("train: epoch {}/{} of stage {}/{}, {done}/{total} in all, {status}, {elapsed:.0} s elapsed, ~{left:.0} s left", p.epoch, p.epochs, p.stage + 1, p.stages);
        }
        bar.set_message(status);
        if stop.load(std::sync::atomic::Ordering::SeqCst) { std::ops::ControlFlow::Break(()) } else { std::ops::ControlFlow::Continue(()) }
    })
    .map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    if trained.info.stage < cfg.schedule.stages.len() {
        return Err(format!(
            "interrupted at stage {} epoch {}: continue with `psi train --dataset {} --resume {}`",
            trained.info.stage + 1,
            trained.info.epoch,
            path.display(),
            out.display()
        )
        .into());
    }
    let seconds = t0.elapsed().as_secs_f64();
    psi_imitate::plot::loss_curve(&trained.info.history, &out.join("loss.png"))?;
    let last = |f: fn(&psi_imitate::train::EpochLoss) -> Option<f64>| {
        trained.info.history.iter().rev().find_map(f)
    };
    let predictor = Predictor::new(trained.policy, trained.info.clone())?;
    let report = if test.samples.is_empty() {
        None
    } else {
        Some(held_out(&predictor, &train_set, &test)?)
    };
    if a.json {
        let v = serde_json::json!({
            "checkpoint": out, "samples": train_set.samples.len(), "seconds": seconds, "stage_seconds": trained.stage_seconds,
            "final_trajectory_loss": last(|l| l.trajectory), "final_grasp_loss": last(|l| l.grasp),
            "dataset_digest": trained.info.dataset_digest, "held_out": report,
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "trained on {} samples of {} in {seconds:.1} s (stages: {}); checkpoint {}",
        train_set.samples.len(),
        path.display(),
        trained
            .stage_seconds
            .iter()
            .map(|s| format!("{s:.1} s"))
            .collect::<Vec<_>>()
            .join(", "),
        out.display()
    );
    println!(
        "final L_traj {:.6}, L_grasp {}; loss curve {}",
        last(|l| l.trajectory).unwrap_or(f64::NAN),
        last(|l| l.grasp)
            .map(|v| format!("{v:.4}"))
            .unwrap_or("-".into()),
        out.join("loss.png").display()
    );
    if let Some(r) = report {
        println!(
            "held out ({} samples)        translation    rotation    MSE",
            r.samples
        );
        println!(
            "  policy                      {:>8.1} mm  {:>7.2}°  {:.6}",
            r.policy.translation_m * 1e3,
            r.policy.rotation_deg,
            r.policy.mse
        );
        println!(
            "  mean training trajectory    {:>8.1} mm  {:>7.2}°  {:.6}",
            r.mean_trajectory.translation_m * 1e3,
            r.mean_trajectory.rotation_deg,
            r.mean_trajectory.mse
        );
        println!(
            "  grasp labels predicted right: {:.0}%",
            r.grasp_accuracy * 100.0
        );
    }
    Ok(())
}

fn bench(
    cfg: &PolicyConfig,
    batch: usize,
    device: &psi_imitate::Device,
    json: bool,
) -> Result<(), String> {
    let b = psi_imitate::bench::run(cfg, batch, 3, device);
    if json {
        println!("{}", serde_json::to_string(&b).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!(
        "PSI policy, {}×{} input, batch {}, {} threads (flex CPU backend)",
        b.width, b.height, b.batch, b.threads
    );
    println!(
        "  train step (forward + backward + AdamW)  {:>9.1} ms   {:.1} samples/s",
        b.train_step_ms, b.train_samples_per_s
    );
    println!(
        "  frozen-stage feature cache               {:>9.1} ms   (once per stage)",
        b.frozen_features_ms
    );
    println!(
        "  grasp-head epoch on cached features      {:>9.2} ms",
        b.head_epoch_ms
    );
    println!(
        "  inference, one observation, one core     {:>9.1} ms   (through burn: {:.1} ms)",
        b.inference_ms, b.inference_burn_ms
    );
    println!(
        "  task schedule (1000 + 500 epochs, {} demos): {:.0} s estimated",
        b.batch, b.task_schedule_s
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct PredictArgs {
    /// The checkpoint folder (or its policy.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// An episode folder: its first frame, frame 0's mask and the goal point are the input.
    episode: PathBuf,
    /// The goal point in pixels (default: the episode's).
    #[arg(long, value_delimiter = ',', num_args = 2, value_names = ["U", "V"])]
    goal: Option<Vec<f32>>,
    /// `flex` (CPU), `cuda` or `wgpu` (a build with `--features cuda` / `wgpu`).
    #[arg(long, default_value = "flex")]
    backend: String,
    #[arg(long)]
    json: bool,
}

pub fn predict_command(a: PredictArgs) -> ExitCode {
    match predict(
        &a.checkpoint,
        &a.episode,
        a.goal.as_deref(),
        &a.backend,
        a.json,
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn predict(
    checkpoint: &Path,
    episode: &Path,
    goal: Option<&[f32]>,
    backend: &str,
    json: bool,
) -> Result<(), CliError> {
    let device = psi_imitate::device_named(backend).map_err(|e| e.to_string())?;
    let predictor = Predictor::load_on(checkpoint, device).map_err(|e| e.to_string())?;
    let folder = psi_capture::EpisodeFolder::open(episode).map_err(|e| e.to_string())?;
    let frame = folder.read_frame(0).map_err(|e| e.to_string())?;
    let info = &folder.info;
    let mask = frame
        .mask
        .as_deref()
        .ok_or_else(|| format!("{}: frame 0 has no object mask", episode.display()))?;
    let goal = match goal {
        Some(g) => [g[0], g[1]],
        None => info
            .goal_point_px
            .map(|g| [g[0] as f32, g[1] as f32])
            .ok_or_else(|| {
                format!(
                    "{}: no goal point in psi.json; give --goal U,V",
                    episode.display()
                )
            })?,
    };
    let t = std::time::Instant::now();
    let p = predictor.predict(
        &frame.color,
        mask,
        info.camera.width,
        info.camera.height,
        goal,
    )?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    if json {
        println!(
            "{}",
            serde_json::json!({"episode": info.name, "waypoints": p.waypoints, "grasp_probabilities": p.grasp_probabilities, "inference_ms": ms})
        );
        return Ok(());
    }
    println!(
        "{} ({}): predicted in {ms:.1} ms",
        info.name,
        info.task.as_deref().unwrap_or("-")
    );
    println!("  waypoint   rotation vector (rad)        translation (m, base axes, from u)");
    for (i, w) in p.waypoints.iter().enumerate() {
        println!(
            "  {:>2}        {:>7.3} {:>7.3} {:>7.3}      {:>7.3} {:>7.3} {:>7.3}",
            i + 1,
            w[0],
            w[1],
            w[2],
            w[3],
            w[4],
            w[5]
        );
    }
    let best = p
        .grasp_probabilities
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| k)
        .unwrap_or(0);
    println!(
        "  anchor grasp probabilities: {} (best: anchor {best})",
        p.grasp_probabilities
            .iter()
            .map(|v| format!("{v:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    Ok(())
}
