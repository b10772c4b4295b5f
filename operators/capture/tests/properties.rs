//! Property: an episode folder with any of its files damaged (`scene_camera.json`,
//! `scene_gt.json`, `psi.json`, a color, depth or mask PNG) opens and reads, or fails with an
//! error naming the folder or file; never a panic.

use std::path::{Path, PathBuf};

use psi_capture::folder::{EpisodeFolder, EpisodeWriter};
use psi_capture::scene::Task;
use psi_capture::synth::{EpisodeOptions, RgbdFrame, SyntheticEpisode};
use psi_testkit::proptest::prelude::*;
use psi_testkit::{check, mutated, mutated_text};

fn write(dir: &Path) {
    let options = EpisodeOptions {
        width: 64,
        height: 48,
        ..Default::default()
    };
    let mut e = SyntheticEpisode::new(Task::Pour, 3, &options);
    let info = e.info(0, 0);
    let mut w = EpisodeWriter::create(dir, &info).unwrap();
    for f in 0..e.frames() {
        let mut frame = RgbdFrame::default();
        e.render(f, &mut frame);
        w.write_frame(&frame).unwrap();
    }
    w.finish(Some(&e.ground_truth(0)), Some(3)).unwrap();
}

/// The folder's metadata files and the first image of each image folder.
fn targets(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()) {
        if e.is_dir() {
            let mut images: Vec<PathBuf> = std::fs::read_dir(&e)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            images.sort();
            out.extend(images.into_iter().take(1));
        } else {
            out.push(e);
        }
    }
    out.sort();
    out
}

#[test]
fn episode_folders_with_a_damaged_file_open_or_name_it() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("pour-3");
    write(&dir);
    let files = targets(&dir);
    assert!(files.len() >= 6, "{files:?}");
    for file in files {
        let valid = std::fs::read(&file).unwrap();
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        let damaged: BoxedStrategy<Vec<u8>> = if name.ends_with(".json") {
            mutated_text(std::str::from_utf8(&valid).unwrap())
                .prop_map(String::into_bytes)
                .boxed()
        } else {
            mutated(valid.clone()).boxed()
        };
        check(&format!("episode folder ({name})"), damaged, |bytes| {
            std::fs::write(&file, &bytes).map_err(|e| e.to_string())?;
            let result = EpisodeFolder::open(&dir).and_then(|f| {
                for n in 0..(f.info.frames as usize).min(2) {
                    f.read_frame(n)?;
                }
                Ok(())
            });
            match result {
                Err(e) if !e.to_string().contains("pour-3") => {
                    Err(format!("the error does not name the folder: {e}"))
                }
                _ => Ok(()),
            }
        });
        std::fs::write(&file, &valid).unwrap();
    }
}
