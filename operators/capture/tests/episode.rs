//! Episode folders: complete, deterministic, and consistent with their ground truth.

use std::collections::BTreeMap;
use std::path::Path;

use psi_capture::episode::generate;
use psi_capture::scene::Task;
use psi_capture::synth::EpisodeOptions;

fn small() -> EpisodeOptions {
    EpisodeOptions {
        width: 160,
        height: 120,
        ..Default::default()
    }
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for sub in ["", "rgb", "depth", "mask_visib"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.is_file() {
                out.insert(
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn the_same_seed_gives_byte_identical_episodes_and_another_seed_does_not() {
    let d = tempfile::tempdir().unwrap();
    let a = generate(Task::Pour, 11, &small(), &d.path().join("a")).unwrap();
    let b = generate(Task::Pour, 11, &small(), &d.path().join("b")).unwrap();
    let c = generate(Task::Pour, 12, &small(), &d.path().join("c")).unwrap();
    assert_eq!(a.frames, b.frames);
    assert_eq!(files(&a.dir), files(&b.dir));
    assert_ne!(files(&a.dir), files(&c.dir));
}

#[test]
fn every_task_writes_a_complete_bop_folder() {
    let d = tempfile::tempdir().unwrap();
    for task in Task::ALL {
        let e = generate(task, 1, &small(), &d.path().join(task.name())).unwrap();
        // 30 fps, 3–6 s of motion.
        assert!(
            (80..=190).contains(&e.frames),
            "{task:?}: {} frames",
            e.frames
        );
        let f = files(&e.dir);
        for i in [0, e.frames - 1] {
            for name in [
                format!("rgb/{i:06}.png"),
                format!("depth/{i:06}.png"),
                format!("mask_visib/{i:06}_000000.png"),
            ] {
                assert!(f.contains_key(&name), "{task:?}: missing {name}");
            }
        }
        let psi: serde_json::Value = serde_json::from_slice(&f["psi.json"]).unwrap();
        assert_eq!(psi["task"], task.name());
        assert_eq!(psi["frames"], e.frames);
        let (gu, gv) = (e.goal_px[0], e.goal_px[1]);
        assert!(
            (0.0..160.0).contains(&gu) && (0.0..120.0).contains(&gv),
            "{task:?}: goal point ({gu}, {gv}) in the image"
        );
        let cams: serde_json::Value = serde_json::from_slice(&f["scene_camera.json"]).unwrap();
        assert_eq!(cams.as_object().unwrap().len(), e.frames);
        assert_eq!(cams["0"]["cam_K"].as_array().unwrap().len(), 9);
        let gt: serde_json::Value = serde_json::from_slice(&f["scene_gt.json"]).unwrap();
        let t = gt["0"][0]["cam_t_m2c"].as_array().unwrap();
        let z_mm = t[2].as_f64().unwrap();
        assert!(
            (300.0..1500.0).contains(&z_mm),
            "{task:?}: object {z_mm} mm in front of the camera"
        );
    }
}

#[test]
fn the_mask_covers_the_objects_depth_at_its_ground_truth_pose() {
    let d = tempfile::tempdir().unwrap();
    let e = generate(
        Task::PickPlace,
        4,
        &EpisodeOptions {
            noise: psi_capture::DepthNoise::off(),
            hard_rate: 0.0,
            ..small()
        },
        &d.path().join("e"),
    )
    .unwrap();
    let gt: serde_json::Value =
        serde_json::from_slice(&std::fs::read(e.dir.join("scene_gt.json")).unwrap()).unwrap();
    let mask = image::open(e.dir.join("mask_visib/000000_000000.png"))
        .unwrap()
        .to_luma8();
    let depth = image::open(e.dir.join("depth/000000.png"))
        .unwrap()
        .to_luma16();
    let z_mm = gt["0"][0]["cam_t_m2c"][2].as_f64().unwrap();
    let inside: Vec<f64> = mask
        .pixels()
        .zip(depth.pixels())
        .filter(|(m, _)| m.0[0] == 255)
        .map(|(_, d)| d.0[0] as f64)
        .collect();
    assert!(
        inside.len() > 30,
        "the bottle is visible in the first frame: {} px",
        inside.len()
    );
    let mean = inside.iter().sum::<f64>() / inside.len() as f64;
    // The bottle's base centre is the model origin; its visible surface is within ~25 cm.
    assert!(
        (mean - z_mm).abs() < 250.0,
        "mask depth {mean} mm vs pose {z_mm} mm"
    );
}
