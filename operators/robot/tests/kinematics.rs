//! Kinematics against independent references: MuJoCo's flange poses, finite differences.

use nalgebra::{Isometry3, UnitQuaternion};
use psi_robot::Robot;
use psi_robot::kinematics::pose_from;

fn reference() -> serde_json::Value {
    // A copy of ../shared/reference/fk_vectors.json (flange poses computed independently with
    // MuJoCo), kept in the repository so a clone anywhere can run this test.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/fk_vectors.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect("the reference FK vectors")).unwrap()
}

const MENAGERIE: [(&str, &str); 4] = [
    ("xarm7", "ufactory_xarm7"),
    ("panda", "franka_emika_panda"),
    ("gen3", "kinova_gen3"),
    ("ur5e", "universal_robots_ur5e"),
];

#[test]
fn forward_kinematics_reproduces_mujocos_flange_poses() {
    let r = reference();
    for (name, key) in MENAGERIE {
        let robot = Robot::load(name).unwrap();
        let vectors = r[key]["vectors"].as_array().unwrap();
        assert!(!vectors.is_empty());
        for v in vectors {
            let q: Vec<f64> = v["q"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let p: Vec<f64> = v["flange"]["pos_base"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let w: Vec<f64> = v["flange"]["quat_base"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let want = pose_from([p[0], p[1], p[2]], [w[0], w[1], w[2], w[3]]);
            let got = robot.flange_pose(&q);
            let dp = (got.translation.vector - want.translation.vector).norm();
            let dr = got.rotation.angle_to(&want.rotation);
            // The reference rounds to 6 decimals.
            assert!(
                dp < 1e-5 && dr < 1e-4,
                "{name} {}: {dp:.2e} m, {dr:.2e} rad\n got {got}\nwant {want}",
                v["label"]
            );
        }
    }
}

#[test]
fn the_jacobian_matches_finite_differences() {
    for name in psi_robot::ROBOTS {
        let robot = Robot::load(name).unwrap();
        let q: Vec<f64> = robot
            .home()
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.1 * (i as f64 - 2.0))
            .collect();
        let (tcp, jac) = robot.tcp_jacobian(&q);
        let h = 1e-6;
        for i in 0..robot.dof() {
            let mut qh = q.clone();
            qh[i] += h;
            let t2: Isometry3<f64> = robot.tcp_pose(&qh);
            let v = (t2.translation.vector - tcp.translation.vector) / h;
            let w = (t2.rotation * tcp.rotation.inverse()).scaled_axis() / h;
            let col = jac.column(i);
            for k in 0..3 {
                assert!(
                    (col[k] - v[k]).abs() < 1e-5,
                    "{name} joint {i}: linear {k}: {} vs {}",
                    col[k],
                    v[k]
                );
                assert!(
                    (col[3 + k] - w[k]).abs() < 1e-5,
                    "{name} joint {i}: angular {k}: {} vs {}",
                    col[3 + k],
                    w[k]
                );
            }
        }
    }
}

#[test]
fn ik_reaches_reachable_poses_and_reports_unreachable_ones() {
    for name in psi_robot::ROBOTS {
        let robot = Robot::load(name).unwrap();
        let mut stats = Default::default();
        // Poses of configurations near home, so reachable by construction.
        for k in 0..4 {
            let q: Vec<f64> = robot
                .home()
                .iter()
                .enumerate()
                .map(|(i, v)| v + 0.25 * ((i + k) as f64).sin())
                .collect();
            let target = robot.tcp_pose(&q);
            let got = psi_robot::ik::solve(&robot, &target, None, &mut stats)
                .unwrap_or_else(|e| panic!("{name} pose {k}: {e:?}"));
            let reached = robot.tcp_pose(&got);
            assert!(
                (reached.translation.vector - target.translation.vector).norm() < 1e-4,
                "{name} pose {k}"
            );
            for (j, v) in robot.joints.iter().zip(&got) {
                assert!(
                    *v >= j.lower - 1e-9 && *v <= j.upper + 1e-9,
                    "{name}: {} at {v} outside its limits",
                    j.name
                );
            }
        }
        // 3 m away: out of every arm's reach.
        let far = Isometry3::from_parts(
            nalgebra::Translation3::new(3.0, 0.0, 0.3),
            UnitQuaternion::identity(),
        );
        let e = psi_robot::ik::solve(&robot, &far, None, &mut stats).unwrap_err();
        assert!(e.position_m > 1.5, "{name}: {e:?}");
    }
}

/// Past the edge of the workspace the controller trades the two errors by their tolerances
/// (2 cm ↔ 0.2 rad): followed toward a target 3 cm beyond the farthest pose IK reaches along
/// the home posture's horizontal direction, the arm ends inside both tolerances by tilting the
/// wrist (here 0.6 cm, 0.08 rad), where weighting the orientation as 0.5 m/rad held it and
/// stayed 2.4 cm off.
#[test]
fn past_the_workspace_edge_the_controller_keeps_both_errors_within_their_tolerances() {
    use psi_robot::ik::{ControllerSettings, solve, step};
    use psi_robot::kinematics::pose_error;
    let follow = |robot: &Robot, q0: &[f64], target: &Isometry3<f64>, s: &ControllerSettings| {
        let mut q = q0.to_vec();
        let mut stats = Default::default();
        for _ in 0..200 {
            let dq = step(robot, &q, target, s, &mut stats);
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
        }
        let (dp, dr) = pose_error(&robot.tcp_pose(&q), target);
        (dp.norm(), dr.norm())
    };
    let robot = Robot::load("xarm7").unwrap();
    let home = robot.tcp_pose(robot.home());
    let dir = nalgebra::Vector3::new(home.translation.x, home.translation.y, 0.0).normalize();
    let at =
        |d: f64| Isometry3::from_parts((home.translation.vector + d * dir).into(), home.rotation);
    // The farthest pose along `dir` IK reaches exactly, in 5 mm steps.
    let mut stats = Default::default();
    let (mut edge, mut q_edge) = (0.0, robot.home().to_vec());
    for k in 1..200 {
        let d = 0.005 * k as f64;
        match solve(&robot, &at(d), Some(&q_edge), &mut stats) {
            Ok(q) => (edge, q_edge) = (d, q),
            Err(_) => break,
        }
    }
    assert!(
        edge > 0.05,
        "the home pose should have room to reach out ({edge} m)"
    );
    let target = at(edge + 0.03);
    assert!(
        solve(&robot, &target, Some(&q_edge), &mut stats).is_err(),
        "3 cm past the edge should be out of reach"
    );
    let weighted = follow(&robot, &q_edge, &target, &ControllerSettings::default());
    let old = follow(
        &robot,
        &q_edge,
        &target,
        &ControllerSettings {
            orientation_weight: 0.5,
            ..Default::default()
        },
    );
    assert!(
        weighted.0 <= 0.02 && weighted.1 <= 0.2,
        "by the tolerances: {weighted:?} (0.5 m/rad: {old:?})"
    );
    assert!(
        old.0 > 0.02,
        "at 0.5 m/rad the arm should stay out of the position tolerance: {old:?}"
    );
}
