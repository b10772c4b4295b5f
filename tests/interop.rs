//! Interoperability with real clients: the Python `eclipse-zenoh` client takes part in a psi
//! graph as one of its nodes and reads a stream.
//!
//! Needs Python with `eclipse-zenoh` (`.ci/run` installs it in a venv and sets `PSI_PYTHON`
//! and `PSI_REQUIRE_INTEROP=1`, so in CI the test cannot be skipped).

mod common;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `episodes` tracks of `frames` frames from a psi producer to the Python reader (as the
/// graph's `viewer` node) and returns the reader's summary.
fn read_from_python(py: &str, episodes: usize, frames: usize) -> serde_json::Value {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("g.yaml");
    std::fs::write(
        &graph,
        format!("name: interop\ntransport: zenoh\nzenoh: {{namespace: psi/test-interop, peer_timeout_s: 20}}\nnodes:\n  - {{id: demos, operator: demo.tracks, machine: capture, config: {{episodes: {episodes}, frames: {frames}}}}}\n  - id: viewer\n    operator: demo.report\n    machine: python\n    inputs: {{observed: demos/tracks, smoothed: demos/tracks}}\n"),
    )
    .unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut reader = Command::new(py)
        .arg(root.join("tests/interop/zenoh_reader.py"))
        .args([
            &ep,
            "psi/test-interop",
            "interop",
            "demos",
            "tracks",
            "viewer",
            "observed",
            "smoothed",
            &episodes.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(reader.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let psi = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--machine",
            "capture",
            "--connect",
            &ep,
        ])
        .output()
        .unwrap();
    assert!(
        psi.status.success(),
        "{}",
        String::from_utf8_lossy(&psi.stderr)
    );
    let t = Instant::now();
    let summary = lines.next().unwrap().unwrap();
    let status = loop {
        if let Some(s) = reader.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > Duration::from_secs(60) {
            let _ = reader.kill();
            panic!("the Python reader did not finish");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{summary}");
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    let received = v["received"].as_array().unwrap();
    assert_eq!(received.len(), episodes);
    for (i, r) in received.iter().enumerate() {
        assert_eq!(r["stream"], "demos/tracks");
        assert_eq!(r["episode"], i as u64);
        assert_eq!(r["frames"], frames as u64);
    }
    v
}

#[test]
fn python_zenoh_client_reads_a_stream_as_a_graph_node() {
    let Some(py) = common::python_zenoh() else {
        return;
    };
    read_from_python(&py, 6, 40);
}

/// Small messages sent back to back travel several to a sample ("PSIB"); the documented
/// format lets a plain client take them apart, in order.
#[test]
fn python_zenoh_client_reads_a_burst_that_travels_in_batches() {
    let Some(py) = common::python_zenoh() else {
        return;
    };
    let v = read_from_python(&py, 400, 2);
    let batches: Vec<u64> = v["batches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_u64().unwrap())
        .collect();
    assert!(
        !batches.is_empty(),
        "400 back-to-back tracks went one per sample: {v}"
    );
    assert!(
        batches.iter().all(|&n| (2..=64).contains(&n)),
        "{batches:?}"
    );
}

#[test]
fn python_zenoh_client_feeds_a_stream_into_a_running_graph() {
    let Some(py) = common::python_zenoh() else {
        return;
    };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.json");
    let graph = dir.path().join("g.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: feed\ntransport: zenoh\nzenoh: {{namespace: psi/test-feed, peer_timeout_s: 20}}\nnodes:\n  - {{id: feeder, operator: demo.tracks, machine: python}}\n  - {{id: smooth, operator: demo.smooth, machine: lab, inputs: {{tracks: feeder/tracks}}}}\n  - id: report\n    operator: demo.report\n    machine: lab\n    config: {{out: {}}}\n    inputs: {{observed: feeder/tracks, smoothed: smooth/tracks}}\n",
            report.display()
        ),
    )
    .unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let psi = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--machine",
            "lab",
            "--listen",
            &ep,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let feeder = Command::new(&py)
        .arg(root.join("tests/interop/zenoh_feeder.py"))
        .args([
            &ep,
            "psi/test-feed",
            "feed",
            "feeder",
            "tracks",
            "report:observed,smooth:tracks",
            "5",
        ])
        .output()
        .unwrap();
    assert!(
        feeder.status.success(),
        "{}",
        String::from_utf8_lossy(&feeder.stderr)
    );
    let out = psi.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    let episodes = v["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 5, "{v}");
    assert_eq!(v["incomplete"], 0);
    assert!(episodes.iter().all(|e| e["frames"] == 30));
}

/// Python with the `mcap` reader and its protobuf decoder, or a reason to skip.
fn python_mcap() -> Option<String> {
    common::python_with("mcap, mcap_protobuf", "-r tests/interop/requirements.txt")
}

#[test]
fn python_mcap_reader_decodes_every_channel_of_psi_recordings() {
    let Some(py) = python_mcap() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    // A pipeline run recorded by `psi run --record` (JSON + JSON Schema channels)…
    let graph = root.join("configs/tracks.yaml");
    let report = format!("report.config.out={}", dir.path().join("r.json").display());
    let tracks = dir.path().join("tracks.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args([
            "run",
            graph.to_str().unwrap(),
            "--set",
            &report,
            "-q",
            "--record",
            tracks.to_str().unwrap(),
            "--compression",
            "lz4",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // …and RGB-D frames as Foxglove RawImages (protobuf), zstd-compressed.
    let rgbd = dir.path().join("rgbd.mcap");
    let (msgs, streams) = psi_msgs::sensor::synthetic_rgbd(3, 64, 48);
    let options = psi_record::RecordOptions {
        compression: psi_record::Compression::Zstd,
        ..Default::default()
    };
    let mut r = psi_record::Recorder::create(&rgbd, "rgbd", &options).unwrap();
    for s in &streams {
        r.add_stream(s).unwrap();
    }
    for m in &msgs {
        r.write(m).unwrap();
    }
    r.finish().unwrap();
    for file in [&tracks, &rgbd] {
        let py_out = Command::new(&py)
            .arg(root.join("tests/interop/mcap_reader.py"))
            .arg(file)
            .output()
            .unwrap();
        assert!(
            py_out.status.success(),
            "python: {}",
            String::from_utf8_lossy(&py_out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&py_out.stdout).unwrap();
        let inspect = Command::new(env!("CARGO_BIN_EXE_psi"))
            .args(["inspect", file.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        let i: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
        let channels = i["channels"].as_array().unwrap();
        assert_eq!(v["topics"].as_object().unwrap().len(), channels.len());
        for c in channels {
            let t = &v["topics"][c["topic"].as_str().unwrap()];
            assert_eq!(t["count"], c["messages"], "{}", c["topic"]);
            assert_eq!(t["stated"], c["messages"], "the summary's statistics agree");
            assert_eq!(t["schema"], c["schema"]);
        }
    }
    let py_out = Command::new(&py)
        .arg(root.join("tests/interop/mcap_reader.py"))
        .arg(&rgbd)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&py_out.stdout).unwrap();
    assert_eq!(
        v["topics"]["psi/bench/camera/depth"]["image"],
        serde_json::json!([64, 48, "16UC1"])
    );
    assert_eq!(
        v["topics"]["psi/bench/camera/color"]["image"],
        serde_json::json!([64, 48, "rgb8"])
    );
}
