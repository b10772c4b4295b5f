//! Pairs on hand-made trajectories: where they succeed, and each way they fail.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use psi_robot::Robot;
use psi_simulate::collision::{CollisionWorld, upright_cylinder};
use psi_simulate::{
    AnchorGrid, Failure, HeldObject, PairLabel, PairSettings, TaskCriterion, Trajectory, execute,
};

/// A bottle (r 3.3 cm, 22 cm tall) in an object frame centred on it.
fn bottle() -> HeldObject {
    let (shape, offset) = upright_cylinder(0.033, 0.11);
    HeldObject { shape, offset }
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

/// A can (r 3.3 cm, 12.2 cm tall).
fn can() -> HeldObject {
    let (shape, offset) = upright_cylinder(0.033, 0.061);
    HeldObject { shape, offset }
}

fn run(
    robot: &Robot,
    poses: &[Isometry3<f64>],
    criterion: Option<&TaskCriterion>,
) -> Vec<PairLabel> {
    run_with(robot, poses, &bottle(), criterion)
}

fn run_with(
    robot: &Robot,
    poses: &[Isometry3<f64>],
    object: &HeldObject,
    criterion: Option<&TaskCriterion>,
) -> Vec<PairLabel> {
    let world = CollisionWorld::new(robot, Vec::new());
    let traj = Trajectory { poses, fps: 30.0 };
    let u = Point3::from(poses[0].translation.vector);
    AnchorGrid::default()
        .grasps(&u)
        .iter()
        .map(|a| {
            execute(
                robot,
                &world,
                &traj,
                object,
                a,
                criterion,
                &PairSettings::default(),
            )
            .0
        })
        .collect()
}

/// A min-jerk move of the object centre from `a` to `b` over `s` seconds.
fn carry(a: Vector3<f64>, b: Vector3<f64>, s: f64) -> Vec<Isometry3<f64>> {
    let n = (s * 30.0) as usize;
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let m = t * t * t * (10.0 - 15.0 * t + 6.0 * t * t);
            let p = a + (b - a) * m;
            at(p.x, p.y, p.z)
        })
        .collect()
}

/// A 40 cm carry across the xArm7's front in `s` seconds, held at its end for 0.1 s.
fn sideways_carry(s: f64) -> Vec<Isometry3<f64>> {
    let mut poses = carry(
        Vector3::new(0.40, -0.2, 0.15),
        Vector3::new(0.40, 0.2, 0.15),
        s,
    );
    poses.extend(vec![*poses.last().unwrap(); 3]);
    poses
}

#[test]
fn a_stationary_trajectory_at_a_reachable_spot_succeeds_for_most_anchors() {
    let pick = TaskCriterion::shipped("pick-place").unwrap();
    // A can: short enough that the Panda's short hand clears its top from 50° (the 22 cm
    // bottle's top meets the Panda's wrist, as it would on the real arm).
    for name in psi_robot::ROBOTS {
        let robot = Robot::load(name).unwrap();
        let poses = vec![at(0.40, 0.0, 0.061); 45];
        let labels = run_with(&robot, &poses, &can(), Some(&pick));
        let ok = labels.iter().filter(|l| l.success).count();
        assert!(
            ok >= 5,
            "{name}: {ok} of 8 anchors succeed: {:#?}",
            labels
                .iter()
                .filter(|l| !l.success)
                .map(|l| &l.failure)
                .collect::<Vec<_>>()
        );
    }
    let robot = Robot::load("xarm7").unwrap();
    let labels = run(&robot, &vec![at(0.45, 0.0, 0.11); 45], Some(&pick));
    assert!(
        labels.iter().filter(|l| l.success).count() >= 5,
        "xarm7 with the bottle: {labels:#?}"
    );
}

