//! End-to-end tests: the `psi` binary, driven as a user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("NO_COLOR", "1")
        .output()
        .expect("psi runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// miette wraps long messages and draws boxes; compare on words only.
fn flatten(s: &str) -> String {
    s.replace(['│', '·'], " ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn check_reports_every_problem_of_every_bad_graph_with_its_location() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("configs/bad"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    assert!(files.len() >= 9, "the bad-graph collection is there");
    for file in files {
        let rel = file.strip_prefix(root()).unwrap().display().to_string();
        let source = std::fs::read_to_string(&file).unwrap();
        let expected: Vec<(&str, &str)> = source
            .lines()
            .filter_map(|l| l.strip_prefix("# expect: "))
            .map(|l| l.split_once(' ').unwrap())
            .collect();
        assert!(!expected.is_empty(), "{rel} declares what it expects");
        let out = psi(&["check", &rel]);
        assert_eq!(out.status.code(), Some(2), "{rel} is refused");
        let stderr = text(&out.stderr);
        let flat = flatten(&stderr);
        for (loc, what) in &expected {
            assert!(
                stderr.contains(&format!("{rel}:{loc}]")),
                "{rel}: no problem reported at {loc}\n{stderr}"
            );
            assert!(
                flat.contains(what),
                "{rel}: `{what}` not reported\n{stderr}"
            );
        }
        let n = expected.len();
        let summary = format!("{rel}: {n} problem{} found", if n == 1 { "" } else { "s" });
        assert!(
            stderr.contains(&summary),
            "{rel}: expected exactly {n} problems\n{stderr}"
        );
    }
}

#[test]
fn check_accepts_the_shipped_graphs() {
    for entry in std::fs::read_dir(root().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            let rel = path.strip_prefix(root()).unwrap().display().to_string();
            let out = psi(&["check", &rel]);
            assert!(out.status.success(), "{rel}: {}", text(&out.stderr));
            assert!(text(&out.stdout).contains("is valid"));
        }
    }
    let out = psi(&["check", "configs/tracks.yaml", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["nodes"][1]["workers"], 2);
    assert_eq!(v["nodes"][2]["inputs"][1]["queue"], 8);
}

#[test]
fn check_names_a_missing_file() {
    let out = psi(&["check", "configs/no-such-graph.yaml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("configs/no-such-graph.yaml"));
}

/// `configs/tracks.yaml` with its report written to `out` and the given seed: the graph and
/// its `--set` overrides, to follow `psi run`.
fn tracks_graph(seed: u64, out: &Path) -> Vec<String> {
    vec![
        "configs/tracks.yaml".into(),
        "--set".into(),
        format!("demos.config.seed={seed}"),
        "--set".into(),
        format!("report.config.out={}", out.display()),
    ]
}

/// `psi run` with `graph` (from [`tracks_graph`]) and `extra` arguments.
fn run(graph: &[String], extra: &[&str]) -> Output {
    let mut args = vec!["run"];
    args.extend(graph.iter().map(String::as_str));
    args.extend(extra);
    psi(&args)
}

#[test]
fn run_does_real_work_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let report = |seed: u64, name: &str| {
        let out = dir.path().join(name);
        let run = run(&tracks_graph(seed, &out), &["--quiet"]);
        assert!(run.status.success(), "{}", text(&run.stderr));
        let stderr = text(&run.stderr);
        assert!(
            stderr.contains("demos/tracks") && stderr.contains("smooth/tracks"),
            "stream table\n{stderr}"
        );
        std::fs::read_to_string(out).unwrap()
    };
    let a = report(7, "a.json");
    let b = report(7, "b.json");
    let c = report(8, "c.json");
    assert_eq!(
        a, b,
        "same graph and seed, same result (the smoother is a pool of two)"
    );
    assert_ne!(a, c, "another seed, other demonstrations");
    let v: serde_json::Value = serde_json::from_str(&a).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 16);
    assert_eq!(v["incomplete"], 0);
    let (raw, smoothed) = (
        v["mean_observed_rmse_mm"].as_f64().unwrap(),
        v["mean_smoothed_rmse_mm"].as_f64().unwrap(),
    );
    assert!(
        smoothed < raw / 2.0,
        "smoothing removes most of the error: {raw} → {smoothed}"
    );
}

#[test]
fn run_json_reports_streams_and_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let run = run(&tracks_graph(7, &out), &["--json", "--quiet"]);
    assert!(run.status.success());
    let stdout = text(&run.stdout);
    let json_start = stdout.find("{\n").unwrap();
    let v: serde_json::Value = serde_json::from_str(&stdout[json_start..]).unwrap();
    let streams = v["streams"].as_array().unwrap();
    let tracks = streams
        .iter()
        .find(|s| s["stream"] == "demos/tracks")
        .unwrap();
    assert_eq!(tracks["messages"], 16);
    assert_eq!(tracks["drops"], 0);
    let smooth = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["node"] == "smooth")
        .unwrap();
    assert_eq!(
        smooth["received_per_worker"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum::<u64>(),
        16
    );
}

#[test]
fn a_failing_node_fails_the_run_and_is_named() {
    let dir = tempfile::tempdir().unwrap();
    // The report cannot be written: its folder is a file.
    let blocker = dir.path().join("not-a-dir");
    std::fs::write(&blocker, "").unwrap();
    let run = run(&tracks_graph(7, &blocker.join("r.json")), &["--quiet"]);
    assert_eq!(run.status.code(), Some(1));
    let stderr = text(&run.stderr);
    assert!(
        stderr.contains("node `report` failed while finishing"),
        "{stderr}"
    );
    assert!(
        stderr.contains("demos/tracks"),
        "the statistics of what ran are still printed\n{stderr}"
    );
}

#[test]
fn graph_prints_dot_and_mermaid() {
    let dot = text(&psi(&["graph", "configs/tracks.yaml"]).stdout);
    assert!(dot.starts_with("digraph \"psi-tracks\""));
    assert!(
        dot.contains("\"demos\" -> \"smooth\"") && dot.contains("\"smooth\" -> \"report\""),
        "{dot}"
    );
    let mermaid = text(&psi(&["graph", "configs/tracks.yaml", "--format", "mermaid"]).stdout);
    assert!(
        mermaid.starts_with("flowchart LR")
            && mermaid.contains("demos -->|tracks → tracks| smooth"),
        "{mermaid}"
    );
}

#[test]
fn operators_lists_and_describes() {
    let list = text(&psi(&["operators"]).stdout);
    for name in [
        "demo.tracks",
        "demo.smooth",
        "demo.report",
        "bench.source",
        "bench.sink",
    ] {
        assert!(list.contains(name), "{name} listed");
    }
    let one = text(&psi(&["operators", "demo.report"]).stdout);
    assert!(one.contains("input  observed") && one.contains("psi.msgs.PositionTrack"));
    let bad = psi(&["operators", "demo.smoth"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("did you mean `demo.smooth`"));
}

#[test]
fn bench_dataflow_prints_a_row_per_size() {
    let out = psi(&[
        "bench",
        "dataflow",
        "--count",
        "2000",
        "--latency-count",
        "500",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(
        rows.iter()
            .map(|r| r["size"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        vec![64, 65536, 1228800]
    );
    for r in rows {
        assert!(
            r["msgs_per_s"].as_f64().unwrap() > 0.0
                && r["p99_us"].as_f64().unwrap() >= r["p50_us"].as_f64().unwrap()
        );
    }
}

#[test]
fn run_names_the_machines_when_asked_for_one_that_has_no_nodes() {
    let out = psi(&["run", "configs/tracks-lab.yaml", "--machine", "toaster"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("its machines: capture-host, robot-pc, sim-worker"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_reader_that_goes_away_ends_psi_quietly_not_with_a_panic() {
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(["operators"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("psi runs");
    // Close the reading end before psi prints (as `psi … | head -0` would).
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("psi ends");
    let err = text(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        // Killed by SIGPIPE (13), like any Unix tool, or done before the pipe closed.
        assert!(
            out.status.signal() == Some(13) || out.status.success(),
            "{:?}",
            out.status
        );
    }
}

#[test]
fn set_overrides_a_value_and_a_bad_override_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let o = run(
        &tracks_graph(3, &out),
        &[
            "--quiet",
            "--set",
            "demos.config.episodes=2",
            "--set",
            "smooth.workers=1",
        ],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(
        report["episodes"].as_array().map(Vec::len),
        Some(2),
        "{report}"
    );

    // A value of the wrong type, a node that does not exist, a key the operator lacks, a
    // malformed override: exit 2, the override named.
    for (set, says) in [
        (
            "demos.config.episodes=many",
            "--set demos.config.episodes=many",
        ),
        ("demo.config.episodes=2", "did you mean `demos`"),
        ("demos.config.episode=2", "--set demos.config.episode=2"),
        ("demos.config.episodes", "path=value"),
    ] {
        let o = psi(&["check", "configs/tracks.yaml", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}");
        let e = flatten(&text(&o.stderr));
        assert!(e.contains(says), "{set}: {e}");
    }
}

#[test]
fn relative_paths_in_a_graph_resolve_against_its_folder() {
    // A graph in a folder of its own, run from elsewhere: its `out` lands beside it.
    let dir = tempfile::tempdir().unwrap();
    let graphs = dir.path().join("graphs");
    std::fs::create_dir(&graphs).unwrap();
    std::fs::write(
        graphs.join("g.yaml"),
        "name: g\nnodes:\n  - {id: demos, operator: demo.tracks, config: {episodes: 1, frames: 10}}\n  - {id: report, operator: demo.report, config: {out: ../reports/r.json, print: false}, inputs: {observed: demos/tracks, smoothed: demos/tracks}}\n",
    )
    .unwrap();
    let o = psi(&["run", graphs.join("g.yaml").to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(dir.path().join("reports/r.json").exists());
    assert!(!root().join("../reports/r.json").exists());
}

#[test]
fn logs_written_to_a_pipe_carry_no_colour_codes() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(["run", "configs/tracks.yaml", "--set"])
        .arg(format!(
            "report.config.out={}",
            dir.path().join("r.json").display()
        ))
        .current_dir(root())
        .env_remove("NO_COLOR")
        .env("PSI_LOG", "info")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let e = text(&o.stderr);
    assert!(!e.is_empty(), "the run logs something");
    assert!(!e.contains('\x1b'), "escape codes in a piped log: {e:?}");
}

#[test]
fn operators_describes_every_config_key_with_its_type_and_default() {
    let o = psi(&["operators", "record.mcap"]);
    assert!(o.status.success());
    let out = text(&o.stdout);
    for key in ["path", "compression", "chunk_size", "crcs", "flush_s"] {
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with(&format!("config {key} "))),
            "no `{key}` in\n{out}"
        );
    }
    assert!(out.contains("none | lz4 | zstd"), "{out}");
    assert!(out.contains("(required)"), "`path` is required: {out}");
    // Defaults as a user would write them (f32 settings not widened to 17 digits).
    let o = psi(&["operators", "capture.synthetic"]);
    let out = text(&o.stdout);
    let hard = out
        .lines()
        .find(|l| l.contains("config hard_rate"))
        .unwrap();
    assert!(hard.contains("= 0.08 "), "{hard}");
    assert!(
        out.contains("list of pick-place | pour | stir | draw"),
        "{out}"
    );
    // Every registered operator lists its config (or says it has none).
    let list = text(&psi(&["operators"]).stdout);
    for name in list.lines().filter_map(|l| l.split_whitespace().next()) {
        let o = psi(&["operators", name]);
        assert!(o.status.success(), "{name}");
        assert!(
            text(&o.stdout).contains("  config"),
            "{name} lists no config"
        );
    }
}
