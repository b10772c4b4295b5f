//! psi's CDR against an independent implementation's: the Python `rosbags` library decodes the
//! `trajectory_msgs/JointTrajectory` psi commands and encodes the `sensor_msgs/JointState` a
//! driver reads back. Needs Python with `rosbags` (`PSI_PYTHON`; `.ci/run` installs it, and
//! with `PSI_REQUIRE_INTEROP` set the test cannot be skipped).

use std::path::PathBuf;
use std::process::Command;

use psi_msgs::{GripperCommand, JointTrajectoryPoint};
use psi_ros::msg::{Header2, JointState, JointTrajectory};
use psi_ros::wire::{Wire, encode_cdr};

fn python() -> Option<String> {
    let py = std::env::var("PSI_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import rosbags, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(py);
    }
    assert!(
        std::env::var_os("PSI_REQUIRE_INTEROP").is_none(),
        "PSI_REQUIRE_INTEROP is set but `{py}` cannot import rosbags"
    );
    eprintln!("skipping: `{py}` cannot import rosbags (pip install rosbags numpy)");
    None
}

fn script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/interop/ros_cdr.py")
}

#[test]
fn a_commanded_trajectory_decodes_in_rosbags_and_a_joint_state_from_it_in_psi() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let psi = psi_msgs::JointTrajectory {
        episode: 3,
        name: "pick-place-000003".into(),
        robot: "xarm7".into(),
        joint_names: vec!["joint1".into(), "joint2".into()],
        points: vec![
            JointTrajectoryPoint {
                positions: vec![0.0, -0.5],
                velocities: vec![0.0, 0.0],
                time_from_start_s: 0.0,
            },
            JointTrajectoryPoint {
                positions: vec![0.125, -0.25],
                velocities: vec![0.0, 0.0],
                time_from_start_s: 3.25,
            },
        ],
        gripper: vec![GripperCommand {
            time_from_start_s: 3.25,
            close: true,
        }],
        time_scale: 1.0,
        armed: false,
    };
    let file = dir.path().join("trajectory.cdr");
    std::fs::write(&file, encode_cdr(&JointTrajectory::from_psi(&psi)).unwrap()).unwrap();
    let o = Command::new(&py)
        .arg(script())
        .args(["decode", "trajectory_msgs/msg/JointTrajectory"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["joint_names"], serde_json::json!(["joint1", "joint2"]));
    assert_eq!(
        v["points"][1]["positions"],
        serde_json::json!([0.125, -0.25])
    );
    assert_eq!(v["points"][1]["time_from_start"]["sec"], 3);
    assert_eq!(v["points"][1]["time_from_start"]["nanosec"], 250_000_000);
    assert_eq!(v["header"]["stamp"]["sec"], 0);

    let file = dir.path().join("state.cdr");
    let o = Command::new(&py)
        .arg(script())
        .arg("encode-joint-state")
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let state: JointState<Header2> = Wire::Cdr.decode(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(state.header.frame_id, "base");
    assert_eq!(state.header.stamp.sec, 12);
    // In the arm's joint order, whatever order the driver sends them in.
    let q = state
        .positions_of(&["joint1".into(), "joint2".into()])
        .unwrap();
    assert_eq!(q, vec![-1.5, 0.25]);
    let e = state.positions_of(&["joint7".into()]).unwrap_err();
    assert!(e.contains("joint7"), "{e}");
}
