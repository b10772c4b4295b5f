//! Recordings in through the `psi` binary: a rosbag2 (MCAP) and a RealSense-style ROS 1 bag,
//! written by the Python `rosbags` library from an episode psi rendered, imported again with
//! `psi demo import` and streamed by `capture.rosbag` — and bad bags refused, naming the file
//! and the topic.
//!
//! Needs Python with `rosbags`, `numpy` and `pillow` (`.ci/run` installs them; with
//! `PSI_REQUIRE_INTEROP=1` the tests cannot be skipped).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::text;
use psi_capture::EpisodeFolder;

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .output()
        .unwrap()
}

/// A rendered 160×120 episode and the bags `rosbag_writer.py` made of it (`kinds`).
fn bags(dir: &Path, kinds: &[&str]) -> Option<(PathBuf, Vec<PathBuf>)> {
    bags_of_size(dir, kinds, 160, 120)
}

/// `psi demo generate`'s pour episode of seed 3 at `width`×`height`, under `dir/eps/`.
fn rendered(dir: &Path, width: u32, height: u32) -> PathBuf {
    let eps = dir.join("eps");
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        "pour",
        "--seed",
        "3",
        "--out",
        eps.to_str().unwrap(),
        "--width",
        &width.to_string(),
        "--height",
        &height.to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    eps.join("pour-000003")
}

fn bags_of_size(
    dir: &Path,
    kinds: &[&str],
    width: u32,
    height: u32,
) -> Option<(PathBuf, Vec<PathBuf>)> {
    let py = common::python_with("rosbags, numpy, PIL", "rosbags numpy pillow")?;
    let episode = rendered(dir, width, height);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/rosbag_writer.py");
    let mut out = Vec::new();
    for kind in kinds {
        let bag = dir.join(match *kind {
            "realsense" => "realsense.bag".to_string(),
            k => format!("bag-{k}"),
        });
        let o = Command::new(&py)
            .arg(&script)
            .args([episode.as_os_str(), bag.as_os_str()])
            .arg(kind)
            .output()
            .unwrap();
        assert!(o.status.success(), "{kind}: {}", text(&o.stderr));
        out.push(bag);
    }
    Some((episode, out))
}

fn import(bag: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "demo",
        "import",
        bag.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    psi(&args)
}

/// Every frame of `b` is `a`'s, pixel for pixel; intrinsics equal.
fn same_frames(a: &EpisodeFolder, b: &EpisodeFolder) {
    assert_eq!(b.info.frames, a.info.frames);
    assert_eq!(b.info.camera, a.info.camera);
    assert!((b.info.fps - a.info.fps).abs() < 1e-9, "{}", b.info.fps);
    for f in [0, a.info.frames as usize / 2, a.info.frames as usize - 1] {
        let (x, y) = (a.read_frame(f).unwrap(), b.read_frame(f).unwrap());
        assert!(x.color == y.color, "frame {f}: color differs");
        assert!(x.depth_mm == y.depth_mm, "frame {f}: depth differs");
    }
}

