//! Property: a robot description (URDF and `robot.yaml`) damaged in any way builds a robot
//! whose forward kinematics at home is finite, or fails naming the file; never a panic.

use std::path::Path;

use psi_robot::Robot;
use psi_testkit::{check, mutated_text};

#[test]
fn robot_descriptions_mutated_build_a_robot_or_name_the_file() {
    let urdf = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/panda/robot.urdf"),
    )
    .unwrap();
    let yaml = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/panda/robot.yaml"),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let robot = dir.path().join("arm");
    std::fs::create_dir_all(&robot).unwrap();
    let load = |urdf: &str, yaml: &str| -> Result<(), String> {
        std::fs::write(robot.join("robot.urdf"), urdf).map_err(|e| e.to_string())?;
        std::fs::write(robot.join("robot.yaml"), yaml).map_err(|e| e.to_string())?;
        match Robot::load(robot.to_str().unwrap()) {
            Ok(r) => {
                let home = r.home().to_vec();
                let t = r.tcp_pose(&home);
                if t.translation.vector.iter().all(|v| v.is_finite()) {
                    Ok(())
                } else {
                    Err("a robot whose TCP at home is not finite".into())
                }
            }
            Err(e)
                if e.to_string().contains("robot.urdf") || e.to_string().contains("robot.yaml") =>
            {
                Ok(())
            }
            Err(e) => Err(format!("the error does not name the file: {e}")),
        }
    };
    load(&urdf, &yaml).unwrap();
    check("urdf", mutated_text(&urdf), |u| load(&u, &yaml));
    check("robot.yaml", mutated_text(&yaml), |y| load(&urdf, &y));
}