#[test]
fn a_trajectory_that_leaves_the_workspace_fails_every_anchor() {
    let robot = Robot::load("xarm7").unwrap();
    let poses = carry(
        Vector3::new(0.45, 0.0, 0.11),
        Vector3::new(1.6, 0.0, 0.4),
        2.0,
    );
    let labels = run(&robot, &poses, None);
    assert!(labels.iter().all(|l| !l.success), "{labels:#?}");
    // Some anchors grasp, then lose the target on the way out.
    let lost = |l: &PairLabel| {
        matches!(&l.failure, Some(Failure::JointLimit { .. }))
            || matches!(&l.failure, Some(Failure::Unreachable { phase, .. }) if phase == "trajectory")
    };
    assert!(labels.iter().any(lost), "{labels:#?}");
}

#[test]
fn a_trajectory_that_dips_through_the_table_fails_with_a_collision() {
    let robot = Robot::load("xarm7").unwrap();
    let mut poses = carry(
        Vector3::new(0.45, 0.0, 0.11),
        Vector3::new(0.45, 0.1, -0.05),
        1.0,
    );
    poses.extend(carry(
        Vector3::new(0.45, 0.1, -0.05),
        Vector3::new(0.45, 0.2, 0.11),
        1.0,
    ));
    let labels = run(&robot, &poses, None);
    assert!(labels.iter().all(|l| !l.success), "{labels:#?}");
    let table = labels.iter().filter(|l| matches!(&l.failure, Some(Failure::Collision { with, phase, .. }) if with == "table" && phase == "trajectory")).count();
    assert!(table >= 3, "{labels:#?}");
}

#[test]
fn a_table_placed_higher_in_the_deployment_is_hit_where_the_default_one_is_not() {
    let robot = Robot::load("xarm7").unwrap();
    let poses = vec![at(0.40, 0.0, 0.061); 30];
    let traj = Trajectory {
        poses: &poses,
        fps: 30.0,
    };
    let u = Point3::from(poses[0].translation.vector);
    let mut world = CollisionWorld::new(&robot, Vec::new());
    let anchors = AnchorGrid::default().grasps(&u);
    let ok = |world: &CollisionWorld| {
        anchors
            .iter()
            .filter(|a| {
                execute(
                    &robot,
                    world,
                    &traj,
                    &can(),
                    a,
                    None,
                    &PairSettings::default(),
                )
                .0
                .success
            })
            .count()
    };
    assert!(ok(&world) >= 5);
    // The robot's base 10 cm below the table top: the can (as placed) is now inside the table.
    world.table_z_m = 0.1;
    assert_eq!(ok(&world), 0);
}

#[test]
fn an_arm_that_falls_behind_finishes_late_when_allowed_to_catch_up() {
    // A 40 cm carry in 0.4 s: faster than the xArm7's joints can follow.
    let robot = Robot::load("xarm7").unwrap();
    let world = CollisionWorld::new(&robot, Vec::new());
    let poses = sideways_carry(0.4);
    let traj = Trajectory {
        poses: &poses,
        fps: 30.0,
    };
    let u = Point3::from(poses[0].translation.vector);
    let grasps = AnchorGrid::default().grasps(&u);
    let strict = PairSettings {
        catch_up: 0.0,
        ..PairSettings::default()
    };
    let patient = PairSettings {
        catch_up: 4.0,
        ..PairSettings::default()
    };
    let (mut behind, mut at_pace_ok, mut late_ok) = (0, 0, 0);
    for a in &grasps {
        let (at_pace, _) = execute(&robot, &world, &traj, &can(), a, None, &strict);
        let (late, executed) = execute(&robot, &world, &traj, &can(), a, None, &patient);
        at_pace_ok += at_pace.success as usize;
        late_ok += late.success as usize;
        if matches!(&at_pace.failure, Some(Failure::Unreachable { phase, .. }) if phase == "trajectory")
        {
            behind += 1;
            if late.success {
                // It got there: the held object ends at the trajectory's end.
                let end = executed.last().unwrap().translation.vector;
                assert!(
                    (end - poses.last().unwrap().translation.vector).norm() < 0.02,
                    "{end:?}"
                );
            }
        }
        // Waiting never turns a success into a failure.
        assert!(
            !at_pace.success || late.success,
            "anchor {}: {late:?}",
            a.index
        );
    }
    assert!(
        behind >= 3,
        "the carry should be too fast at its own pace for most anchors"
    );
    assert!(
        late_ok > at_pace_ok,
        "{late_ok} anchors succeed with catch-up, {at_pace_ok} without"
    );
}

