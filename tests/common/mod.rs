//! Helpers shared by the end-to-end tests: free loopback ports, bounded waits on the `psi`
//! processes a test starts (killed by pid if they overstay).
#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Wait at most `limit` for `child`; one still running then is killed (it is ours) and its
/// output returned with a failed status.
pub fn finish(mut child: Child, limit: Duration) -> Output {
    let t = Instant::now();
    while t.elapsed() < limit {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().unwrap()
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Multi-process tests of one file take turns: on a 2-core machine, several runs of three or
/// four processes at once would only measure the scheduler.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}

/// `--set` overrides that make configs/laptop.yaml (or configs/lab.yaml, node for node the
/// same) a tenth of its size, writing its report to `out`, with `seed` for the demonstrations
/// (and the policies' initial weights).
pub fn small_laptop(out: &Path, seed: u64) -> Vec<String> {
    let out = out.display();
    let mut set = vec![
        // 320×240 frames: a quarter of the rendering and tracking.
        "capture.config.episodes=5".to_string(),
        format!("capture.config.seed={seed}"),
        "capture.config.width=320".into(),
        "capture.config.height=240".into(),
        "icp.config.min_points=60".into(),
        "model.config.min_points=60".into(),
        "clips.config.episodes=4".into(),
        format!("report.config.out={out}"),
        format!("pretrain.config.out={out}/policies"),
        format!("train.config.out={out}/policies"),
        "evaluate.config.holdout=2".into(),
        "evaluate.config.scaling.demos=[1, 2]".into(),
        "evaluate.config.training.width=32".into(),
        "evaluate.config.training.height=24".into(),
        "evaluate.config.training.channels=8".into(),
        "evaluate.config.training.epochs_scale=0.02".into(),
        format!("evaluate.config.training.seed={seed}"),
        // The pretrained network is the task policies' (width, height, channels, seed).
        "pretrain-job.config.width=32".into(),
        "pretrain-job.config.height=24".into(),
        "pretrain-job.config.channels=8".into(),
        format!("pretrain-job.config.seed={seed}"),
        "pretrain-job.config.epochs_scale=0.02".into(),
    ];
    for data in ["icp", "model", "panda", "gen3", "ur5e", "oracle", "clips"] {
        set.push(format!(
            "data-{data}.config.path={out}/datasets/{data}.safetensors"
        ));
    }
    set.into_iter()
        .flat_map(|s| ["--set".to_string(), s])
        .collect()
}

/// A Python that can `import` every module of `modules` (comma-separated), or `None` (the test
/// then skips, saying so and what to install: `pip`). `PSI_PYTHON` names it (`python3`
/// otherwise); with `PSI_REQUIRE_INTEROP` set, as `.ci/run` sets it, a missing module fails the
/// test instead of skipping it.
pub fn python_with(modules: &str, pip: &str) -> Option<String> {
    let py = std::env::var("PSI_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    assert!(
        std::env::var_os("PSI_REQUIRE_INTEROP").is_none(),
        "PSI_REQUIRE_INTEROP is set but `{py}` cannot import {modules} (pip install {pip})"
    );
    eprintln!("skipping: `{py}` cannot import {modules} (pip install {pip}, or run .ci/run)");
    None
}

/// A Python with `eclipse-zenoh` (see [`python_with`]).
pub fn python_zenoh() -> Option<String> {
    python_with("zenoh", "eclipse-zenoh==1.10.2")
}
