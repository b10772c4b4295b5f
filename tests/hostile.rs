//! A hostile peer during a run: a Python `eclipse-zenoh` client that publishes garbage on the
//! graph's stream and pool keys (random attachments, batches whose lengths run past their
//! payload, headers of other streams and schemas, a seq of 2^63, deletes and forged ends,
//! results for jobs it never held) and asks for jobs. The run ignores and counts all of it and
//! gives the labels of the in-process run, each once; with user/password authentication on,
//! the intruder cannot even join.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{free_port, recorded_labels as labels, text, usrpwd_config};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn spawn(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .current_dir(root())
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("psi starts")
}

const NS: &str = "psi/test-hostile";

fn write_graph(dir: &Path) -> String {
    let g = dir.join("hostile.yaml");
    std::fs::write(
        &g,
        format!("name: hostile\ntransport: zenoh\nzenoh: {{namespace: {NS}, peer_timeout_s: 30}}\nnodes:\n  - {{id: capture, operator: capture.synthetic, machine: source, config: {{tasks: [pick-place, pour, stir, draw], episodes: 40, seed: 0, width: 96, height: 72}}}}\n  - {{id: track, operator: perceive.oracle, machine: source, inputs: {{episode: capture/episode, ground_truth: capture/ground_truth}}}}\n  - {{id: simulate, operator: simulate.label, machine: sim-worker, pool: true, config: {{robot: xarm7}}, inputs: {{trajectories: track/trajectories}}}}\n  - {{id: record, operator: record.mcap, machine: store, config: {{path: labels.mcap}}, inputs: {{in: simulate/labels}}}}\n"),
    )
    .unwrap();
    g.to_str().unwrap().to_string()
}

/// The three machines on loopback (each listens; later ones connect to earlier ones), each
/// with `config` if given, and the intruder connected to all three with `intruder_config`:
/// the stores's and the source's stderr, and the intruder's summary.
fn run(
    g: &str,
    out: &Path,
    config: Option<&Path>,
    intruder_config: Option<&Path>,
) -> (String, String, serde_json::Value) {
    let py = common::python_zenoh().expect("PSI_PYTHON with eclipse-zenoh");
    let ports = [free_port(), free_port(), free_port()];
    let ep = |i: usize| format!("tcp/127.0.0.1:{}", ports[i]);
    let start = |machine: &str, i: usize| {
        let mut a: Vec<String> = ["run", g, "--set"].iter().map(|s| s.to_string()).collect();
        a.push(format!("record.config.path={}", out.display()));
        a.extend(["--machine".into(), machine.into(), "--listen".into(), ep(i)]);
        for j in 0..i {
            a.extend(["--connect".into(), ep(j)]);
        }
        if let Some(c) = config {
            a.extend(["--zenoh-config".into(), c.display().to_string()]);
        }
        spawn(&a)
    };
    let store = start("store", 0);
    let worker = start("sim-worker", 1);
    let source = start("source", 2);
    let mut intruder = Command::new(py);
    intruder
        .arg(root().join("tests/interop/zenoh_hostile.py"))
        .arg(format!("{},{},{}", ep(0), ep(1), ep(2)))
        .arg(format!("{NS}/hostile"))
        .arg("6");
    if let Some(c) = intruder_config {
        intruder.arg(c);
    }
    let intruder = intruder
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let limit = Duration::from_secs(120);
    let (s, w, src) = (
        common::finish(store, limit),
        common::finish(worker, limit),
        common::finish(source, limit),
    );
    let i = common::finish(intruder, Duration::from_secs(60));
    for (m, o) in [("store", &s), ("sim-worker", &w), ("source", &src)] {
        assert!(o.status.success(), "{m}:\n{}", text(&o.stderr));
    }
    assert!(i.status.success(), "the intruder: {}", text(&i.stderr));
    let summary =
        serde_json::from_slice(&i.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&i.stdout)));
    (text(&s.stderr), text(&src.stderr), summary)
}

#[test]
fn a_hostile_peer_changes_nothing_and_with_authentication_cannot_join() {
    let _turn = common::one_at_a_time();
    if common::python_zenoh().is_none() {
        eprintln!("skipping: no Python with eclipse-zenoh (PSI_PYTHON)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let g = write_graph(dir.path());
    let reference = dir.path().join("reference.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args([
            "run",
            &g,
            "-q",
            "--set",
            &format!("record.config.path={}", reference.display()),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let want = labels(&reference);

    // Open network: the intruder reaches every process, and nothing of it counts.
    let got = dir.path().join("open.mcap");
    let (store_log, source_log, v) = run(&g, &got, None, None);
    eprintln!("the intruder, open network: {v}");
    assert_eq!(v["connected"], true, "{v}");
    assert!(v["samples"].as_u64().unwrap() > 100, "{v}");
    assert_eq!(v["jobs"], 0, "the intruder was handed a job: {v}");
    let have = labels(&got);
    assert!(
        have == want,
        "the labels differ from the in-process run's ({} of {})",
        have.len(),
        want.len()
    );
    assert!(
        store_log.contains("ignoring a sample that is no message of this stream"),
        "{store_log}"
    );
    assert!(
        source_log.contains("results from unknown workers or stale leases"),
        "{source_log}"
    );

    // User/password authentication: the intruder, without credentials, cannot join.
    let dict = dir.path().join("credentials.txt");
    std::fs::write(&dict, "psi-lab:lab-secret\n").unwrap();
    let conf = |name: &str, user: &str, password: &str| {
        usrpwd_config(dir.path(), name, &dict, user, password)
    };
    let lab = conf("lab.json5", "psi-lab", "lab-secret");
    let guess = conf("guess.json5", "psi-lab", "guess");
    let got = dir.path().join("secure.mcap");
    let (store_log, _, v) = run(&g, &got, Some(&lab), Some(&guess));
    eprintln!("the intruder, authentication on: {v}");
    assert_eq!(v["connected"], false, "the intruder joined: {v}");
    let have = labels(&got);
    assert!(
        have == want,
        "the labels differ from the in-process run's ({} of {})",
        have.len(),
        want.len()
    );
    assert!(
        !store_log.contains("ignoring a sample"),
        "something of the intruder reached the run:\n{store_log}"
    );
}
