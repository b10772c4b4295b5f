//! The physics mode: one (trajectory, anchor grasp) pair executed with rapier.
//!
//! Approach and grasp are the kinematic mode's ([`crate::pair`]): IK to the pre-grasp, straight
//! in, checked with parry. From the grasp on the arm is a rapier multibody: one dynamic body per
//! movable joint (its frame the joint frame of [`Robot::forward`]), the base fixed at the
//! origin, revolute joints with position motors; the held object (an upright cylinder) rides on
//! the TCP's body by a fixed joint at the grasp transform; the table is a static box whose top
//! face is z = 0. Every 50 ms tick the waypoint controller runs from the *measured* joint angles
//! and its result is ramped into the motor targets over the tick's physics steps (the
//! controller's velocity as feed-forward), so joints move at the controller's rates.
//!
//! Only link–table and object–table pairs make contacts (collision groups); the base and the
//! links on joint 0 stand on the table and never touch it. A contact is a collision as soon as
//! the table pushes (a non-zero contact impulse) or there is penetration; the object's collider
//! is shortened at its bottom by `contact_tolerance_m`, so the object may rest on the table and
//! sink into it by that much, as in the kinematic mode.
//!
//! This is the one place nalgebra meets rapier's glam types.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use psi_robot::Robot;
use psi_robot::ik::{self, StepStats};
use psi_robot::kinematics::pose_error;
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, FixedJointBuilder, GenericJointBuilder, Group,
    InteractionGroups, InteractionTestMode, JointAxesMask, JointAxis, MultibodyJointHandle,
    PhysicsWorld, Pose, RigidBodyBuilder, RigidBodyHandle, Rotation, Vector,
};

use crate::anchors::AnchorGrasp;
use crate::collision::{CollisionWorld, parry_shape, upright_cylinder};
use crate::criteria::TaskCriterion;
use crate::pair::{self, Failure, HeldObject, PairLabel, PairSettings, Trajectory};

/// Settings of the physics mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhysicsSettings {
    /// Physics step, s.
    pub dt: f64,
    /// Joint motors' stiffness (acceleration-based: 1/s², independent of the links' inertia).
    pub stiffness: f64,
    /// Joint motors' damping (1/s).
    pub damping: f64,
    /// Gravity (−9.81 m/s² along z) on.
    pub gravity: bool,
    /// How deep the held object may sink into the table (it starts and ends resting on it).
    pub contact_tolerance_m: f64,
}

impl Default for PhysicsSettings {
    fn default() -> Self {
        PhysicsSettings {
            dt: 1.0 / 240.0,
            stiffness: 1e5,
            damping: 630.0,
            gravity: true,
            contact_tolerance_m: 0.005,
        }
    }
}

/// Density of the links' and the object's colliders, kg/m³ (their masses and inertias).
const DENSITY: f32 = 1000.0;
/// The control tick, s.
const TICK: f64 = 0.05;

const TABLE: Group = Group::GROUP_1;
const ROBOT: Group = Group::GROUP_2;

fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.into_inner();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

