//! Task criteria: shipped in the binary, and a user's folder that lacks a task's file is an
//! error naming it, never a silent label without the task's check.

use psi_msgs::{ObjectTrajectory, Pose};
use psi_simulate::TaskCriterion;
use psi_simulate::operator::{LabelConfig, Labeler};

fn still_pour(frames: usize) -> ObjectTrajectory {
    let pose = Pose {
        translation: [0.45, 0.0, 0.1],
        rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    ObjectTrajectory {
        episode: 0,
        name: "pour-000000".into(),
        task: Some("pour".into()),
        fps: 10.0,
        poses: vec![pose; frames],
        object_radius_m: 0.033,
        object_height_m: 0.12,
        source: "ground-truth".into(),
        obstacles: Vec::new(),
    }
}

#[test]
fn the_shipped_criteria_are_built_in_and_unknown_tasks_are_named() {
    for task in ["pick-place", "pour", "stir", "draw"] {
        assert!(TaskCriterion::shipped(task).is_ok(), "{task}");
    }
    let e = TaskCriterion::shipped("juggle").unwrap_err().to_string();
    assert!(e.contains("juggle") && e.contains("pick-place"), "{e}");
}

#[test]
fn a_criteria_folder_without_the_tasks_file_is_an_error_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    // Only pick-place's criterion in the user's folder.
    std::fs::write(
        d.path().join("pick-place.yaml"),
        include_str!("../../../configs/tasks/pick-place.yaml"),
    )
    .unwrap();
    let labeler = Labeler::new(&LabelConfig {
        criteria: Some(d.path().to_path_buf()),
        ..LabelConfig::default()
    })
    .unwrap();
    let e = labeler.label(&still_pour(5)).unwrap_err().to_string();
    assert!(e.contains("pour.yaml") && e.contains("pour-000000"), "{e}");
    // The shipped criteria label it.
    let shipped = Labeler::new(&LabelConfig::default()).unwrap();
    assert!(shipped.label(&still_pour(5)).is_ok());
}
