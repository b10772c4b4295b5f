//! Episode folders: written and read back identically; bad folders named precisely.

use std::path::Path;

use psi_capture::folder::{EpisodeFolder, EpisodeWriter};
use psi_capture::scene::Task;
use psi_capture::synth::{EpisodeOptions, HardCase, RgbdFrame, SyntheticEpisode};

fn small() -> EpisodeOptions {
    EpisodeOptions {
        width: 160,
        height: 120,
        ..Default::default()
    }
}

/// Render an episode in memory and write it; returns the frames.
fn write(
    task: Task,
    seed: u64,
    options: &EpisodeOptions,
    dir: &Path,
) -> (SyntheticEpisode, Vec<RgbdFrame>) {
    let mut e = SyntheticEpisode::new(task, seed, options);
    let info = e.info(0, 0);
    let mut w = EpisodeWriter::create(dir, &info).unwrap();
    let mut frames = Vec::new();
    for f in 0..e.frames() {
        let mut frame = RgbdFrame::default();
        e.render(f, &mut frame);
        w.write_frame(&frame).unwrap();
        frames.push(frame);
    }
    w.finish(Some(&e.ground_truth(0)), Some(seed)).unwrap();
    (e, frames)
}

#[test]
fn a_written_folder_reads_back_as_identical_frames_and_metadata() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("stir");
    let (e, frames) = write(Task::Stir, 9, &small(), &dir);
    let folder = EpisodeFolder::open(&dir).unwrap();
    let mut info = e.info(0, 0);
    // The folder's name is the episode's name when read.
    info.name = "stir".into();
    assert_eq!(folder.info, info);
    assert_eq!(folder.info.frames as usize, frames.len());
    for (f, frame) in frames.iter().enumerate() {
        assert_eq!(&folder.read_frame(f).unwrap(), frame, "frame {f}");
    }
    let truth = e.ground_truth(0);
    let read = folder.ground_truth.as_ref().unwrap();
    assert_eq!(read.object_to_camera.len(), truth.object_to_camera.len());
    for (a, b) in read.object_to_camera.iter().zip(&truth.object_to_camera) {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert_eq!(a.rotation, b.rotation);
        for k in 0..3 {
            // Millimetres on disk, metres in memory.
            assert!(
                (a.translation[k] - b.translation[k]).abs() < 1e-9,
                "{:?} vs {:?}",
                a.translation,
                b.translation
            );
        }
    }
}

#[test]
fn a_bare_bop_folder_is_an_episode_with_its_camera_pose_from_scene_camera() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("bop");
    let (e, frames) = write(Task::PickPlace, 2, &small(), &dir);
    std::fs::remove_file(dir.join("psi.json")).unwrap();
    std::fs::remove_file(dir.join("scene_gt.json")).unwrap();
    // Only the first frame's mask, as a real recording might have.
    for f in 1..frames.len() {
        std::fs::remove_file(dir.join(format!("mask_visib/{f:06}_000000.png"))).unwrap();
    }
    let folder = EpisodeFolder::open(&dir).unwrap();
    assert_eq!(folder.info.task, None);
    assert_eq!(folder.info.fps, 30.0);
    assert_eq!(folder.info.mask_frames, vec![0]);
    assert!(folder.ground_truth.is_none());
    let want = e.info(0, 0).camera_to_base.unwrap();
    let got = folder.info.camera_to_base.unwrap();
    for i in 0..4 {
        for j in 0..4 {
            assert!(
                (want[i][j] - got[i][j]).abs() < 1e-6,
                "camera_to_base[{i}][{j}]: {} vs {}",
                got[i][j],
                want[i][j]
            );
        }
    }
    assert!(folder.read_frame(0).unwrap().mask.is_some());
    assert!(folder.read_frame(1).unwrap().mask.is_none());
}