fn from_pose(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::new_normalize(Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

/// The rotation taking +x (rapier's revolute axis) to `axis`.
fn x_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

/// The arm (and what it holds) as a rapier multibody on a table.
pub(crate) struct PhysicsArm {
    world: PhysicsWorld,
    /// The base body (fixed), then one body per movable joint.
    base: RigidBodyHandle,
    bodies: Vec<RigidBodyHandle>,
    joints: Vec<MultibodyJointHandle>,
    /// The held object's body, if any.
    object: Option<RigidBodyHandle>,
    table: ColliderHandle,
    /// Colliders that may touch the table, and their names.
    names: Vec<(ColliderHandle, String)>,
    stiffness: f32,
    damping: f32,
}

impl PhysicsArm {
    /// The arm at configuration `q`, holding (if `held`) an upright cylinder (radius, height)
    /// whose frame is at `offset` in the TCP's frame.
    pub fn new(
        robot: &Robot,
        q: &[f64],
        held: Option<(f64, f64, Isometry3<f64>)>,
        p: &PhysicsSettings,
    ) -> PhysicsArm {
        let mut world = PhysicsWorld::new();
        world.gravity = if p.gravity {
            Vector::new(0.0, 0.0, -9.81)
        } else {
            Vector::ZERO
        };
        world.integration_parameters.dt = p.dt as f32;
        // Every step's contacts computed afresh: their depths decide collisions.
        world.integration_parameters.contact_recycling = false;
        let touch_table = InteractionGroups::new(ROBOT, TABLE, InteractionTestMode::And);
        // The base and joint 0's links stand on the table: they interact with nothing.
        let inert = InteractionGroups::new(Group::GROUP_3, Group::NONE, InteractionTestMode::And);
        let table_groups = InteractionGroups::new(TABLE, ROBOT, InteractionTestMode::And);
        // The table: a big slab whose top face is z = 0.
        let (_, table) = world.insert(
            RigidBodyBuilder::fixed(),
            ColliderBuilder::cuboid(3.0, 3.0, 0.5)
                .position(Pose::from_translation(Vector::new(0.0, 0.0, -0.5)))
                .collision_groups(table_groups)
                .solver_groups(table_groups),
        );
        let base = world.insert_body(RigidBodyBuilder::fixed());
        let k = robot.forward(q);
        let bodies: Vec<RigidBodyHandle> = k
            .joints
            .iter()
            .map(|f| {
                world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(to_pose(f))
                        .can_sleep(false),
                )
            })
            .collect();
        let body_of = |j: Option<usize>| j.map_or(base, |i| bodies[i]);
        let mut names = Vec::new();
        for l in &robot.links {
            let groups = if l.joint.is_none_or(|j| j == 0) {
                inert
            } else {
                touch_table
            };
            for (pose, s) in &l.shapes {
                let (shape, local) = parry_shape(s);
                let c = ColliderBuilder::new(shape)
                    .position(to_pose(&(l.offset * pose * local)))
                    .density(DENSITY)
                    .collision_groups(groups)
                    .solver_groups(groups);
                let h = world
                    .colliders
                    .insert_with_parent(c, body_of(l.joint), &mut world.bodies);
                if groups == touch_table {
                    names.push((h, l.name.clone()));
                }
            }
        }
        let mut joints = Vec::new();
        for (i, j) in robot.joints.iter().enumerate() {
            let a = x_to(&j.axis.into_inner());
            let mut b = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(to_pose(&(j.origin * a)))
                .local_frame2(to_pose(&Isometry3::from_parts(Translation3::identity(), a)))
                .set_motor(
                    JointAxis::AngX,
                    q[i] as f32,
                    0.0,
                    p.stiffness as f32,
                    p.damping as f32,
                );
            if j.lower.is_finite() && j.upper.is_finite() {
                b = b.limits(JointAxis::AngX, [j.lower as f32, j.upper as f32]);
            }
            let parent = if i == 0 { base } else { bodies[i - 1] };
            joints.push(
                world
                    .insert_multibody_joint(parent, bodies[i], b.build())
                    .expect("a serial chain is a valid multibody"),
            );
        }
        let object = held.map(|(radius, height, offset)| {
            let tcp_body = body_of(robot.tcp.joint);
            let pose = world.bodies[tcp_body].position();
            let at = from_pose(pose) * robot.tcp.offset * offset;
            let h = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(&at))
                    .can_sleep(false),
            );
            // Shortened at the bottom by the tolerance: the object may sink that deep.
            let tol = p.contact_tolerance_m.min(0.5 * height);
            let (shape, local) = upright_cylinder(radius, 0.5 * (height - tol));
            let c = ColliderBuilder::new(shape)
                .position(to_pose(
                    &(Isometry3::translation(0.0, 0.0, 0.5 * tol) * local),
                ))
                .density(DENSITY)
                .collision_groups(touch_table)
                .solver_groups(touch_table);
            let ch = world.colliders.insert_with_parent(c, h, &mut world.bodies);
            names.push((ch, "held object".to_string()));
            let fixed = FixedJointBuilder::new()
                .local_frame1(to_pose(&(robot.tcp.offset * offset)))
                .local_frame2(Pose::IDENTITY);
            world
                .insert_multibody_joint(tcp_body, h, fixed.build())
                .expect("the object hangs off the chain");
            h
        });
        let mut arm = PhysicsArm {
            world,
            base,
            bodies,
            joints,
            object,
            table,
            names,
            stiffness: p.stiffness as f32,
            damping: p.damping as f32,
        };
        arm.set_configuration(q);
        arm
    }

    /// Put the joints at `q` (generalized coordinates and the bodies' poses).
    fn set_configuration(&mut self, q: &[f64]) {
        let Some((mb, _)) = self.world.multibody_joints.get_mut(self.joints[0]) else {
            return;
        };
        // The root (fixed) first, so the degrees of freedom are the joints'.
        mb.forward_kinematics(&self.world.bodies, true);
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (i, &h) in self.joints.iter().enumerate() {
            let (mb, link) = self.world.multibody_joints.get(h).expect("joint");
            let l = mb.link(link).expect("link");
            disp[l.assembly_id()] = q[i] as f32 - l.joint().coords()[3];
        }
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint");
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.world.bodies, true);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
    }

    /// The joint angles, from the multibody's coordinates.
    pub fn measured(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|&h| {
                let (mb, link) = self.world.multibody_joints.get(h).expect("joint");
                mb.link(link).expect("link").joint().coords()[3] as f64
            })
            .collect()
    }

    /// The pose of joint `i`'s body (its joint frame), or of the base.
    pub fn body_pose(&self, joint: Option<usize>) -> Isometry3<f64> {
        from_pose(self.world.bodies[joint.map_or(self.base, |i| self.bodies[i])].position())
    }

    /// The TCP's pose, from its body.
    pub fn tcp(&self, robot: &Robot) -> Isometry3<f64> {
        self.body_pose(robot.tcp.joint) * robot.tcp.offset
    }

    /// The held object's pose (its frame), from its body.
    pub fn object_pose(&self) -> Option<Isometry3<f64>> {
        self.object
            .map(|h| from_pose(self.world.bodies[h].position()))
    }

    /// Motor targets (rad) and feed-forward velocities (rad/s).
    pub fn set_targets(&mut self, q: &[f64], v: &[f64]) {
        for (i, &h) in self.joints.iter().enumerate() {
            let (mb, link) = self.world.multibody_joints.get_mut(h).expect("joint");
            mb.link_mut(link).expect("link").joint.data.set_motor(
                JointAxis::AngX,
                q[i] as f32,
                v[i] as f32,
                self.stiffness,
                self.damping,
            );
        }
    }

    /// One physics step; the first collider touching the table, if any.
    pub fn step(&mut self) -> Option<String> {
        self.world.step();
        self.table_contact()
    }

    /// A collider the table pushes on or that penetrates it.
    fn table_contact(&self) -> Option<String> {
        for pair in self.world.contact_pairs_with(self.table) {
            let other = if pair.collider1 == self.table {
                pair.collider2
            } else {
                pair.collider1
            };
            let pushed = pair.total_impulse_magnitude() > 0.0;
            let deep = pair
                .find_deepest_contact()
                .is_some_and(|(_, c)| c.dist < 0.0);
            if pushed || deep {
                return Some(
                    self.names
                        .iter()
                        .find(|(h, _)| *h == other)
                        .map_or_else(|| "robot".to_string(), |(_, n)| n.clone()),
                );
            }
        }
        None
    }
}

