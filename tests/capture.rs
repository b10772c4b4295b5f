//! The capture stage through the `psi` binary: episode folders generated, streamed by
//! `capture.folder` and `capture.synthetic`, recorded, and put back together on the other side.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{assemble, text};
use psi_capture::EpisodeFolder;

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .output()
        .unwrap()
}

fn generate(out: &Path, task: &str, seed: u64, episodes: u64) {
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        task,
        "--episodes",
        &episodes.to_string(),
        "--seed",
        &seed.to_string(),
        "--out",
        out.to_str().unwrap(),
        "--width",
        "160",
        "--height",
        "120",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// Run a graph of `source` (a node's YAML) recorded into an MCAP file; returns the file.
fn stream_to_mcap(dir: &Path, source: &str) -> PathBuf {
    let rec = dir.join("capture.mcap");
    let graph = dir.join("capture.yaml");
    let outputs = [
        "episode",
        "color",
        "depth",
        "mask",
        "calibration",
        "ground_truth",
    ]
    .map(|o| format!("cam/{o}"))
    .join(", ");
    std::fs::write(&graph, format!("name: capture-test\nnodes:\n  - {source}\n  - {{id: rec, operator: record.mcap, config: {{path: {}}}, inputs: {{in: [{outputs}]}}}}\n", rec.display())).unwrap();
    let o = psi(&["run", graph.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    rec
}

#[test]
fn capture_folder_streams_every_frame_of_every_episode_as_it_is_on_disk() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    generate(&demos, "pour", 3, 2);
    let rec = stream_to_mcap(
        d.path(),
        &format!(
            "{{id: cam, operator: capture.folder, config: {{path: {}}}}}",
            demos.display()
        ),
    );
    let (episodes, truth) = assemble(&rec);
    assert_eq!(episodes.len(), 2);
    assert_eq!(truth.len(), 2);
    let mut next_stamp = 0;
    for (i, name) in ["pour-000003", "pour-000004"].iter().enumerate() {
        let folder = EpisodeFolder::open(&demos.join(name)).unwrap();
        let e = &episodes[i];
        assert_eq!(e.info.name, *name);
        assert_eq!(e.info.episode, i as u32);
        // Episodes follow each other in time.
        assert_eq!(e.info.first_stamp_ns, next_stamp);
        next_stamp = e.info.end_stamp_ns();
        assert_eq!(e.info.task.as_deref(), Some("pour"));
        assert_eq!(e.info.camera, folder.info.camera);
        assert_eq!(e.frames.len(), folder.info.frames as usize);
        for (f, frame) in e.frames.iter().enumerate() {
            assert_eq!(frame, &folder.read_frame(f).unwrap(), "{name} frame {f}");
        }
        assert_eq!(
            truth[i].object_to_camera,
            folder.ground_truth.as_ref().unwrap().object_to_camera
        );
    }
}

#[test]
fn capture_synthetic_streams_the_same_pixels_psi_demo_generate_writes() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    generate(&demos, "stir", 8, 1);
    let rec = stream_to_mcap(
        d.path(),
        "{id: cam, operator: capture.synthetic, config: {tasks: [stir], episodes: 1, seed: 8, width: 160, height: 120}}",
    );
    let (episodes, truth) = assemble(&rec);
    assert_eq!(episodes.len(), 1);
    let folder = EpisodeFolder::open(&demos.join("stir-000008")).unwrap();
    let e = &episodes[0];
    assert_eq!(e.info.name, "stir-000008");
    assert_eq!(e.info.goal_point_px, folder.info.goal_point_px);
    assert_eq!(e.info.camera_to_base, folder.info.camera_to_base);
    for (f, frame) in e.frames.iter().enumerate() {
        assert_eq!(frame, &folder.read_frame(f).unwrap(), "frame {f}");
    }
    let on_disk = folder.ground_truth.unwrap().object_to_camera;
    for (a, b) in truth[0].object_to_camera.iter().zip(&on_disk) {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!(
            a.translation
                .iter()
                .zip(&b.translation)
                .all(|(x, y)| (x - y).abs() < 1e-9)
        );
    }
}

#[test]
fn capture_synthetic_streams_the_same_episodes_in_order_on_any_number_of_threads() {
    let d = tempfile::tempdir().unwrap();
    let run = |threads: usize| {
        let dir = d.path().join(format!("t{threads}"));
        std::fs::create_dir_all(&dir).unwrap();
        let rec = stream_to_mcap(
            &dir,
            &format!(
                "{{id: cam, operator: capture.synthetic, config: {{tasks: [pour, draw], episodes: 3, seed: 4, width: 96, height: 72, threads: {threads}}}}}"
            ),
        );
        // In stream order, as the consumer sees them.
        let mut reader = psi_record::Reader::open(&rec).unwrap();
        let mut order = Vec::new();
        while let Some(m) = reader.next_message().unwrap() {
            if m.channel.schema_name() == "psi.msgs.EpisodeInfo" {
                order.push(
                    <psi_msgs::EpisodeInfo as psi_msgs::Payload>::decode(&m.data)
                        .unwrap()
                        .name,
                );
            }
        }
        (order, assemble(&rec))
    };
    let (order1, (one, truth1)) = run(1);
    let (order3, (three, truth3)) = run(3);
    assert_eq!(
        order1,
        [
            "pour-000004",
            "pour-000005",
            "pour-000006",
            "draw-000004",
            "draw-000005",
            "draw-000006"
        ]
    );
    assert_eq!(order3, order1);
    assert_eq!(one.len(), 6);
    for (a, b) in one.iter().zip(&three) {
        assert_eq!(a.info, b.info);
        assert_eq!(a.frames, b.frames, "{}", a.info.name);
    }
    assert_eq!(truth1.len(), truth3.len());
}

#[test]
fn a_broken_episode_folder_fails_the_run_naming_the_file_before_any_frame_goes_out() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    generate(&demos, "draw", 1, 2);
    std::fs::remove_file(demos.join("draw-000002/depth/000010.png")).unwrap();
    let graph = d.path().join("g.yaml");
    std::fs::write(&graph, format!("name: broken\nnodes:\n  - {{id: cam, operator: capture.folder, config: {{path: {}}}}}\n", demos.display())).unwrap();
    let o = psi(&["run", graph.to_str().unwrap(), "-q"]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("draw-000002/depth/000010.png") && err.contains("cam"),
        "{err}"
    );

    std::fs::write(&graph, "name: nowhere\nnodes:\n  - {id: cam, operator: capture.folder, config: {path: /does/not/exist}}\n").unwrap();
    let o = psi(&["check", graph.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("/does/not/exist"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn demo_preview_draws_a_contact_sheet_and_generate_rejects_a_bad_mesh() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    generate(&demos, "pick-place", 2, 1);
    let sheet = d.path().join("sheet.png");
    let o = psi(&[
        "demo",
        "preview",
        demos.join("pick-place-000002").to_str().unwrap(),
        "--out",
        sheet.to_str().unwrap(),
        "--frames",
        "6",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let img = image::open(&sheet).unwrap();
    // Four thumbnails (80×60) a row, color over depth: 2 rows of 4 → 320 × 240.
    assert_eq!((img.width(), img.height()), (320, 240));

    let o = psi(&["demo", "preview", d.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("scene_camera.json"),
        "{}",
        text(&o.stderr)
    );

    let mesh = d.path().join("broken.stl");
    std::fs::write(
        &mesh,
        "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n",
    )
    .unwrap();
    let o = psi(&[
        "demo",
        "generate",
        "--out",
        d.path().join("m").to_str().unwrap(),
        "--object-mesh",
        mesh.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("broken.stl"),
        "{}",
        text(&o.stderr)
    );
}

/// A 7 × 5 × 14 cm carton, standing on its base, faces wound outwards.
const CARTON_OBJ: &str = "v -0.035 -0.025 0\nv 0.035 -0.025 0\nv 0.035 0.025 0\nv -0.035 0.025 0\n\
v -0.035 -0.025 0.14\nv 0.035 -0.025 0.14\nv 0.035 0.025 0.14\nv -0.035 0.025 0.14\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 8 7\nf 4 7 3\nf 1 5 8\nf 1 8 4\n\
f 2 3 7\nf 2 7 6\n";

#[test]
fn masks_lie_inside_the_silhouette_an_independent_projection_of_cam_k_casts() {
    // numpy projects the mesh with the folder's own cam_K and ground-truth poses, pixel
    // centres at integers (OpenCV, BOP): no mask pixel may fall outside the convex hull.
    let Some(py) = common::python_with("numpy, PIL", "numpy pillow") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("carton.obj");
    std::fs::write(&mesh, CARTON_OBJ).unwrap();
    let out = dir.path().join("eps");
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        "pick-place",
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--object-mesh",
        mesh.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let episode = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("scene_gt.json").exists())
        .expect("an episode folder");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/bop_silhouette.py");
    let o = Command::new(&py)
        .arg(&script)
        .arg(&episode)
        .arg(&mesh)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let frames = report["frames"].as_array().unwrap();
    let count = |f: &serde_json::Value, k: &str| f[k].as_u64().unwrap();
    let seen: Vec<_> = frames.iter().filter(|f| count(f, "mask") > 200).collect();
    assert!(
        seen.len() * 2 > frames.len(),
        "{} of {} frames show the carton",
        seen.len(),
        frames.len()
    );
    let outside: u64 = seen.iter().map(|f| count(f, "outside")).max().unwrap();
    assert!(
        outside == 0,
        "a mask pixel outside the silhouette: {frames:?}"
    );
    // The check can fail: half a pixel off, the same masks spill over the silhouette's edge.
    let spill = seen
        .iter()
        .filter(|f| count(f, "outside_half") >= 10)
        .count();
    assert!(
        spill * 10 >= seen.len() * 9,
        "{spill} of {} frames: {frames:?}",
        seen.len()
    );
}
