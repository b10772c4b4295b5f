//! Recording, replay and inspection through the `psi` binary, as a user runs them.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::text;

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .output()
        .unwrap()
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `configs/tracks.yaml` with its report written into `dir` (as `--set` overrides): the
/// graph and the overrides, five arguments to splice after `run` or `--graph`.
fn laptop_graph(dir: &Path) -> [String; 5] {
    [
        root().join("configs/tracks.yaml").display().to_string(),
        "--set".into(),
        format!("report.config.out={}", dir.join("report.json").display()),
        "--set".into(),
        // stdout carries only psi's JSON.
        "report.config.print=false".into(),
    ]
}

fn inspect_json(file: &Path) -> serde_json::Value {
    let out = psi(&["inspect", file.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn record_then_inspect_counts_every_stream() {
    let dir = tempfile::tempdir().unwrap();
    let g = laptop_graph(dir.path());
    let rec = dir.path().join("run.mcap");
    let out = psi(&[
        "run",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "-q",
        "--json",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let i = inspect_json(&rec);
    assert_eq!(i["cut_short"], false);
    let channels = i["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 2);
    for c in channels {
        let stream = c["stream"].as_str().unwrap();
        assert_eq!(c["topic"], format!("psi/psi-tracks/{stream}"));
        assert_eq!(c["schema"], "psi.msgs.PositionTrack");
        assert_eq!(c["schema_encoding"], "jsonschema");
        let sent = report["streams"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["stream"] == stream)
            .unwrap();
        assert_eq!(c["messages"], sent["messages"], "{stream}");
        assert_eq!(c["bytes"], sent["bytes"], "{stream}");
    }
    // The human table says the same.
    let table = psi(&["inspect", rec.to_str().unwrap()]);
    assert!(
        text(&table.stdout).contains("psi/psi-tracks/smooth/tracks"),
        "{}",
        text(&table.stdout)
    );
}

#[test]
fn record_topics_selects_streams() {
    let dir = tempfile::tempdir().unwrap();
    let g = laptop_graph(dir.path());
    let rec = dir.path().join("demos.mcap");
    let out = psi(&[
        "run",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "-q",
        "--record",
        rec.to_str().unwrap(),
        "--record-topics",
        "demos/*",
        "--compression",
        "zstd",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let i = inspect_json(&rec);
    let topics: Vec<&str> = i["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert_eq!(topics, ["psi/psi-tracks/demos/tracks"]);
    let out = psi(&[
        "run",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "-q",
        "--record",
        rec.to_str().unwrap(),
        "--record-topics",
        "nothing/*",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("no stream of graph `psi-tracks` matches nothing/*"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn replay_into_the_same_graph_reproduces_the_downstream_output_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let g = laptop_graph(dir.path());
    let rec = dir.path().join("run.mcap");
    let report = dir.path().join("report.json");
    let out = psi(&[
        "run",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "-q",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let original = std::fs::read(&report).unwrap();
    std::fs::remove_file(&report).unwrap();
    // The source's stream replaces the source; smoothing and the report run again.
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "--topics",
        "demos/*",
        "--rate",
        "max",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let nodes = run["nodes"].as_array().unwrap();
    let op = |id: &str| {
        nodes
            .iter()
            .find(|n| n["node"] == id)
            .map(|n| n["operator"].as_str().unwrap().to_string())
    };
    assert_eq!(op("demos").as_deref(), Some("replay.mcap"));
    assert_eq!(op("smooth").as_deref(), Some("demo.smooth"));
    assert_eq!(
        std::fs::read(&report).unwrap(),
        original,
        "downstream output identical"
    );
    // At the recorded rate too (the tracks were produced in a few ms).
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "--topics",
        "demos/*",
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(std::fs::read(&report).unwrap(), original);
}

#[test]
fn replay_refuses_a_recording_that_does_not_fit_the_graph() {
    let dir = tempfile::tempdir().unwrap();
    let g = laptop_graph(dir.path());
    let rec = dir.path().join("run.mcap");
    assert!(
        psi(&[
            "run",
            &g[0],
            &g[1],
            &g[2],
            &g[3],
            &g[4],
            "-q",
            "--record",
            rec.to_str().unwrap()
        ])
        .status
        .success()
    );
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "--topics",
        "nothing/*",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("no recorded stream matching nothing/*"),
        "{}",
        text(&out.stderr)
    );
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "--rate",
        "fast",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("not a rate"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn garbage_and_missing_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not a recording").unwrap();
    for args in [
        vec!["inspect", junk.to_str().unwrap()],
        vec![
            "replay",
            junk.to_str().unwrap(),
            "--graph",
            "configs/tracks.yaml",
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_psi"))
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            text(&out.stderr).contains("is not an MCAP file"),
            "{}",
            text(&out.stderr)
        );
        assert!(!text(&out.stderr).contains("panicked"));
    }
    let out = psi(&["inspect", dir.path().join("nope.mcap").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("nope.mcap"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_recorder_killed_mid_run_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("slow.yaml");
    // 1 message every 2 ms for far longer than the test waits; chunks close every 0.2 s.
    let rec = dir.path().join("killed.mcap");
    std::fs::write(
        &g,
        format!(
            "name: slow\nnodes:\n  - {{id: src, operator: bench.source, config: {{size: 256, count: 100000, interval_us: 2000, numbered: true}}}}\n  - {{id: rec, operator: record.mcap, config: {{path: {}, flush_s: 0.2}}, inputs: {{in: [src/out]}}}}\n",
            rec.display()
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(["run", g.to_str().unwrap(), "-q"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    child.kill().unwrap(); // SIGKILL: no destructor runs
    child.wait().unwrap();
    let out = psi(&["inspect", rec.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("was cut short"),
        "{}",
        text(&out.stderr)
    );
    let i: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(i["cut_short"], true);
    let n = i["messages"].as_u64().unwrap();
    assert!(
        n >= 100 && i["chunks"].as_u64().unwrap() >= 2,
        "recovered {n} messages: {i}"
    );
    // Replaying it feeds a graph every recovered message, numbered 0, 1, 2, … without gaps.
    let out_json = dir.path().join("sink.json");
    let g2 = dir.path().join("replay.yaml");
    std::fs::write(
        &g2,
        format!(
            "name: slow\nnodes:\n  - {{id: src, operator: bench.source, config: {{size: 256, count: 100000, interval_us: 2000, numbered: true}}}}\n  - {{id: sink, operator: bench.sink, config: {{slot: s, out: {}}}, inputs: {{in: src/out}}}}\n",
            out_json.display()
        ),
    )
    .unwrap();
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        g2.to_str().unwrap(),
        "--rate",
        "max",
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sink: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out_json).unwrap()).unwrap();
    assert_eq!(sink["count"].as_u64(), Some(n));
    let numbers: Vec<u64> = sink["numbers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(numbers, (0..n).collect::<Vec<_>>());
}

#[test]
fn the_sample_recording_replays_into_the_laptop_graph() {
    let dir = tempfile::tempdir().unwrap();
    let g = laptop_graph(dir.path());
    let sample = root().join("recordings/laptop-tracks.mcap");
    let i = inspect_json(&sample);
    assert_eq!(i["messages"], 16);
    assert_eq!(i["cut_short"], false);
    let out = psi(&[
        "replay",
        sample.to_str().unwrap(),
        "--graph",
        &g[0],
        &g[1],
        &g[2],
        &g[3],
        &g[4],
        "--rate",
        "max",
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let from_sample = std::fs::read(dir.path().join("report.json")).unwrap();
    // The same as a live run of the graph (same seed): the sample holds the source's bytes.
    let out = psi(&["run", &g[0], &g[1], &g[2], &g[3], &g[4], "-q"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(dir.path().join("report.json")).unwrap(),
        from_sample
    );
}

/// The laptop graph split over two machines on zenoh (`capture`: the source; `robot`: the
/// rest, the smoother a distributed pool of `workers`), its report written into `dir`.
fn split_laptop_graph(dir: &Path, workers: usize) -> PathBuf {
    let report = dir.join("report.json");
    let g = dir.join(format!("split-{workers}.yaml"));
    std::fs::write(
        &g,
        format!(
            "name: psi-laptop\ntransport: zenoh\nzenoh: {{namespace: psi, peer_timeout_s: 20}}\nnodes:\n  - {{id: demos, operator: demo.tracks, machine: capture, config: {{episodes: 16, frames: 150, noise_m: 0.004, outlier_rate: 0.03, seed: 7}}}}\n  - {{id: smooth, operator: demo.smooth, machine: robot, workers: {workers}, inputs: {{tracks: demos/tracks}}}}\n  - {{id: report, operator: demo.report, machine: robot, config: {{out: {}, print: false}}, inputs: {{observed: demos/tracks, smoothed: {{from: smooth/tracks, queue: 8}}}}}}\n",
            report.display()
        ),
    )
    .unwrap();
    g
}

fn spawn_psi(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The report of the in-process laptop graph (same seed), for comparison.
fn inproc_report(dir: &Path) -> Vec<u8> {
    let d = dir.join("inproc");
    std::fs::create_dir_all(&d).unwrap();
    let g = laptop_graph(&d);
    assert!(
        psi(&["run", &g[0], &g[1], &g[2], &g[3], &g[4], "-q"])
            .status
            .success()
    );
    std::fs::read(d.join("report.json")).unwrap()
}

#[test]
fn replay_without_a_graph_feeds_the_graphs_own_processes_over_zenoh() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let expected = inproc_report(dir.path());
    let g = split_laptop_graph(dir.path(), 1);
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let robot = spawn_psi(&[
        "run",
        g.to_str().unwrap(),
        "-q",
        "--machine",
        "robot",
        "--listen",
        &ep,
    ]);
    let sample = root().join("recordings/laptop-tracks.mcap");
    let replay = spawn_psi(&[
        "replay",
        sample.to_str().unwrap(),
        "--connect",
        &ep,
        "--json",
    ]);
    let r = common::finish(replay, Duration::from_secs(60));
    assert!(r.status.success(), "{}", text(&r.stderr));
    let published: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(published["streams"]["psi/psi-laptop/demos/tracks"], 16);
    let out = common::finish(robot, Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(dir.path().join("report.json")).unwrap(),
        expected
    );
}

#[test]
fn replay_without_a_graph_says_when_nobody_subscribes() {
    let sample = root().join("recordings/laptop-tracks.mcap");
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let out = psi(&[
        "replay",
        sample.to_str().unwrap(),
        "--listen",
        &ep,
        "--wait",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("nobody subscribed within 1 s to: psi/psi-laptop/demos/tracks"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn replay_on_one_machine_of_a_split_graph_feeds_its_distributed_pool() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let expected = inproc_report(dir.path());
    let g = split_laptop_graph(dir.path(), 2);
    let sample = root().join("recordings/laptop-tracks.mcap");
    // Live first (a consumer on the pool's machine reads the pool's results), then replayed.
    for live in [true, false] {
        let _ = std::fs::remove_file(dir.path().join("report.json"));
        let ep = format!("tcp/127.0.0.1:{}", common::free_port());
        let robot = spawn_psi(&[
            "run",
            g.to_str().unwrap(),
            "-q",
            "--machine",
            "robot",
            "--listen",
            &ep,
        ]);
        let capture = if live {
            spawn_psi(&[
                "run",
                g.to_str().unwrap(),
                "-q",
                "--machine",
                "capture",
                "--connect",
                &ep,
            ])
        } else {
            spawn_psi(&[
                "replay",
                sample.to_str().unwrap(),
                "--graph",
                g.to_str().unwrap(),
                "--machine",
                "capture",
                "--connect",
                &ep,
                "-q",
            ])
        };
        let c = common::finish(capture, Duration::from_secs(60));
        assert!(c.status.success(), "live {live}: {}", text(&c.stderr));
        let r = common::finish(robot, Duration::from_secs(60));
        assert!(r.status.success(), "live {live}: {}", text(&r.stderr));
        assert_eq!(
            std::fs::read(dir.path().join("report.json")).unwrap(),
            expected,
            "live {live}"
        );
    }
}

#[test]
fn a_distributed_pool_fed_by_a_graph_less_replay_fails_clearly_instead_of_waiting() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let g = split_laptop_graph(dir.path(), 2);
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let robot = spawn_psi(&[
        "run",
        g.to_str().unwrap(),
        "-q",
        "--machine",
        "robot",
        "--listen",
        &ep,
        "--peer-timeout",
        "3",
    ]);
    let sample = root().join("recordings/laptop-tracks.mcap");
    let r = common::finish(
        spawn_psi(&["replay", sample.to_str().unwrap(), "--connect", &ep]),
        Duration::from_secs(60),
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    let out = common::finish(robot, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("work pool `smooth`: its coordinator (in the process of `demos` on machine `capture`) has not answered for 3 s"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn replay_start_and_end_select_a_time_window() {
    let dir = tempfile::tempdir().unwrap();
    // 200 numbered messages 2 ms apart: 0.4 s of recording.
    let g = dir.path().join("paced.yaml");
    let out_json = dir.path().join("sink.json");
    std::fs::write(
        &g,
        format!(
            "name: paced\nnodes:\n  - {{id: src, operator: bench.source, config: {{size: 64, count: 200, interval_us: 2000, numbered: true}}}}\n  - {{id: sink, operator: bench.sink, config: {{slot: s, out: {}}}, inputs: {{in: src/out}}}}\n",
            out_json.display()
        ),
    )
    .unwrap();
    let rec = dir.path().join("paced.mcap");
    let out = psi(&[
        "run",
        g.to_str().unwrap(),
        "-q",
        "--record",
        rec.to_str().unwrap(),
        "--record-topics",
        "src/*",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        g.to_str().unwrap(),
        "--start",
        "0.1",
        "--end",
        "0.2",
        "--rate",
        "max",
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sink: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out_json).unwrap()).unwrap();
    let numbers: Vec<u64> = sink["numbers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    // About messages 50..100 (the source's pacing jitters by a message or two), contiguous.
    assert!(
        numbers.len() >= 40 && numbers.len() <= 60,
        "{} messages: {numbers:?}",
        numbers.len()
    );
    assert!((40..=60).contains(&numbers[0]), "{numbers:?}");
    assert!(
        numbers.windows(2).all(|w| w[1] == w[0] + 1),
        "contiguous: {numbers:?}"
    );
    // The same window at the recorded rate delivers the same messages.
    let out = psi(&[
        "replay",
        rec.to_str().unwrap(),
        "--graph",
        g.to_str().unwrap(),
        "--start",
        "0.1",
        "--end",
        "0.2",
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let paced: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out_json).unwrap()).unwrap();
    assert_eq!(paced["numbers"], sink["numbers"]);
}
