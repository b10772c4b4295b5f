//! The pipeline's results do not depend on the CPU: an episode rendered, tracked and labelled
//! on an emulated AMD EPYC without AVX-512 (`tests/common/other_cpu.sh`) is the same, byte for
//! byte, as on this machine. Training and prediction are checked the same way in
//! `tests/imitate.rs`. CI installs qemu-user and requires these to run (`PSI_REQUIRE_OTHER_CPU`).

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::text;

fn psi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_psi"))
}

fn ok(what: &str, o: Output) -> Vec<u8> {
    assert!(o.status.success(), "{what}: {}", text(&o.stderr));
    o.stdout
}

/// Every file under `dir`, by its path inside it, with its bytes.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let name = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((name, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn an_episode_renders_tracks_and_labels_the_same_on_another_cpu() {
    let other = |args: &[&str]| -> Result<Output, String> {
        let mut cmd = common::on_other_cpu(Path::new(env!("CARGO_BIN_EXE_psi")))?;
        Ok(cmd.args(args).output().unwrap())
    };
    let d = tempfile::tempdir().unwrap();
    let (here, there) = (d.path().join("here"), d.path().join("there"));
    let capture = |out: &Path| {
        let mut cmd = psi();
        cmd.args(["demo", "generate", "--task", "stir", "--seed", "2"])
            .args(["--width", "160", "--height", "120", "--out"])
            .arg(out);
        cmd
    };
    ok("capture here", capture(&here).output().unwrap());
    let args = capture(&there);
    let args: Vec<&str> = args.get_args().map(|a| a.to_str().unwrap()).collect();
    let o = match other(&args) {
        Ok(o) => o,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    ok("capture on the other CPU", o);
    assert!(
        files(&here) == files(&there),
        "the episode rendered otherwise on the other CPU"
    );

    // Tracking (both trackers: GICP, k-d trees, the pose graph) and labels (kinematic and
    // rapier physics) of the same episode.
    let episode = here.join("stir-000002");
    let episode = episode.to_str().unwrap();
    let track = |method| {
        vec![
            "perceive",
            "track",
            episode,
            "--method",
            method,
            "--erode-radius",
            "0",
            "--min-points",
            "30",
            "--json",
        ]
    };
    let label = |physics| {
        vec![
            "sim",
            "label",
            "--robot",
            "panda",
            "--episode",
            episode,
            "--physics",
            physics,
            "--json",
        ]
    };
    for args in [
        track("model"),
        track("icp"),
        label("kinematic"),
        label("rapier"),
    ] {
        let what = args[..2].join(" ");
        let a = ok(&what, psi().args(&args).output().unwrap());
        let b = ok(&what, other(&args).unwrap());
        assert!(!a.is_empty(), "{what} printed nothing");
        assert!(
            a == b,
            "`psi {}` printed otherwise on the other CPU",
            args.join(" ")
        );
    }
}
