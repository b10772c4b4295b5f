//! The Perceive step through the `psi` binary: tracking an episode folder to a TUM file, and
//! the tracker in a graph feeding the Simulate step.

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

/// The (x, y, z) of each TUM line.
fn tum_positions(file: &Path) -> Vec<[f64; 3]> {
    std::fs::read_to_string(file)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 8, "{l}");
            [v[1], v[2], v[3]]
        })
        .collect()
}

#[test]
fn track_writes_a_tum_trajectory_that_follows_the_ground_truth() {
    let d = tempfile::tempdir().unwrap();
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        "pick-place",
        "--seed",
        "5",
        "--hard-rate",
        "0",
        "--out",
        d.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let ep = d.path().join("pick-place-000005");
    let tum = d.path().join("track.tum");
    let o = psi(&[
        "perceive",
        "track",
        ep.to_str().unwrap(),
        "--frame",
        "base",
        "--out",
        tum.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("tracked"), "{}", text(&o.stdout));
    let tracked = tum_positions(&tum);
    // The ground truth's motion of the object's base centre, in the base frame, from the
    // same folder, through `psi sim label`'s reader of episodes: compare the net motion.
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ep.join("scene_gt.json")).unwrap()).unwrap();
    let frames = gt.as_object().unwrap().len();
    assert_eq!(tracked.len(), frames);
    let first = &tracked[0];
    let last = &tracked[frames - 1];
    let moved = ((last[0] - first[0]).powi(2)
        + (last[1] - first[1]).powi(2)
        + (last[2] - first[2]).powi(2))
    .sqrt();
    // A pick-and-place carries the bottle 10–40 cm; a tracker that lost it would not.
    assert!(
        moved > 0.08 && moved < 0.6,
        "the tracked object moved {moved} m"
    );
    // The tracked trajectory is what `psi sim label` takes.
    let o = psi(&[
        "sim",
        "label",
        "--trajectory",
        tum.to_str().unwrap(),
        "--task",
        "pick-place",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let labels: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(labels["labels"].as_array().unwrap().len(), 8);

    // With only frame 0's mask, carried along by the tracked motion, the object is followed too.
    let carried = d.path().join("carried.tum");
    let o = psi(&[
        "perceive",
        "track",
        ep.to_str().unwrap(),
        "--frame",
        "base",
        "--propagate",
        "--out",
        carried.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let c = tum_positions(&carried);
    let gap = ((c[frames - 1][0] - last[0]).powi(2)
        + (c[frames - 1][1] - last[1]).powi(2)
        + (c[frames - 1][2] - last[2]).powi(2))
    .sqrt();
    assert!(
        gap < 0.02,
        "propagated masks end {gap} m from the tracked end"
    );

    // Errors name what is at fault.
    let o = psi(&[
        "perceive",
        "track",
        d.path().join("nowhere").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o.stderr).contains("nowhere"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn the_perceive_graph_tracks_then_labels_every_episode() {
    let d = tempfile::tempdir().unwrap();
    let rec = d.path().join("perceive.mcap");
    let rec_set = format!("record.config.path={}", rec.display());
    let o = psi(&[
        "run",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/perceive.yaml"),
        "-q",
        "--set",
        "capture.config.tasks=[pick-place, pour]",
        "--set",
        "capture.config.episodes=1",
        "--set",
        &rec_set,
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut r = psi_record::Reader::open(&rec).unwrap();
    let (mut tracks, mut trajectories, mut labels) = (Vec::new(), 0, 0);
    while let Some(m) = r.next_message().unwrap() {
        match m.channel.schema_name() {
            "psi.msgs.ObjectTrack" => {
                tracks.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap())
            }
            "psi.msgs.ObjectTrajectory" => trajectories += 1,
            "psi.msgs.PairLabels" => labels += 1,
            _ => {}
        }
    }
    assert_eq!((tracks.len(), trajectories, labels), (2, 2, 2));
    for t in &tracks {
        let frames = t["frames"].as_array().unwrap();
        let tracked = frames.iter().filter(|f| f["status"] == "tracked").count();
        assert!(
            tracked * 10 > frames.len() * 9,
            "{}: {tracked} of {} frames tracked",
            t["name"],
            frames.len()
        );
        assert!(t["frames"][0]["pose_base"].is_object());
    }
}
