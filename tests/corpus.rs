//! The malformed inputs of `tests/corpus/` handed to the `psi` binary as a user would: every
//! command exits 2 with a message naming the file, never 101 (a panic) or a signal; and
//! episode folders damaged at test time (a generated episode with one file broken).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::text;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Run `psi args` (at most 60 s; it is ours to kill): exit code and stderr.
fn psi(args: &[&str]) -> (Option<i32>, String) {
    let child = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .current_dir(root())
        .env("NO_COLOR", "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("psi starts");
    let o = common::finish(child, Duration::from_secs(60));
    (o.status.code(), text(&o.stderr))
}

/// `args` must exit 2 with stderr naming `names`.
fn refused(args: &[&str], names: &str) {
    let (code, err) = psi(args);
    assert_eq!(
        code,
        Some(2),
        "psi {}: exit {code:?}\n{err}",
        args.join(" ")
    );
    assert!(
        err.contains(names),
        "psi {}: the message does not name `{names}`:\n{err}",
        args.join(" ")
    );
    assert!(!err.contains("panicked"), "{err}");
}

const C: &str = "tests/corpus";

#[test]
fn malformed_files_are_refused_naming_them() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["check", "tests/corpus/graph-infinite-peer-timeout.yaml"],
            "graph-infinite-peer-timeout.yaml:3:",
        ),
        (
            &["run", "tests/corpus/graph-infinite-peer-timeout.yaml"],
            "graph-infinite-peer-timeout.yaml:3:",
        ),
        (
            &["check", "tests/corpus/graph-huge-lease-and-queue.yaml"],
            "graph-huge-lease-and-queue.yaml:6:",
        ),
        (
            &["check", "tests/corpus/graph-broken-yaml.yaml"],
            "graph-broken-yaml.yaml",
        ),
        (&["inspect", "tests/corpus/not-mcap.mcap"], "not-mcap.mcap"),
        (
            &[
                "replay",
                "tests/corpus/not-mcap.mcap",
                "--graph",
                "configs/tracks.yaml",
            ],
            "not-mcap.mcap",
        ),
        (
            &[
                "sim",
                "label",
                "--robot",
                "xarm7",
                "--trajectory",
                "tests/corpus/nan.tum",
                "--task",
                "pour",
            ],
            "nan.tum:3",
        ),
        (
            &[
                "sim",
                "label",
                "--robot",
                "xarm7",
                "--trajectory",
                "tests/corpus/centuries.tum",
                "--task",
                "pour",
            ],
            "centuries.tum",
        ),
        (
            &[
                "train",
                "--dataset",
                "tests/corpus/not-safetensors.safetensors",
            ],
            "not-safetensors.safetensors",
        ),
        (
            &["train", "--dataset", "tests/corpus/huge-header.safetensors"],
            "huge-header.safetensors",
        ),
        (
            &["robot", "fk", "tests/corpus/robot-nan"],
            "robot-nan/robot.urdf",
        ),
        // Numbers on the command line that used to panic.
        (&["train", "--bench", "--batch", "0"], "--batch"),
        (
            &["train", "--bench", "--width", "0", "--height", "0"],
            "--width",
        ),
        (
            &["run", "configs/tracks.yaml", "--peer-timeout", "inf"],
            "--peer-timeout",
        ),
        (
            &["run", "configs/tracks.yaml", "--peer-timeout", "1e300"],
            "--peer-timeout",
        ),
    ];
    for (args, names) in cases {
        refused(args, names);
    }
    // A recording cut short is read up to the cut, and says so.
    let (code, err) = psi(&["inspect", &format!("{C}/cut-short.mcap")]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("cut-short.mcap was cut short"), "{err}");
}

#[test]
fn damaged_episode_folders_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = psi(&[
        "demo",
        "generate",
        "--task",
        "pour",
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let episode = std::fs::read_dir(dir.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let ep = episode.to_str().unwrap().to_string();
    let edits: &[(&str, &str, &str)] = &[
        ("psi.json", "\"frames\":", "\"frames\": 4294967295, \"x\":"),
        ("psi.json", "{", "{]"),
        (
            "scene_camera.json",
            "\"cam_K\"",
            "\"cam_K\": [1e999], \"y\"",
        ),
        ("scene_gt.json", "[", "[[[[["),
    ];
    for (file, from, to) in edits {
        let path = episode.join(file);
        let valid = std::fs::read_to_string(&path).unwrap();
        assert!(valid.contains(from), "{file}: {valid}");
        std::fs::write(&path, valid.replacen(from, to, 1)).unwrap();
        for args in [
            vec!["perceive", "track", ep.as_str()],
            vec!["sim", "label", "--robot", "xarm7", "--episode", ep.as_str()],
        ] {
            let (code, err) = psi(&args);
            assert!(
                code == Some(2) && (err.contains(*file) || err.contains(&ep)),
                "psi {} with {file} damaged: exit {code:?}\n{err}",
                args.join(" ")
            );
        }
        std::fs::write(&path, valid).unwrap();
    }
    // A depth PNG that is not a PNG.
    let depth = std::fs::read_dir(episode.join("depth"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::write(&depth, b"\x89PNG not really").unwrap();
    let (code, err) = psi(&["perceive", "track", &ep]);
    assert!(
        code == Some(2) && err.contains("depth"),
        "exit {code:?}\n{err}"
    );
    let _ = Path::new(C);
}