/// Run one pair with rapier: the kinematic mode's approach and grasp, then the trajectory on
/// the physical arm holding an upright cylinder (`object_radius_m`, `object_height_m`, centred
/// on the object frame). `object` is the held object's shape for the approach (the object
/// standing on the table). Returns the label and the executed object trajectory from the
/// grasp on.
#[allow(clippy::too_many_arguments)]
pub fn execute_physics(
    robot: &Robot,
    world: &CollisionWorld,
    traj: &Trajectory,
    object_radius_m: f64,
    object_height_m: f64,
    object: &HeldObject,
    anchor: &AnchorGrasp,
    criterion: Option<&TaskCriterion>,
    s: &PairSettings,
    p: &PhysicsSettings,
) -> (PairLabel, Vec<Isometry3<f64>>) {
    // Approach and grasp: the kinematic mode on the trajectory's first frame alone.
    let first = Trajectory {
        poses: &traj.poses[..1],
        fps: traj.fps,
    };
    let (approach, rollout) = pair::execute_recorded(robot, world, &first, object, anchor, None, s);
    let mut stats = StepStats {
        steps: approach.controller_steps,
        active_set_solves: approach.active_set_solves,
        qp_solves: approach.qp_solves,
        ..Default::default()
    };
    let mut executed = Vec::new();
    let failure = match (&approach.failure, rollout.joints.last()) {
        (Some(f), _) => Some(f.clone()),
        (None, None) => Some(Failure::Unreachable {
            phase: "grasp".into(),
            at_s: 0.0,
            position_m: f64::INFINITY,
            rotation_rad: f64::INFINITY,
            pose_has_ik_solution: None,
        }),
        (None, Some(q)) => follow(
            robot,
            traj,
            object_radius_m,
            object_height_m,
            q,
            criterion,
            s,
            p,
            &mut stats,
            &mut executed,
        ),
    };
    let label = PairLabel {
        anchor: anchor.index,
        success: failure.is_none(),
        failure,
        controller_steps: stats.steps,
        active_set_solves: stats.active_set_solves,
        qp_solves: stats.qp_solves,
    };
    (label, executed)
}

