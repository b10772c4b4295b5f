//! `psi bench import`: how fast a bag becomes episodes — reading and decoding alone (what the
//! Python `rosbags` reader does, `tests/interop/rosbags_read_bench.py`), and the whole
//! `psi demo import` with its PNG writes — in frames per second of wall time and per second
//! of CPU time (all threads), so a live stream's budget of one core can be read off.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;

#[derive(Serialize)]
struct Phase {
    /// Median wall seconds over the repeats.
    seconds: f64,
    /// Frames per wall second (median run).
    frames_per_s: f64,
    /// Frames per CPU second (user + system, every thread; median run).
    frames_per_cpu_s: f64,
}

#[derive(Serialize)]
struct ImportBench {
    bag: String,
    format: &'static str,
    frames: usize,
    width: u32,
    height: u32,
    repeat: usize,
    /// Survey (topics, stamps, pairing) and every frame decoded into RGB8 + millimetres.
    read: Phase,
    /// `psi demo import`: the read plus writing the episode folder (PNGs).
    import: Phase,
}

/// User + system CPU seconds of this process so far.
fn cpu_s() -> f64 {
    // SAFETY: getrusage writes into the struct it is given and reads nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

fn median(mut v: Vec<(f64, f64)>) -> (f64, f64) {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v[v.len() / 2]
}

fn phase(runs: Vec<(f64, f64)>, frames: usize) -> Phase {
    let (wall, cpu) = median(runs);
    Phase {
        seconds: wall,
        frames_per_s: frames as f64 / wall.max(1e-9),
        frames_per_cpu_s: frames as f64 / cpu.max(1e-9),
    }
}

pub fn run(bag: &Path, repeat: usize, dir: Option<PathBuf>, json: bool) -> ExitCode {
    match measure(bag, repeat.max(1), dir) {
        Ok(b) if json => {
            println!("{}", serde_json::to_string_pretty(&b).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Ok(b) => {
            println!(
                "{} ({}): {} frames {}×{}, median of {}",
                b.bag, b.format, b.frames, b.width, b.height, b.repeat
            );
            for (name, p) in [("read + decode", &b.read), ("import (+ PNGs)", &b.import)] {
                println!(
                    "{name:<16} {:>7.3} s  {:>7.1} frames/s  {:>7.1} frames/CPU-s",
                    p.seconds, p.frames_per_s, p.frames_per_cpu_s
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn measure(bag: &Path, repeat: usize, dir: Option<PathBuf>) -> Result<ImportBench, String> {
    let path = std::path::absolute(bag).map_err(|e| format!("{}: {e}", bag.display()))?;
    let config: psi_ros::ImportConfig =
        serde_json::from_value(serde_json::json!({ "path": path })).map_err(|e| e.to_string())?;
    let out = dir
        .unwrap_or_else(std::env::temp_dir)
        .join(format!("psi-bench-import-{}", std::process::id()));
    let (mut reads, mut imports) = (Vec::new(), Vec::new());
    let (mut frames, mut size, mut format) = (0usize, (0u32, 0u32), "");
    eprintln!("timing {} ({repeat} runs of each)…", bag.display());
    for _ in 0..repeat {
        let (t, c) = (Instant::now(), cpu_s());
        let survey = psi_ros::Survey::of(&config).map_err(|e| e.to_string())?;
        let mut n = 0usize;
        survey
            .frames(&mut |f| {
                n += 1;
                size = (f.rgbd.width, f.rgbd.height);
                std::hint::black_box(&f.rgbd);
                Ok(())
            })
            .map_err(|e| e.to_string())?;
        reads.push((t.elapsed().as_secs_f64(), cpu_s() - c));
        frames = n;
        format = survey.format().name();

        let (t, c) = (Instant::now(), cpu_s());
        let survey = psi_ros::Survey::of(&config).map_err(|e| e.to_string())?;
        psi_ros::import::import_folders(&survey, &out, &mut |_, _| {})
            .map_err(|e| e.to_string())?;
        imports.push((t.elapsed().as_secs_f64(), cpu_s() - c));
        let _ = std::fs::remove_dir_all(&out);
    }
    if frames == 0 {
        return Err(format!("{}: no paired frames to time", bag.display()));
    }
    Ok(ImportBench {
        bag: bag.display().to_string(),
        format,
        frames,
        width: size.0,
        height: size.1,
        repeat,
        read: phase(reads, frames),
        import: phase(imports, frames),
    })
}
