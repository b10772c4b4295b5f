//! The Imitate step through the `psi` binary: a graph that builds the training set and
//! trains, `psi train` on the dataset file it wrote, `psi predict` on an episode folder.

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

#[test]
fn the_imitate_graph_writes_a_dataset_and_a_policy_that_train_and_predict_use() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("pp.safetensors");
    let policy = d.path().join("policy");
    let (data_set, policy_set) = (
        format!("dataset.config.path={}", data.display()),
        format!("train.config.out={}", policy.parent().unwrap().display()),
    );
    let imitate = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/imitate.yaml");
    let mut args = vec!["run", imitate, "-q"];
    for set in [
        "capture.config.tasks=[pick-place]",
        "capture.config.episodes=4",
        "capture.config.width=160",
        "capture.config.height=120",
        "capture.config.hard_rate=0",
        &data_set,
        &policy_set,
        "job.config.epochs_scale=0.01",
        "job.config.width=32",
        "job.config.height=24",
    ] {
        args.extend(["--set", set]);
    }
    let o = psi(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        policy.join("policy.safetensors").exists()
            && policy.join("loss.png").exists()
            && policy.join("checkpoint.json").exists()
    );
    let ckpt: serde_json::Value =
        serde_json::from_slice(&std::fs::read(policy.join("checkpoint.json")).unwrap()).unwrap();
    // 10 epochs of L_traj, 5 of L_grasp: every epoch's loss is recorded.
    assert_eq!(ckpt["history"].as_array().unwrap().len(), 15);
    assert_eq!(ckpt["stage"], 2);

    // The dataset file trains again without the pipeline, reports held-out error, and the
    // same seed gives the same run, on all cores or on one thread.
    let run_train = |out: &str, threads: Option<&str>| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_psi"));
        if let Some(n) = threads {
            cmd.env("RAYON_NUM_THREADS", n);
        }
        let o = cmd
            .args([
                "train",
                "--dataset",
                data.to_str().unwrap(),
                "--out",
                d.path().join(out).to_str().unwrap(),
                "--epochs-scale",
                "0.01",
                "--width",
                "32",
                "--height",
                "24",
                "--holdout",
                "1",
                "--unfiltered",
                "--json",
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let a = run_train("a", None);
    let b = run_train("b", Some("1"));
    assert_eq!(a["samples"], 3);
    let h = &a["held_out"];
    assert_eq!(h["samples"], 1);
    let (p, m) = (
        h["policy"]["translation_m"].as_f64().unwrap(),
        h["mean_trajectory"]["translation_m"].as_f64().unwrap(),
    );
    assert!(p.is_finite() && p > 0.0 && m.is_finite() && m > 0.0, "{h}");
    assert_eq!(a["final_trajectory_loss"], b["final_trajectory_loss"]);
    assert_eq!(a["held_out"], b["held_out"]);
    let weights = |out: &str| std::fs::read(d.path().join(out).join("policy.safetensors")).unwrap();
    assert!(
        weights("a") == weights("b"),
        "one thread trained other weights"
    );

    // And on another CPU (gemm's AVX2 kernels with another cache, burn-flex's 8-lane SIMD):
    // the same file, byte for byte, since psi_imitate::product fixes the order of every sum.
    // At 64×48 and base width 16, where the build before it trained other weights there.
    match common::on_other_cpu(Path::new(env!("CARGO_BIN_EXE_psi"))) {
        Ok(emulated) => {
            // The weights, and what the run reports but its times and folder (its losses).
            let train = |mut cmd: Command, out: &str| {
                let o = cmd
                    .args(["train", "--dataset", data.to_str().unwrap(), "--out"])
                    .arg(d.path().join(out))
                    .args(["--epochs-scale", "0.01", "--channels", "16", "--json"])
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{out}: {}", text(&o.stderr));
                let mut report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
                for key in ["checkpoint", "seconds", "stage_seconds"] {
                    report.as_object_mut().unwrap().remove(key);
                }
                (weights(out), report)
            };
            let (here, reported) = train(Command::new(env!("CARGO_BIN_EXE_psi")), "here");
            let (there, reported_there) = train(emulated, "other-cpu");
            assert!(here == there, "the emulated CPU trained other weights");
            assert_eq!(reported, reported_there);
        }
        Err(why) => eprintln!("skipped the other CPU: {why}"),
    }

    // Prediction on an episode folder at the capture's full resolution.
    let eps = d.path().join("eps");
    let o = psi(&[
        "demo",
        "generate",
        "--task",
        "pick-place",
        "--seed",
        "40",
        "--out",
        eps.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = psi(&[
        "predict",
        "--checkpoint",
        policy.to_str().unwrap(),
        eps.join("pick-place-000040").to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["waypoints"].as_array().unwrap().len(), 16);
    // The same prediction on the other CPU (all but its time).
    if let Ok(mut emulated) = common::on_other_cpu(Path::new(env!("CARGO_BIN_EXE_psi"))) {
        let o = emulated
            .args(["predict", "--checkpoint"])
            .arg(&policy)
            .arg(eps.join("pick-place-000040"))
            .arg("--json")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o.stderr));
        let mut w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for p in [&mut v, &mut w] {
            p.as_object_mut().unwrap().remove("inference_ms");
        }
        assert_eq!(v, w, "the emulated CPU predicted otherwise");
    }
    let probs = v["grasp_probabilities"].as_array().unwrap();
    assert_eq!(probs.len(), 8);
    assert!(
        probs
            .iter()
            .all(|p| (0.0..=1.0).contains(&p.as_f64().unwrap()))
    );

    // The same policy as an operator: one prediction per captured episode, recorded.
    let rec = d.path().join("predict.mcap");
    let graph = format!(
        "name: predict\ntransport: inproc\nnodes:\n  - id: capture\n    operator: capture.synthetic\n    config: {{tasks: [pick-place], episodes: 2, seed: 40, width: 160, height: 120}}\n  - id: policy\n    operator: imitate.policy\n    config: {{checkpoint: {}}}\n    inputs: {{episode: capture/episode, color: capture/color, mask: capture/mask}}\n  - id: record\n    operator: record.mcap\n    config: {{path: {}}}\n    inputs: {{in: [policy/predictions]}}\n",
        policy.display(),
        rec.display()
    );
    let g = d.path().join("predict.yaml");
    std::fs::write(&g, graph).unwrap();
    let o = psi(&["run", g.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut r = psi_record::Reader::open(&rec).unwrap();
    let mut names = Vec::new();
    while let Some(m) = r.next_message().unwrap() {
        let p: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(
            (
                p["waypoints"].as_array().unwrap().len(),
                p["grasp_probabilities"].as_array().unwrap().len()
            ),
            (16, 8)
        );
        names.push(p["name"].as_str().unwrap().to_string());
    }
    names.sort();
    assert_eq!(names, ["pick-place-000040", "pick-place-000041"]);
}

#[test]
fn bad_inputs_name_the_file() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("nothing.safetensors");
    let o = psi(&["train", "--dataset", missing.to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o.stderr).contains("nothing.safetensors"),
        "{}",
        text(&o.stderr)
    );
    let junk = d.path().join("junk.safetensors");
    std::fs::write(&junk, b"\x08\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    let o = psi(&["train", "--dataset", junk.to_str().unwrap()]);
    assert!(
        !o.status.success()
            && text(&o.stderr).contains("junk.safetensors")
            && text(&o.stderr).contains("not a PSI dataset"),
        "{}",
        text(&o.stderr)
    );
    let o = psi(&[
        "predict",
        "--checkpoint",
        junk.to_str().unwrap(),
        d.path().to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o.stderr).contains("junk.safetensors"),
        "{}",
        text(&o.stderr)
    );
}