#[test]
fn a_target_out_of_the_arms_reach_is_told_from_one_the_controller_settled_short_of() {
    // Carried out to 1.6 m: no posture of the xArm7 reaches the end.
    let robot = Robot::load("xarm7").unwrap();
    let world = CollisionWorld::new(&robot, Vec::new());
    let poses = carry(
        Vector3::new(0.45, 0.0, 0.11),
        Vector3::new(1.6, 0.0, 0.4),
        2.0,
    );
    let traj = Trajectory {
        poses: &poses,
        fps: 30.0,
    };
    let u = Point3::from(poses[0].translation.vector);
    let patient = PairSettings {
        explain_unreachable: true,
        ..PairSettings::default()
    };
    let mut asked = 0;
    for a in &AnchorGrid::default().grasps(&u) {
        let (strict, _) = execute(
            &robot,
            &world,
            &traj,
            &can(),
            a,
            None,
            &PairSettings::default(),
        );
        if let Some(Failure::Unreachable {
            phase,
            pose_has_ik_solution,
            ..
        }) = &strict.failure
        {
            // Labelling does not ask.
            assert!(
                phase != "trajectory" || pose_has_ik_solution.is_none(),
                "{strict:?}"
            );
        }
        let (late, _) = execute(&robot, &world, &traj, &can(), a, None, &patient);
        if let Some(
            f @ Failure::Unreachable {
                phase,
                pose_has_ik_solution,
                ..
            },
        ) = &late.failure
            && phase == "trajectory"
        {
            assert_eq!(*pose_has_ik_solution, Some(false), "{f}");
            assert!(
                f.to_string()
                    .contains("IK finds no posture of the arm that reaches the pose"),
                "{f}"
            );
            asked += 1;
        }
    }
    assert!(
        asked > 0,
        "some anchor should lose the target on the way out"
    );
}

#[test]
fn labels_let_an_arm_slower_than_the_human_finish_late_and_keep_its_leg_postures() {
    // A 40 cm carry in 0.8 s: past the xArm7's joint speeds at the human's pace, within half
    // the duration again of it.
    let robot = Robot::load("xarm7").unwrap();
    let world = CollisionWorld::new(&robot, Vec::new());
    let poses = sideways_carry(0.8);
    let traj = Trajectory {
        poses: &poses,
        fps: 30.0,
    };
    let u = Point3::from(poses[0].translation.vector);
    let at_pace = PairSettings {
        catch_up: 0.0,
        ..PairSettings::default()
    };
    let (mut late_only, mut both) = (0, 0);
    for a in &AnchorGrid::default().grasps(&u) {
        let (paced, _) = execute(&robot, &world, &traj, &can(), a, None, &at_pace);
        let (label, rollout) = psi_simulate::pair::execute_recorded(
            &robot,
            &world,
            &traj,
            &can(),
            a,
            None,
            &PairSettings::default(),
        );
        late_only += (label.success && !paced.success) as usize;
        both += (label.success && paced.success) as usize;
        assert!(!paced.success || label.success, "anchor {}", a.index);
        if label.success {
            // Via point, pre-grasp, grasp: the last is where the fingers closed.
            assert_eq!(rollout.leg_postures.len(), 3, "anchor {}", a.index);
            let tcp = robot.tcp_pose(&rollout.leg_postures[2]);
            let (dp, dr) = psi_robot::kinematics::pose_error(&tcp, &a.grasp);
            assert!(dp.norm() <= 0.01 && dr.norm() <= 0.1, "anchor {}", a.index);
        }
    }
    assert!(
        late_only > 0,
        "the default settings should let some anchor finish late ({both} succeed at pace too)"
    );
}