/// From the grasp at `q` on: the trajectory on the rapier arm.
#[allow(clippy::too_many_arguments)]
fn follow(
    robot: &Robot,
    traj: &Trajectory,
    radius: f64,
    height: f64,
    q: &[f64],
    criterion: Option<&TaskCriterion>,
    s: &PairSettings,
    p: &PhysicsSettings,
    stats: &mut StepStats,
    executed: &mut Vec<Isometry3<f64>>,
) -> Option<Failure> {
    let start = traj.poses[0];
    let tcp0 = robot.tcp_pose(q);
    // The TCP in the object frame, and the object in the TCP frame.
    let g = start.inverse() * tcp0;
    let g_inv = g.inverse();
    let mut arm = PhysicsArm::new(robot, q, Some((radius, height, g_inv)), p);
    executed.push(arm.object_pose().unwrap_or(tcp0 * g_inv));
    let n = ((TICK / p.dt).round() as usize).max(1);
    let mut follow = pair::FollowClock::new(traj.duration_s(), TICK, s.catch_up);
    let mut command = q.to_vec();
    let mut clock = 0.0;
    while let Some(t) = follow.next() {
        let target = traj.at(t) * g;
        let mut next = arm.measured();
        for _ in 0..s.substeps {
            let dq = ik::step(robot, &next, &target, &s.controller, stats);
            for (qi, d) in next.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
        }
        let v: Vec<f64> = next
            .iter()
            .zip(&command)
            .map(|(b, a)| (b - a) / TICK)
            .collect();
        for j in 1..=n {
            let f = j as f64 / n as f64;
            let ramp: Vec<f64> = command
                .iter()
                .zip(&next)
                .map(|(a, b)| a + (b - a) * f)
                .collect();
            arm.set_targets(&ramp, &v);
            clock += p.dt;
            if let Some(link) = arm.step() {
                return Some(Failure::Collision {
                    link,
                    with: "table".into(),
                    phase: "trajectory".into(),
                    at_s: clock.min(t),
                });
            }
        }
        command = next;
        let tcp = arm.tcp(robot);
        executed.push(arm.object_pose().unwrap_or(tcp * g_inv));
        let (dp, dr) = pose_error(&tcp, &target);
        if dp.norm() <= s.tolerance_m && dr.norm() <= s.tolerance_rad {
            follow.on_target();
        } else if !follow.behind() {
            return Some(pair::target_lost(
                robot,
                &arm.measured(),
                &target,
                t,
                (dp.norm(), dr.norm()),
                s,
            ));
        }
    }
    criterion
        .and_then(|c| c.check(executed, traj.poses))
        .map(|reason| Failure::Criterion { reason })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::anchors::AnchorGrid;
    use nalgebra::Point3;

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    fn can() -> HeldObject {
        let (shape, offset) = upright_cylinder(0.033, 0.061);
        HeldObject { shape, offset }
    }

    #[test]
    fn the_motors_hold_a_configuration_where_forward_kinematics_puts_it() {
        let p = PhysicsSettings {
            gravity: false,
            ..Default::default()
        };
        for name in ["xarm7", "ur5e"] {
            let robot = Robot::load(name).unwrap();
            let q: Vec<f64> = robot
                .home()
                .iter()
                .enumerate()
                .map(|(i, h)| h + 0.3 * ((i as f64) * 1.7).sin())
                .collect();
            let zero = vec![0.0; q.len()];
            // Built at q, and driven to q from home.
            for from in [q.clone(), robot.home().to_vec()] {
                let mut arm = PhysicsArm::new(&robot, &from, None, &p);
                arm.set_targets(&q, &zero);
                for _ in 0..120 {
                    assert_eq!(arm.step(), None, "{name}: touches the table");
                }
                let m = arm.measured();
                for (a, b) in m.iter().zip(&q) {
                    assert!((a - b).abs() < 1e-3, "{name}: measured {m:?}, held {q:?}");
                }
                let (dp, dr) = pose_error(&arm.tcp(&robot), &robot.tcp_pose(&q));
                assert!(
                    dp.norm() < 1e-3 && dr.norm() < 1e-3,
                    "{name}: TCP off by {} m, {} rad",
                    dp.norm(),
                    dr.norm()
                );
                // Every joint's body where forward kinematics puts the joint frame.
                for (i, f) in robot.forward(&q).joints.iter().enumerate() {
                    let (dp, dr) = pose_error(&arm.body_pose(Some(i)), f);
                    assert!(
                        dp.norm() < 1e-3 && dr.norm() < 1e-3,
                        "{name}: joint {i} off by {} m, {} rad",
                        dp.norm(),
                        dr.norm()
                    );
                }
            }
        }
    }

    fn labels(poses: &[Isometry3<f64>]) -> Vec<PairLabel> {
        let robot = Robot::load("xarm7").unwrap();
        let world = CollisionWorld::new(&robot, Vec::new());
        let traj = Trajectory { poses, fps: 30.0 };
        let u = Point3::from(poses[0].translation.vector);
        AnchorGrid::default()
            .grasps(&u)
            .iter()
            .map(|a| {
                execute_physics(
                    &robot,
                    &world,
                    &traj,
                    0.033,
                    0.122,
                    &can(),
                    a,
                    TaskCriterion::shipped("pick-place").ok().as_ref(),
                    &PairSettings::default(),
                    &PhysicsSettings::default(),
                )
                .0
            })
            .collect()
    }

    #[test]
    fn a_stationary_trajectory_succeeds_in_physics_mode() {
        let labels = labels(&vec![at(0.40, 0.0, 0.061); 45]);
        assert!(labels.iter().any(|l| l.success), "{labels:#?}");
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

    #[test]
    fn a_trajectory_through_the_table_collides_with_it() {
        let mut poses = carry(
            Vector3::new(0.40, 0.0, 0.061),
            Vector3::new(0.40, 0.1, -0.05),
            1.0,
        );
        poses.extend(carry(
            Vector3::new(0.40, 0.1, -0.05),
            Vector3::new(0.40, 0.2, 0.061),
            1.0,
        ));
        let labels = labels(&poses);
        assert!(labels.iter().all(|l| !l.success), "{labels:#?}");
        let table = labels.iter().filter(|l| matches!(&l.failure, Some(Failure::Collision { with, phase, .. }) if with == "table" && phase == "trajectory")).count();
        assert!(table >= 3, "{labels:#?}");
    }
}