#[test]
fn a_rosbag2_and_a_realsense_bag_import_as_the_episode_they_were_made_from() {
    let dir = tempfile::tempdir().unwrap();
    let Some((episode, bags)) = bags(dir.path(), &["ros2", "realsense"]) else {
        return;
    };
    let original = EpisodeFolder::open(&episode).unwrap();
    let out = dir.path().join("imported");

    // rosbag2: rgb8 + aligned 16UC1, the camera's pose from /tf_static (two edges).
    let o = import(
        &bags[0],
        &out,
        &[
            "--base-frame",
            "base_link",
            "--task",
            "pour",
            "--name",
            "ros2",
        ],
    );
    let log = text(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert!(log.contains("134 pairs within 15 ms"), "{log}");
    assert!(
        log.contains("0 color and 1 depth frames unmatched"),
        "{log}"
    );
    let ros2 = EpisodeFolder::open(&out.join("ros2")).unwrap();
    same_frames(&original, &ros2);
    assert_eq!(ros2.info.task.as_deref(), Some("pour"));
    let (a, b) = (
        original.info.camera_to_base.unwrap(),
        ros2.info.camera_to_base.unwrap(),
    );
    for r in 0..4 {
        for c in 0..4 {
            // The original is f32; the tf quaternion went through f64.
            assert!((a[r][c] - b[r][c]).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    }

    // The same color as PNG CompressedImage messages.
    let o = import(
        &bags[0],
        &out,
        &[
            "--color-topic",
            "/camera/camera/color/image_raw/compressed",
            "--camera-info-topic",
            "/camera/camera/color/camera_info",
            "--name",
            "compressed",
        ],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    same_frames(
        &original,
        &EpisodeFolder::open(&out.join("compressed")).unwrap(),
    );

    // RealSense bag (ROS 1, lz4 chunks): default topics found under /device_0/sensor_*/,
    // depth in 0.1 mm units from the bag's `Depth Units`, registered through both streams' tf.
    let o = import(&bags[1], &out, &["--name", "realsense"]);
    let log = text(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert!(
        log.contains("ROS 1 bag") && log.contains("registered"),
        "{log}"
    );
    same_frames(
        &original,
        &EpisodeFolder::open(&out.join("realsense")).unwrap(),
    );

    // Cut into two episodes by time.
    let o = import(
        &bags[1],
        &out,
        &["--episode", "0:1", "--episode", "2:3", "--name", "cut"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let first = EpisodeFolder::open(&out.join("cut-00")).unwrap();
    let second = EpisodeFolder::open(&out.join("cut-01")).unwrap();
    assert_eq!((first.info.frames, second.info.frames), (30, 30));
    assert!(second.read_frame(0).unwrap().color == original.read_frame(60).unwrap().color);
}

#[test]
fn a_bag_is_tracked_in_a_graph_from_a_prompt_pixel() {
    let dir = tempfile::tempdir().unwrap();
    // 320×240: at 160×120 the bottle is too few points to track.
    let Some((episode, _)) = bags_of_size(dir.path(), &["ros2"], 320, 240) else {
        return;
    };
    let original = EpisodeFolder::open(&episode).unwrap();
    // A pixel on the object: the centre of its first mask (the bag itself has no masks).
    let first = original.read_frame(0).unwrap();
    let mask = first.mask.unwrap();
    let w = original.info.camera.width as usize;
    let on: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] > 0).collect();
    let (u, v) = (
        on.iter().map(|i| i % w).sum::<usize>() / on.len(),
        on.iter().map(|i| i / w).sum::<usize>() / on.len(),
    );
    let graph = dir.path().join("g.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: bag-in\ntransport: inproc\nnodes:\n  - id: camera\n    operator: capture.rosbag\n    \
             config: {{path: bag-ros2, task: pour, base_frame: base_link, goal_point_px: [160, 120]}}\n  \
             - id: track\n    operator: perceive.icp\n    config: {{prompt_px: [{u}, {v}]}}\n    \
             inputs: {{episode: camera/episode, color: camera/color, depth: camera/depth, mask: camera/mask}}\n"
        ),
    )
    .unwrap();
    let rec = dir.path().join("rec.mcap");
    let o = psi(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--record",
        rec.to_str().unwrap(),
    ]);
    let stats = text(&o.stderr);
    assert!(o.status.success(), "{stats}");
    for (stream, n) in [
        ("camera/episode", 1),
        ("camera/color", 134),
        ("camera/depth", 134),
        ("camera/mask", 0),
        ("track/trajectories", 1),
    ] {
        let line = stats
            .lines()
            .find(|l| l.split_whitespace().next() == Some(stream))
            .unwrap_or_else(|| panic!("no {stream} in {stats}"));
        let count: u64 = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert_eq!(count, n, "{line}");
    }
    // The same prompt on the episode folder the bag was made from, through the CLI: the
    // bag's path (intrinsics, depth, stamps) must give the very same track.
    let o = psi(&[
        "perceive",
        "track",
        episode.to_str().unwrap(),
        "--prompt",
        &u.to_string(),
        &v.to_string(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let folder: psi_msgs::ObjectTrack = serde_json::from_slice(&o.stdout).unwrap();
    let mut reader = psi_record::Reader::open(&rec).unwrap();
    let mut graph_track = None;
    while let Some(m) = reader.next_message().unwrap() {
        if m.channel.topic.ends_with("track/tracks") {
            graph_track = Some(serde_json::from_slice::<psi_msgs::ObjectTrack>(&m.data).unwrap());
        }
    }
    let bag = graph_track.expect("a track in the recording");
    assert_eq!(bag.frames.len(), 134);
    for (a, b) in folder.frames.iter().zip(&bag.frames) {
        assert_eq!(a.status, b.status, "frame {}", a.frame);
        let (a, b) = (a.pose_base.unwrap(), b.pose_base.unwrap());
        // A micrometre: the camera's pose came through the tf quaternion, the folder's is f32.
        for k in 0..3 {
            assert!(
                (a.translation[k] - b.translation[k]).abs() < 1e-6,
                "{a:?} {b:?}"
            );
        }
    }
    // And the object is seen to rise, as it does (the bottle is lifted 15 cm to pour).
    let z = |f: usize| bag.frames[f].pose_base.unwrap().translation[2];
    assert!(z(60) > z(0) + 0.05, "z {} → {}", z(0), z(60));
}

#[test]
fn bad_bags_are_errors_naming_the_file_and_the_topic() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_, bags)) = bags(dir.path(), &["badenc", "ros2"]) else {
        return;
    };
    let out = dir.path().join("out");
    let refused = |bag: &Path, extra: &[&str], says: &[&str]| {
        let o = import(bag, &out, extra);
        let e = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(!e.contains("panicked"), "{e}");
        for s in says {
            assert!(e.contains(s), "`{s}` not in: {e}");
        }
    };
    // An encoding psi does not read: found before anything is written.
    refused(
        &bags[0],
        &[],
        &["bag-badenc", "/camera/camera/color/image_raw", "yuv422"],
    );
    assert!(
        !out.exists(),
        "nothing is written for a bag that fails its survey"
    );
    refused(
        &bags[1],
        &["--depth-topic", "/camera/depth/image_rect_raw"],
        &[
            "bag-ros2",
            "no depth topic `/camera/depth/image_rect_raw`",
            "aligned_depth_to_color",
        ],
    );
    refused(
        &bags[1],
        &["--color-topic", "/tf_static"],
        &["`/tf_static` is `tf2_msgs/msg/TFMessage`"],
    );
    refused(
        &bags[1],
        &["--base-frame", "world"],
        &["no tf chain from `world`", "base_link"],
    );
    // Not a bag at all, and a ROS 1 bag cut short before its index.
    let not = dir.path().join("notes.bag");
    std::fs::write(&not, "color frames\n").unwrap();
    refused(&not, &[], &["notes.bag", "not a bag"]);
    let cut = dir.path().join("cut.bag");
    let o = Command::new(common::python_with("rosbags", "rosbags").unwrap())
        .args([
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("tests/interop/rosbag_writer.py")
                .as_os_str(),
            dir.path().join("eps/pour-000003").as_os_str(),
            dir.path().join("whole.bag").as_os_str(),
        ])
        .arg("realsense")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let whole = std::fs::read(dir.path().join("whole.bag")).unwrap();
    std::fs::write(&cut, &whole[..whole.len() / 3]).unwrap();
    refused(
        &cut,
        &[],
        &["cut.bag", "index is missing", "rosbag reindex"],
    );
    // In a graph: a misspelt task and a missing bag fail the check, naming the node's key.
    let graph = dir.path().join("bad.yaml");
    for (config, says) in [
        ("{path: bag-ros2, task: pouring}", "`pouring`"),
        ("{path: missing.mcap}", "missing.mcap"),
    ] {
        std::fs::write(
            &graph,
            format!(
                "name: bad\ntransport: inproc\nnodes:\n  - id: camera\n    operator: \
                 capture.rosbag\n    config: {config}\n"
            ),
        )
        .unwrap();
        let o = psi(&["check", graph.to_str().unwrap()]);
        let e = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains(says) && e.contains("camera"), "{e}");
    }
    // An MCAP cut short keeps what came before the cut, and says so.
    let bytes = std::fs::read(bags[1].join("bag-ros2.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 4]).unwrap();
    let o = import(&cut, &out, &["--name", "cut"]);
    let e = text(&o.stderr);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("cut short"), "{e}");
    let kept = EpisodeFolder::open(&out.join("cut")).unwrap();
    assert!(
        (10..134).contains(&kept.info.frames),
        "{}",
        kept.info.frames
    );
}

/// A trajectory for the xArm7: from `start` (its home), joint 1 turned `delta` rad over a second.
fn xarm7_trajectory(armed: bool, delta: f64) -> (psi_msgs::JointTrajectory, Vec<f64>) {
    let robot = psi_robot::Robot::load("xarm7").unwrap();
    let home = robot.config.home.clone();
    let mut end = home.clone();
    end[0] += delta;
    let point = |t: f64, q: &Vec<f64>| psi_msgs::JointTrajectoryPoint {
        positions: q.clone(),
        velocities: vec![0.0; q.len()],
        time_from_start_s: t,
    };
    let t = psi_msgs::JointTrajectory {
        episode: 0,
        name: "pick-place-000040".into(),
        robot: "xarm7".into(),
        joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
        points: vec![point(0.0, &home), point(0.5, &home), point(1.5, &end)],
        gripper: vec![],
        time_scale: 1.0,
        armed,
    };
    (t, home)
}

/// Runs the fake arm (Python) and `psi robot send` against it; their outputs.
fn drive(
    py: &str,
    mode: &str,
    seconds: f64,
    trajectory: &psi_msgs::JointTrajectory,
    home: &[f64],
) -> (Output, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("trajectory.json");
    std::fs::write(&file, serde_json::to_string(trajectory).unwrap()).unwrap();
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let joints: Vec<String> = trajectory
        .joint_names
        .iter()
        .zip(home)
        .map(|(n, q)| format!("{n}={q}"))
        .collect();
    let arm = Command::new(py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/ros2_fake_arm.py"))
        .args([&ep, mode, &seconds.to_string(), &joints.join(",")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap();
    let psi = psi(&[
        "robot",
        "send",
        file.to_str().unwrap(),
        "--connect",
        &ep,
        "--feedback-timeout",
        "5",
        // Half a second, not 100 ms: a loaded CI machine may pause the fake arm's loop.
        "--stale-feedback",
        "0.5",
    ]);
    let arm = common::finish(arm, std::time::Duration::from_secs_f64(seconds + 30.0));
    assert!(arm.status.success(), "the fake arm failed");
    let summary = serde_json::from_slice(&arm.stdout).unwrap();
    (psi, summary)
}

#[test]
fn a_ros_2_arm_on_rmw_zenoh_follows_an_armed_trajectory_and_is_stopped_when_it_goes_quiet() {
    let Some(py) = common::python_with(
        "zenoh, rosbags, numpy, xxhash",
        "eclipse-zenoh rosbags numpy xxhash",
    ) else {
        return;
    };
    // Armed: sent, followed, completed.
    let (t, home) = xarm7_trajectory(true, 0.2);
    let (o, arm) = drive(&py, "follow", 6.0, &t, &home);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", text(&o.stderr));
    assert!(out.contains("\"outcome\":\"completed\""), "{out}");
    let got = arm["received"].as_array().unwrap();
    assert_eq!(got.len(), 1, "{arm}");
    assert_eq!(got[0]["points"], 3);
    assert_eq!(
        got[0]["velocities"], 0,
        "positions only: the controller interpolates linearly"
    );
    assert_eq!(got[0]["joint_names"].as_array().unwrap().len(), 7);
    assert_eq!(got[0]["attachment_bytes"], 33);
    let a = &arm["attachments"][0];
    assert_eq!(a["sequence"], 1);
    assert_eq!(a["timestamp_recent"], true);
    assert_eq!(a["gid_matches_token"], true, "{arm}");
    let final_q = arm["final_position"][0].as_f64().unwrap();
    assert!((final_q - (home[0] + 0.2)).abs() < 1e-6, "{final_q}");
    // The node, its publisher and its subscription, as `ros2 node list` / `topic list` see them.
    let tokens: Vec<&str> = arm["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert!(
        tokens.iter().any(|t| t.ends_with("/0/0/NN/%/%/psi_arm")),
        "{tokens:?}"
    );
    assert!(
        tokens.iter().any(|t| t.contains(
            "/MS/%/%/psi_arm/%joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e"
        )),
        "{tokens:?}"
    );

    // The arm stops reporting its joints 0.3 s in: psi stops it (an empty trajectory).
    let (t, home) = xarm7_trajectory(true, 0.2);
    let (o, arm) = drive(&py, "freeze", 4.0, &t, &home);
    let out = text(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains("\"outcome\":\"stopped\"") && out.contains("no joint state"),
        "{out}"
    );
    let got = arm["received"].as_array().unwrap();
    assert_eq!(got.len(), 2, "the trajectory, then the stop: {arm}");
    assert_eq!(got[1]["points"], 0);

    // Not armed: logged, nothing sent.
    let (t, home) = xarm7_trajectory(false, 0.2);
    let (o, arm) = drive(&py, "follow", 2.0, &t, &home);
    assert!(o.status.success() && text(&o.stdout).contains("logged"));
    assert_eq!(arm["received"].as_array().unwrap().len(), 0, "{arm}");

    // Not where the trajectory starts: refused before anything is sent.
    let (t, mut home) = xarm7_trajectory(true, 0.2);
    home[2] += 0.3;
    let (o, arm) = drive(&py, "follow", 3.0, &t, &home);
    let out = text(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("refused") && out.contains("joint3"), "{out}");
    assert_eq!(arm["received"].as_array().unwrap().len(), 0, "{arm}");
}

/// The Python the fake ROS 2 camera needs (rmw_zenoh's keys with the zenoh client, CDR with
/// `rosbags`), or `None` where it is missing and the tests may skip.
fn camera_python() -> Option<String> {
    common::python_with(
        "zenoh, rosbags, numpy, xxhash, PIL",
        "eclipse-zenoh rosbags numpy xxhash pillow",
    )
}

#[test]
fn a_live_ros_2_camera_becomes_an_episode_frame_for_frame() {
    let Some(py) = camera_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let episode = rendered(dir.path(), 160, 120);
    let original = EpisodeFolder::open(&episode).unwrap();
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let camera = fake_camera(&py, &ep, &episode, "6", &[]);
    let rec = dir.path().join("live.mcap");
    let graph = dir.path().join("live.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: live\ntransport: inproc\nnodes:\n  - id: camera\n    operator: ros2.camera\n    \
             config: {{node: {{connect: [\"{ep}\"]}}, duration_s: 1.0, task: pour}}\n  - id: rec\n    \
             operator: record.mcap\n    config: {{path: {}}}\n    inputs: {{in: [camera/episode, camera/color, camera/depth, camera/calibration]}}\n",
            rec.display()
        ),
    )
    .unwrap();
    let o = psi(&["run", graph.to_str().unwrap(), "-q"]);
    let camera = common::finish(camera, std::time::Duration::from_secs(40));
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(camera.status.success());
    let (episodes, _) = common::assemble(&rec);
    assert_eq!(episodes.len(), 1);
    let live = &episodes[0];
    // A second at 30 Hz, the intrinsics psi wrote (K as it is), every frame one of the episode's
    // in order.
    assert!(
        (29..=31).contains(&live.info.frames),
        "{} frames",
        live.info.frames
    );
    assert!((live.info.fps - 30.0).abs() < 1.0, "{}", live.info.fps);
    assert_eq!(live.info.camera, original.info.camera);
    let n = original.info.frames as usize;
    let originals: Vec<_> = (0..n).map(|f| original.read_frame(f).unwrap()).collect();
    // A frame is the episode's when its color and its depth both are: the episode's first
    // frames, before the hand moves, render the same color, and only the depth noise tells
    // them apart (a color paired with another frame's depth matches nothing).
    let same = |o: &psi_capture::RgbdFrame, f: &psi_capture::RgbdFrame| {
        o.color == f.color && o.depth_mm == f.depth_mm
    };
    let first = originals
        .iter()
        .position(|o| same(o, &live.frames[0]))
        .expect("the first live frame (color and depth) is one of the episode's");
    let mut at = first;
    for (i, f) in live.frames.iter().enumerate() {
        // The next frame of the episode, or one a little further on if a frame was missed.
        let next = (0..4)
            .map(|skip| (at + skip) % n)
            .find(|&k| same(&originals[k], f))
            .unwrap_or_else(|| {
                panic!("live frame {i} (color and depth) is not the episode's next")
            });
        at = next + 1;
    }
}

/// A graph of `ros2.camera` (with `camera` config entries appended) tracked by `perceive.icp`,
/// recorded to `rec`. At 160×120 the bottle covers ~200 pixels, under the default floor of
/// 500 object points a frame.
fn live_graph(dir: &Path, ep: &str, camera: &str, rec: &Path) -> PathBuf {
    let graph = dir.join("segmented.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: segmented\ntransport: inproc\nnodes:\n  - id: camera\n    operator: ros2.camera\n    \
             config: {{node: {{connect: [\"{ep}\"]}}, duration_s: 1.0, task: pour, {camera}}}\n  - id: track\n    \
             operator: perceive.icp\n    config: {{min_points: 60}}\n    inputs: {{episode: camera/episode, color: camera/color, depth: camera/depth, mask: camera/mask}}\n  - id: rec\n    \
             operator: record.mcap\n    config: {{path: {}}}\n    inputs: {{in: [camera/episode, camera/color, camera/depth, camera/mask, camera/calibration, track/tracks]}}\n",
            rec.display()
        ),
    )
    .unwrap();
    graph
}

fn fake_camera(
    py: &str,
    ep: &str,
    episode: &Path,
    seconds: &str,
    mask_topic: &[&str],
) -> std::process::Child {
    Command::new(py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/ros2_fake_camera.py"))
        .args([ep, episode.to_str().unwrap(), seconds])
        .args(mask_topic)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap()
}

#[test]
fn an_external_segmenters_masks_start_the_tracker_on_a_live_camera() {
    let Some(py) = camera_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let episode = rendered(dir.path(), 160, 120);
    let original = EpisodeFolder::open(&episode).unwrap();
    let topic = "/psi/object_mask";
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let camera = fake_camera(&py, &ep, &episode, "6", &[topic]);
    let rec = dir.path().join("live.mcap");
    let graph = live_graph(dir.path(), &ep, &format!("mask_topic: \"{topic}\""), &rec);
    let o = psi(&["run", graph.to_str().unwrap(), "-q"]);
    let camera = common::finish(camera, std::time::Duration::from_secs(40));
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(camera.status.success());
    let (episodes, _) = common::assemble(&rec);
    let live = &episodes[0];
    // Every frame came with the segmenter's mask (three frames late, matched by stamp), and
    // each is the mask of the very frame it was sent with.
    assert_eq!(live.info.mask_frames.len() as u32, live.info.frames);
    let originals: Vec<_> = (0..original.info.frames as usize)
        .map(|f| original.read_frame(f).unwrap())
        .collect();
    for (i, f) in live.frames.iter().enumerate() {
        let o = originals
            .iter()
            .find(|o| o.color == f.color)
            .unwrap_or_else(|| panic!("live frame {i} is not one of the episode's"));
        let (got, want) = (f.mask.as_deref().unwrap(), o.mask.as_deref().unwrap());
        // 255 on the object, as every psi source sends masks.
        assert_eq!(got, want, "frame {i}: mask");
    }
    // The tracker started from frame 0's mask and followed the object through the episode.
    let mut reader = psi_record::Reader::open(&rec).unwrap();
    let mut track = None;
    while let Some(m) = reader.next_message().unwrap() {
        if m.channel.topic.ends_with("track/tracks") {
            track = Some(serde_json::from_slice::<psi_msgs::ObjectTrack>(&m.data).unwrap());
        }
    }
    let track = track.expect("a track in the recording");
    assert_eq!(track.frames.len() as u32, live.info.frames);
    let tracked = track.count(psi_msgs::FrameStatus::Tracked);
    assert!(
        tracked * 10 >= track.frames.len() * 8,
        "{tracked} of {} frames tracked: {:?}",
        track.frames.len(),
        track.frames.iter().map(|f| f.status).collect::<Vec<_>>()
    );

    // A segmenter that never answers: an error naming the topic, after `mask_wait_s`.
    let ep = format!("tcp/127.0.0.1:{}", common::free_port());
    let camera = fake_camera(&py, &ep, &episode, "4", &[]);
    let rec = dir.path().join("silent.mcap");
    let graph = live_graph(
        dir.path(),
        &ep,
        &format!("mask_topic: \"{topic}\", mask_wait_s: 0.5"),
        &rec,
    );
    let o = psi(&["run", graph.to_str().unwrap(), "-q"]);
    let _ = common::finish(camera, std::time::Duration::from_secs(40));
    let e = text(&o.stderr);
    assert!(!o.status.success(), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(e.contains(topic) && e.contains("frame 0"), "{e}");
}
