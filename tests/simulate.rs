//! Robots and the Simulate step through the `psi` binary.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::text;

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .output()
        .unwrap()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn robot_fk_and_ik_answer_as_the_reference_says() {
    let list = json(&psi(&["robot", "list", "--json"]));
    assert_eq!(list.as_array().unwrap().len(), 4);
    // Panda at zero: the flange 0.088 m forward, 0.926 m up (MuJoCo's reference vector).
    let fk = json(&psi(&[
        "robot",
        "fk",
        "panda",
        "--joints",
        "0,0,0,0,0,0,0",
        "--json",
    ]));
    let p: Vec<f64> = fk["flange"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 0.088).abs() < 1e-6 && p[1].abs() < 1e-6 && (p[2] - 0.926).abs() < 1e-6,
        "{p:?}"
    );
    assert_eq!(
        fk["outside_limits"].as_array().unwrap().len(),
        1,
        "joint4's range excludes 0: {fk}"
    );
    // IK back to a pose FK gives.
    let home = json(&psi(&["robot", "fk", "xarm7", "--json"]));
    let t = &home["tcp"];
    let pose: Vec<String> = t["position"]
        .as_array()
        .unwrap()
        .iter()
        .chain(t["quaternion_wxyz"].as_array().unwrap())
        .map(|v| v.to_string())
        .collect();
    let ik = json(&psi(&[
        "robot",
        "ik",
        "xarm7",
        "--pose",
        &pose.join(","),
        "--json",
    ]));
    assert_eq!(ik["reachable"], true);
    let far = psi(&["robot", "ik", "xarm7", "--pose", "2,0,0.3,0,1,0,0"]);
    assert_eq!(far.status.code(), Some(1));
    assert!(
        text(&far.stderr).contains("unreachable"),
        "{}",
        text(&far.stderr)
    );
    let unknown = psi(&["robot", "fk", "atlas"]);
    assert_eq!(unknown.status.code(), Some(2));
    assert!(
        text(&unknown.stderr).contains("xarm7, panda, gen3, ur5e"),
        "{}",
        text(&unknown.stderr)
    );
}

#[test]
fn sim_label_runs_every_anchor_on_an_episode_and_on_a_tum_file() {
    let d = tempfile::tempdir().unwrap();
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        "pick-place",
        "--seed",
        "2",
        "--out",
        d.path().to_str().unwrap(),
        "--width",
        "160",
        "--height",
        "120",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rec = d.path().join("rollouts.mcap");
    let labels = json(&psi(&[
        "sim",
        "label",
        "--episode",
        d.path().join("pick-place-000002").to_str().unwrap(),
        "--json",
        "--record",
        rec.to_str().unwrap(),
    ]));
    // The recorded rollouts: link transforms over time, the scene's primitives, the labels.
    let info = json(&psi(&["inspect", rec.to_str().unwrap(), "--json"]));
    let count = |topic: &str| {
        info["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic)
            .map(|c| c["messages"].as_u64().unwrap())
            .unwrap_or(0)
    };
    assert!(
        count("sim/transforms") > 20 && count("sim/scene") >= 1 && count("sim/labels") == 1,
        "{info}"
    );
    let l = labels["labels"].as_array().unwrap();
    assert_eq!(l.len(), 8);
    assert_eq!(labels["kept"], l.iter().any(|x| x["success"] == true));
    for x in l {
        assert_eq!(x["success"] == true, x["failure"].is_null(), "{x}");
    }

    // A stationary trajectory in front of the robot: kept; one 1.5 m away: discarded.
    let write = |name: &str, x: f64| {
        let p = d.path().join(name);
        let lines: Vec<String> = (0..40)
            .map(|i| format!("{:.4} {x} 0.0 0.061 0 0 0 1", i as f64 / 30.0))
            .collect();
        std::fs::write(&p, lines.join("\n")).unwrap();
        p
    };
    let near = write("near.tum", 0.4);
    let labels = json(&psi(&[
        "sim",
        "label",
        "--trajectory",
        near.to_str().unwrap(),
        "--task",
        "pick-place",
        "--object-size",
        "0.033,0.122",
        "--json",
    ]));
    assert_eq!(labels["kept"], true, "{labels}");
    // The physics mode (rapier: motors, gravity) keeps it too.
    let physics = json(&psi(&[
        "sim",
        "label",
        "--trajectory",
        near.to_str().unwrap(),
        "--task",
        "pick-place",
        "--object-size",
        "0.033,0.122",
        "--physics",
        "rapier",
        "--json",
    ]));
    assert_eq!(physics["kept"], true, "{physics}");
    let far = write("far.tum", 1.5);
    let labels = json(&psi(&[
        "sim",
        "label",
        "--trajectory",
        far.to_str().unwrap(),
        "--task",
        "pick-place",
        "--json",
    ]));
    assert_eq!(labels["kept"], false, "{labels}");
    assert!(
        labels["labels"]
            .as_array()
            .unwrap()
            .iter()
            .all(|x| x["failure"] == "unreachable"),
        "{labels}"
    );

    let bad = d.path().join("bad.tum");
    std::fs::write(&bad, "0 0.4 0 0.1 0 0 0 1\n0.033 0.4 0 0.1 0 0 1\n").unwrap();
    let o = psi(&[
        "sim",
        "label",
        "--trajectory",
        bad.to_str().unwrap(),
        "--task",
        "pour",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("bad.tum:2: expected 8 numbers"),
        "{}",
        text(&o.stderr)
    );
}

/// `psi run` arguments for configs/simulate.yaml with one episode a task, `workers` label
/// workers, recording to `dir/sim-<workers>.mcap`.
fn sim_args(dir: &Path, workers: u32) -> Vec<String> {
    let rec = dir.join(format!("sim-{workers}.mcap"));
    [
        "run",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/simulate.yaml"),
        "-q",
        "--set",
        "capture.config.episodes=1",
        "--set",
        &format!("simulate.workers={workers}"),
        "--set",
        &format!("record.config.path={}", rec.display()),
    ]
    .map(String::from)
    .to_vec()
}

fn labels_in(file: &Path) -> Vec<serde_json::Value> {
    let mut r = psi_record::Reader::open(file).unwrap();
    let mut out = Vec::new();
    while let Some(m) = r.next_message().unwrap() {
        if m.channel.schema_name() == "psi.msgs.PairLabels" {
            out.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
        }
    }
    out.sort_by_key(|v| v["episode"].as_u64());
    out
}

#[test]
fn the_simulate_graph_labels_every_episode_the_same_with_one_worker_or_two() {
    let d = tempfile::tempdir().unwrap();
    for w in [1, 2] {
        let args = sim_args(d.path(), w);
        let o = psi(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let (one, two) = (
        labels_in(&d.path().join("sim-1.mcap")),
        labels_in(&d.path().join("sim-2.mcap")),
    );
    assert_eq!(one.len(), 4, "one episode per task");
    assert_eq!(one, two);
    let tasks: Vec<&str> = one.iter().map(|l| l["task"].as_str().unwrap()).collect();
    assert_eq!(tasks, ["pick-place", "pour", "stir", "draw"]);
}
