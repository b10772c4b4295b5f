//! Property: a dataset file or a policy checkpoint (both safetensors with psi metadata)
//! damaged in any way loads or fails naming the file; never a panic, and never a network
//! sized from metadata the weights do not back.

use std::path::Path;

use psi_imitate::dataset::{Dataset, TrainingSample};
use psi_imitate::net::{Policy, PolicyConfig, WAYPOINTS};
use psi_imitate::trainer::{CheckpointInfo, TrainConfig, load_policy_bytes, policy_safetensors};
use psi_testkit::{check, mutated};

fn dataset() -> Vec<u8> {
    let (w, h) = (8, 8);
    let mut ds = Dataset::new(w, h, 4, Some("xarm7".into()));
    for i in 0..3u8 {
        ds.push(TrainingSample {
            episode: format!("pour-{i}"),
            task: Some("pour".into()),
            source: "icp".into(),
            image: vec![i; w * h * 3],
            mask: vec![1; w * h],
            goal: [0.5, 0.25],
            trajectory: [[0.1; 6]; WAYPOINTS],
            grasp: vec![1.0, 0.0, 1.0, 0.0],
            kept: true,
        })
        .unwrap();
    }
    ds.to_bytes()
}

#[test]
fn dataset_files_mutated_load_or_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.safetensors");
    check("dataset safetensors", mutated(dataset()), |bytes| {
        std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
        match Dataset::load(&path) {
            Ok(_) => Ok(()),
            Err(e) if e.to_string().contains("d.safetensors") => Ok(()),
            Err(e) => Err(format!("the error does not name the file: {e}")),
        }
    });
}

#[test]
fn checkpoints_mutated_load_or_name_the_file() {
    let device = psi_imitate::Device::flex();
    let cfg = PolicyConfig {
        width: 16,
        height: 12,
        anchors: 4,
        base_channels: 2,
        fuser_dim: 8,
        trajectory_dim: 8,
        grasp_dim: 4,
        goal_dim: 4,
        ..PolicyConfig::default()
    };
    let info = CheckpointInfo {
        config: TrainConfig {
            policy: cfg.clone(),
            ..TrainConfig::default()
        },
        stage: 0,
        epoch: 0,
        dataset_digest: String::new(),
        dataset_samples: 0,
        init: None,
        psi_version: String::new(),
        batch_order: psi_imitate::train::BatchOrder::new(0),
        history: Vec::new(),
    };
    let valid = policy_safetensors(&Policy::seeded(&cfg, 0, &device), &info).unwrap();
    let what = Path::new("p.safetensors");
    load_policy_bytes(&valid, what, &device).unwrap();
    check(
        "policy checkpoint",
        mutated(valid),
        |bytes| match load_policy_bytes(&bytes, what, &device) {
            Ok(_) => Ok(()),
            Err(e) if e.to_string().contains("p.safetensors") => Ok(()),
            Err(e) => Err(format!("the error does not name the file: {e}")),
        },
    );
}