fn error_of(dir: &Path) -> String {
    match EpisodeFolder::open(dir) {
        Ok(f) => match (0..f.info.frames as usize).try_for_each(|i| f.read_frame(i).map(drop)) {
            Ok(()) => panic!("{} was accepted", dir.display()),
            Err(e) => e.to_string(),
        },
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_missing_or_malformed_file_is_named_with_the_field_at_fault() {
    let d = tempfile::tempdir().unwrap();
    let (_, frames) = write(Task::Draw, 1, &small(), &d.path().join("good"));
    let n = frames.len();
    let fresh = |name: &str| {
        let dir = d.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for sub in ["", "rgb", "depth", "mask_visib"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
            for e in std::fs::read_dir(d.path().join("good").join(sub)).unwrap() {
                let p = e.unwrap().path();
                if p.is_file() {
                    std::fs::copy(&p, dir.join(sub).join(p.file_name().unwrap())).unwrap();
                }
            }
        }
        dir
    };
    let edit = |dir: &Path, file: &str, from: &str, to: &str| {
        let p = dir.join(file);
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains(from), "{file} has no `{from}`");
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    };

    let dir = fresh("no-depth");
    std::fs::remove_file(dir.join(format!("depth/{:06}.png", n - 1))).unwrap();
    let e = error_of(&dir);
    assert!(
        e.contains(&format!("depth/{:06}.png", n - 1)) && e.contains("missing"),
        "{e}"
    );

    let dir = fresh("no-camera");
    std::fs::remove_file(dir.join("scene_camera.json")).unwrap();
    assert!(
        error_of(&dir).contains("scene_camera.json"),
        "{}",
        error_of(&dir)
    );

    let dir = fresh("bad-json");
    edit(&dir, "scene_camera.json", "\"cam_K\": [", "\"cam_K\": [,");
    let e = error_of(&dir);
    assert!(e.contains("scene_camera.json:3:"), "file:line:column: {e}");

    let dir = fresh("short-k");
    edit(
        &dir,
        "scene_camera.json",
        "\"cam_K\": [",
        "\"cam_K\": [1.0, ",
    );
    let e = error_of(&dir);
    assert!(
        e.contains("scene_camera.json")
            && e.contains("0.cam_K")
            && e.contains("expected 9 numbers, found 10"),
        "{e}"
    );

    let dir = fresh("bad-task");
    edit(&dir, "psi.json", "\"draw\"", "\"juggle\"");
    let e = error_of(&dir);
    assert!(
        e.contains("psi.json") && e.contains("`task`") && e.contains("juggle"),
        "{e}"
    );

    let dir = fresh("bad-transform");
    let p = dir.join("psi.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["camera_to_base"][0][0] = serde_json::json!(2.0);
    std::fs::write(&p, v.to_string()).unwrap();
    let e = error_of(&dir);
    assert!(
        e.contains("psi.json") && e.contains("camera_to_base") && e.contains("not a rotation"),
        "{e}"
    );

    let dir = fresh("bad-gt");
    edit(
        &dir,
        "scene_gt.json",
        "\"cam_t_m2c\": [",
        "\"cam_t_m2c\": [\"x\", ",
    );
    let e = error_of(&dir);
    assert!(
        e.starts_with(&format!("{}:", dir.join("scene_gt.json").display())),
        "{e}"
    );

    let dir = fresh("corrupt-png");
    std::fs::write(dir.join("rgb/000002.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("rgb/000002.png"), "{e}");

    let dir = fresh("8-bit-depth");
    let rgb = image::open(dir.join("rgb/000001.png")).unwrap().to_luma8();
    rgb.save(dir.join("depth/000001.png")).unwrap();
    let e = error_of(&dir);
    assert!(
        e.contains("depth/000001.png") && e.contains("16-bit"),
        "{e}"
    );

    let dir = fresh("frames");
    edit(
        &dir,
        "psi.json",
        &format!("\"frames\": {n}"),
        "\"frames\": 7",
    );
    let e = error_of(&dir);
    assert!(
        e.contains("`frames`") && e.contains(&format!("lists {n}")),
        "{e}"
    );
}

/// Object pixels of frame `f` with depth, and in the mask.
fn object_depth(frame: &RgbdFrame) -> (usize, usize) {
    let mask = frame.mask.as_ref().unwrap();
    let on: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] > 0).collect();
    (
        on.iter().filter(|&&i| frame.depth_mm[i] > 0).count(),
        on.len(),
    )
}

#[test]
fn fast_motion_blurs_and_empties_the_objects_depth_and_occlusion_hides_it() {
    let opts = EpisodeOptions {
        hard_rate: 0.0,
        ..small()
    };
    let frames = |options: &EpisodeOptions| {
        let mut e = SyntheticEpisode::new(Task::PickPlace, 5, options);
        (0..e.frames())
            .map(|f| {
                let mut frame = RgbdFrame::default();
                e.render(f, &mut frame);
                frame
            })
            .collect::<Vec<_>>()
    };
    let calm = frames(&opts);
    let fast = frames(&EpisodeOptions {
        force_hard: Some(HardCase::FastMotion),
        ..opts.clone()
    });
    // On the calm episode nearly every object pixel has depth; the hasty one has frames where
    // most of the object's depth is gone.
    let worst = |fs: &[RgbdFrame]| {
        fs.iter()
            .map(object_depth)
            .filter(|(_, n)| *n > 20)
            .map(|(d, n)| d as f64 / n as f64)
            .fold(1.0, f64::min)
    };
    assert!(
        worst(&calm) > 0.7,
        "calm: worst frame keeps {:.2} of the object's depth",
        worst(&calm)
    );
    assert!(
        worst(&fast) < 0.5,
        "fast: worst frame keeps {:.2} of the object's depth",
        worst(&fast)
    );
    // Heavy occlusion: the visible object is a fraction of what it is unoccluded.
    let occluded = frames(&EpisodeOptions {
        force_hard: Some(HardCase::Occlusion),
        ..opts.clone()
    });
    let visible = |fs: &[RgbdFrame]| fs.iter().map(|f| object_depth(f).1).sum::<usize>() as f64;
    let ratio = visible(&occluded) / visible(&calm);
    assert!(
        ratio < 0.6,
        "occluded episode shows {ratio:.2} of the object"
    );
}

#[test]
fn hard_cases_come_at_the_configured_rate() {
    let count = |rate: f32| {
        (0..200)
            .filter(|&s| {
                SyntheticEpisode::new(
                    Task::Pour,
                    s,
                    &EpisodeOptions {
                        hard_rate: rate,
                        width: 16,
                        height: 16,
                        ..Default::default()
                    },
                )
                .hard
                .is_some()
            })
            .count()
    };
    assert_eq!(count(0.0), 0);
    let n = count(0.08);
    assert!((6..=28).contains(&n), "{n} of 200 at 8%");
    assert_eq!(count(1.0), 200);
}

#[test]
fn the_pretraining_set_varies_the_objects_shape() {
    let names: std::collections::BTreeSet<String> = (0..24)
        .map(|s| {
            SyntheticEpisode::new(
                Task::PickPlace,
                s,
                &EpisodeOptions {
                    pretraining: true,
                    width: 16,
                    height: 16,
                    ..Default::default()
                },
            )
            .scene
            .object
            .name
        })
        .collect();
    assert!(names.len() >= 3, "{names:?}");
    assert!(!names.contains("bottle"));
}

#[test]
fn a_users_mesh_replaces_the_object_and_is_what_the_mask_shows() {
    let d = tempfile::tempdir().unwrap();
    // A 10 cm cube, as OBJ.
    let obj = "v -0.05 -0.05 0\nv 0.05 -0.05 0\nv 0.05 0.05 0\nv -0.05 0.05 0\nv -0.05 -0.05 0.1\nv 0.05 -0.05 0.1\nv 0.05 0.05 0.1\nv -0.05 0.05 0.1\n\
               f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";
    let path = d.path().join("cube.obj");
    std::fs::write(&path, obj).unwrap();
    let mesh = psi_capture::meshio::load(&path, 1.0).unwrap();
    let options = EpisodeOptions {
        object_mesh: Some(psi_capture::synth::ObjectMesh {
            path: path.display().to_string(),
            mesh,
        }),
        hard_rate: 0.0,
        ..small()
    };
    let mut e = SyntheticEpisode::new(Task::PickPlace, 3, &options);
    assert_eq!(e.scene.object.name, "cube");
    assert!((e.scene.object_height - 0.1).abs() < 1e-6);
    assert_eq!(
        e.info(0, 0).mesh.as_deref(),
        Some(path.display().to_string().as_str())
    );
    let mut frame = RgbdFrame::default();
    e.render(0, &mut frame);
    let bottle = {
        let mut b = SyntheticEpisode::new(
            Task::PickPlace,
            3,
            &EpisodeOptions {
                hard_rate: 0.0,
                ..small()
            },
        );
        let mut f = RgbdFrame::default();
        b.render(0, &mut f);
        f
    };
    assert_ne!(
        object_depth(&frame).1,
        object_depth(&bottle).1,
        "the cube's mask differs from the bottle's"
    );
    assert!(object_depth(&frame).1 > 20);
}

#[test]
fn a_relative_mesh_in_psi_json_names_a_file_beside_the_episode() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("ep");
    write(Task::PickPlace, 4, &small(), &dir);
    let psi_json = dir.join("psi.json");
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&psi_json).unwrap()).unwrap();
    meta["mesh"] = "mesh.ply".into();
    std::fs::write(&psi_json, serde_json::to_vec(&meta).unwrap()).unwrap();
    let folder = EpisodeFolder::open(&dir).unwrap();
    assert_eq!(
        folder.info.mesh.as_deref().map(Path::new),
        Some(dir.join("mesh.ply").as_path())
    );
    // An absolute one is kept.
    meta["mesh"] = "/data/mesh.ply".into();
    std::fs::write(&psi_json, serde_json::to_vec(&meta).unwrap()).unwrap();
    let folder = EpisodeFolder::open(&dir).unwrap();
    assert_eq!(folder.info.mesh.as_deref(), Some("/data/mesh.ply"));
}
