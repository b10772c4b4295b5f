//! Executing one (trajectory, anchor grasp) pair on the kinematic arm, and its label.
//!
//! Approach: the controller drives the TCP from the start posture (the robot's home) through a
//! via point above the pre-grasp to the pre-grasp, then straight in to the grasp, every step
//! checked for collisions like the rest (the standing object is an obstacle to all but the
//! gripper). The via point is passed within the tracking tolerance; the pre-grasp and the grasp
//! must be met within the grasp tolerance.
//! Grasp: the object is attached rigidly to the TCP (grasp transform G = object⁻¹ · TCP at
//! frame 0). Follow: every 50 ms control tick the target is the demonstrated object pose at
//! that time × G; the controller takes `substeps` steps toward it within the joint position
//! and velocity limits. A TCP further than the tracking tolerance from its target holds the
//! target where it is until the arm is back within it (up to `catch_up` × the duration in
//! all: an arm slower than the human finishes late). Each tick is checked for collisions
//! (arm, held object, table, obstacles), subdivided so no link moves more than `max_check_m`
//! between two checks. The first failure ends the pair; success needs the task criterion too.

use nalgebra::{Isometry3, Point3};
use parry3d::shape::SharedShape;
use psi_robot::Robot;
use psi_robot::ik::{self, ControllerSettings, StepStats};
use psi_robot::kinematics::{Kinematics, pose_error};
use serde::Serialize;

use crate::anchors::AnchorGrasp;
use crate::collision::{CollisionWorld, Contact, SeparatingAxes};
use crate::criteria::TaskCriterion;

/// Why a pair failed (the first failure).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "failure", rename_all = "kebab-case")]
pub enum Failure {
    /// The TCP could not follow its target (`phase`: pre-grasp, grasp, trajectory).
    Unreachable {
        phase: String,
        at_s: f64,
        position_m: f64,
        rotation_rad: f64,
        /// Whether a full IK solve (`ik::solve`: from the arm's posture, then nine more seeds)
        /// reaches the target pose the follower gave up on: `true` = the controller settled
        /// short of a reachable pose, `false` = no posture it finds reaches it (out of the
        /// arm's workspace with this grasp, as far as IK can tell). Asked only where
        /// [`PairSettings::explain_unreachable`] says so (execution), not in labelling.
        #[serde(skip_serializing_if = "Option::is_none")]
        pose_has_ik_solution: Option<bool>,
    },
    /// Tracking failed with a joint at its limit.
    JointLimit { joint: String, at_s: f64 },
    Collision {
        link: String,
        with: String,
        phase: String,
        at_s: f64,
    },
    /// The motion ran but the task's criterion is not met.
    Criterion { reason: String },
}

/// The label of one pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairLabel {
    pub anchor: usize,
    pub success: bool,
    pub failure: Option<Failure>,
    pub controller_steps: u64,
    /// Controller steps where a position limit bound (solved by the active set)…
    pub active_set_solves: u64,
    /// …and those the active set left to clarabel.
    pub qp_solves: u64,
}

/// How pairs are run.
#[derive(Clone, Debug)]
pub struct PairSettings {
    pub controller: ControllerSettings,
    /// Controller steps per 50 ms tick.
    pub substeps: usize,
    /// Tracking tolerance: beyond it, the target is not reached.
    pub tolerance_m: f64,
    pub tolerance_rad: f64,
    /// Largest link motion between two collision checks.
    pub max_check_m: f64,
    /// Extra time, as a fraction of the trajectory's duration, the arm may take in all when it
    /// falls behind: its target then waits for it instead of failing the pair. 0.5 for
    /// labelling and execution alike: a real waypoint controller (and psi's own, on a real arm
    /// or in the evaluation) reaches each waypoint late rather than not at all, so a label
    /// that held the arm to the human's pace would fail a pour the arm then performs, slower
    /// than the human turned the can (joint speeds are the vendor's limits). 0 holds the arm to
    /// the demonstration's pace.
    pub catch_up: f64,
    /// Whether a lost trajectory target asks IK if any posture of the arm reaches that pose
    /// (`Failure::Unreachable::pose_has_ik_solution`): for execution's reports, where it tells
    /// a controller that settled short from a pose out of reach; labelling needs only that the
    /// pair failed, and the ten-seed solve would cost more than the pair.
    pub explain_unreachable: bool,
    /// The posture the approach starts from (`None`: the robot's home).
    pub start: Option<Vec<f64>>,
    /// The via point's height above the pre-grasp, m (the TCP comes down onto the pre-grasp
    /// from above, clear of what stands around the object).
    pub via_height_m: f64,
    /// How far off the pre-grasp and the grasp pose the TCP may close the fingers: 1 cm and
    /// 0.1 rad (the pads are 2–3 cm long along the approach, and the closing fingers centre
    /// the object across it).
    pub grasp_tolerance_m: f64,
    pub grasp_tolerance_rad: f64,
    /// Controller steps each leg of the approach may take (home → via, via → pre-grasp,
    /// pre-grasp → grasp).
    pub approach_steps: usize,
}

/// The trajectory's clock while the arm follows it, one control tick at a time: it advances
/// while the TCP keeps within tolerance of its target, and holds the target while the TCP is
/// behind, for at most `catch_up` × the duration in all.
pub(crate) struct FollowClock {
    tick_s: f64,
    duration_s: f64,
    ticks: usize,
    k: usize,
    budget_s: f64,
    waited_s: f64,
    /// Time since the follow started, holds included.
    pub elapsed_s: f64,
    hold: bool,
}

impl FollowClock {
    pub fn new(duration_s: f64, tick_s: f64, catch_up: f64) -> FollowClock {
        let ticks = (duration_s / tick_s).ceil() as usize;
        FollowClock {
            tick_s,
            duration_s,
            ticks,
            k: 0,
            budget_s: catch_up.max(0.0) * duration_s,
            waited_s: 0.0,
            elapsed_s: 0.0,
            hold: false,
        }
    }

    /// The time along the trajectory of the next tick's target; `None` after the last.
    pub fn next(&mut self) -> Option<f64> {
        if self.hold {
            self.waited_s += self.tick_s;
        } else if self.k == self.ticks {
            return None;
        } else {
            self.k += 1;
        }
        self.elapsed_s += self.tick_s;
        Some((self.k as f64 * self.tick_s).min(self.duration_s))
    }

    /// The TCP is off its target after this tick: whether the target may wait for it
    /// (`false`: the catch-up time is spent and the pair fails).
    pub fn behind(&mut self) -> bool {
        self.hold = self.waited_s + self.tick_s <= self.budget_s + 1e-9;
        self.hold
    }

    /// The TCP is on its target again: the clock moves on.
    pub fn on_target(&mut self) {
        self.hold = false;
    }
}

impl Default for PairSettings {
    fn default() -> Self {
        PairSettings {
            controller: ControllerSettings {
                dt: 0.025,
                ..Default::default()
            },
            substeps: 2,
            tolerance_m: 0.02,
            tolerance_rad: 0.2,
            max_check_m: 0.02,
            catch_up: 0.5,
            explain_unreachable: false,
            start: None,
            via_height_m: 0.10,
            grasp_tolerance_m: 0.01,
            grasp_tolerance_rad: 0.1,
            approach_steps: 120,
        }
    }
}

/// The object being manipulated: its collision shape, posed in the object frame.
#[derive(Clone)]
pub struct HeldObject {
    pub shape: SharedShape,
    pub offset: Isometry3<f64>,
}

impl HeldObject {
    /// An upright cylinder centred on the object's pose.
    pub fn cylinder(radius: f64, height: f64) -> HeldObject {
        let (shape, offset) = crate::collision::upright_cylinder(radius, height / 2.0);
        HeldObject { shape, offset }
    }

    /// A box of these full sides (m), centred on the object's pose.
    pub fn cuboid(sides: [f64; 3]) -> HeldObject {
        let h = sides.map(|v| (v / 2.0) as f32);
        HeldObject {
            shape: SharedShape::cuboid(h[0], h[1], h[2]),
            offset: Isometry3::identity(),
        }
    }

    /// The convex hull of `points` (the object's frame), or `None` where they span no volume.
    pub fn convex_hull(points: &[Point3<f64>]) -> Option<HeldObject> {
        let p: Vec<parry3d::math::Vector> = points
            .iter()
            .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
            .collect();
        Some(HeldObject {
            shape: SharedShape::convex_hull(&p)?,
            offset: Isometry3::identity(),
        })
    }
}

/// A demonstrated object trajectory in the robot base frame, sampled at `fps`.
pub struct Trajectory<'a> {
    pub poses: &'a [Isometry3<f64>],
    pub fps: f64,
}

impl Trajectory<'_> {
    pub fn duration_s(&self) -> f64 {
        (self.poses.len().saturating_sub(1)) as f64 / self.fps
    }

    /// The pose at time `t`, interpolated between frames.
    pub fn at(&self, t: f64) -> Isometry3<f64> {
        let last = self.poses.len() - 1;
        let x = (t * self.fps).clamp(0.0, last as f64);
        let (i, s) = (x.floor() as usize, x.fract());
        let (a, b) = (&self.poses[i], &self.poses[(i + 1).min(last)]);
        a.lerp_slerp(b, s)
    }
}

/// A posture with what the checks read off it: its joint frames and its links' poses.
struct Posture {
    q: Vec<f64>,
    kin: Kinematics,
    links: Vec<Isometry3<f64>>,
}

impl Posture {
    fn new(robot: &Robot, q: Vec<f64>) -> Posture {
        let kin = robot.forward(&q);
        let links = robot.link_poses(&kin);
        Posture { q, kin, links }
    }

    fn tcp(&self, robot: &Robot) -> Isometry3<f64> {
        robot.frame_pose(&self.kin, &robot.tcp)
    }
}

fn link_travel(a: &[Isometry3<f64>], b: &[Isometry3<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x.translation.vector - y.translation.vector).norm())
        .fold(0.0, f64::max)
}

/// Check the motion from `from` to `to` densely enough (at most `max_check_m` of link travel
/// between checks); the last check is at `to`.
fn check_motion(
    world: &CollisionWorld,
    robot: &Robot,
    from: &Posture,
    to: &Posture,
    held: Option<(&HeldObject, &Isometry3<f64>)>,
    max_check_m: f64,
    axes: &mut SeparatingAxes,
) -> Option<Contact> {
    let n = (link_travel(&from.links, &to.links) / max_check_m)
        .ceil()
        .max(1.0) as usize;
    for k in 1..=n {
        let between;
        let at = if k == n {
            to
        } else {
            let s = k as f64 / n as f64;
            let q = from
                .q
                .iter()
                .zip(&to.q)
                .map(|(a, b)| a + (b - a) * s)
                .collect();
            between = Posture::new(robot, q);
            &between
        };
        let held_pose = held.map(|(h, g_inv)| at.tcp(robot) * *g_inv * h.offset);
        if let Some(c) = world.check_links(
            &at.links,
            held.zip(held_pose.as_ref())
                .map(|((h, _), p)| (&h.shape, p)),
            axes,
        ) {
            return Some(c);
        }
    }
    None
}

/// Run one pair. `world` holds the scene (table, obstacles); the object standing at its first
/// pose is an obstacle to every link but the fingers until it is grasped.
pub fn execute(
    robot: &Robot,
    world: &CollisionWorld,
    traj: &Trajectory,
    object: &HeldObject,
    anchor: &AnchorGrasp,
    criterion: Option<&TaskCriterion>,
    s: &PairSettings,
) -> (PairLabel, Vec<Isometry3<f64>>) {
    let (label, rollout) = execute_recorded(robot, world, traj, object, anchor, criterion, s);
    (label, rollout.executed)
}

/// What a pair did, instant by instant: for a look at it (`psi sim label --record`).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Seconds from the start of the pair (approach and grasp included).
    pub times: Vec<f64>,
    pub joints: Vec<Vec<f64>>,
    /// The object's pose at each instant (standing until grasped).
    pub object: Vec<Isometry3<f64>>,
    /// The executed object trajectory from the grasp on (what the criterion judged).
    pub executed: Vec<Isometry3<f64>>,
    /// The posture at the end of each approach leg the arm completed (via point, pre-grasp,
    /// grasp): which of a redundant arm's postures the controller chose, for another
    /// simulator to be pulled toward (`psi sim scenes`).
    pub leg_postures: Vec<Vec<f64>>,
}

/// [`execute`], keeping the whole motion.
pub fn execute_recorded(
    robot: &Robot,
    world: &CollisionWorld,
    traj: &Trajectory,
    object: &HeldObject,
    anchor: &AnchorGrasp,
    criterion: Option<&TaskCriterion>,
    s: &PairSettings,
) -> (PairLabel, Rollout) {
    let mut stats = StepStats::default();
    let mut rollout = Rollout::default();
    let failure = run_pair(
        robot,
        world,
        traj,
        object,
        anchor,
        criterion,
        s,
        &mut stats,
        &mut rollout,
    );
    let label = PairLabel {
        anchor: anchor.index,
        success: failure.is_none(),
        failure,
        controller_steps: stats.steps,
        active_set_solves: stats.active_set_solves,
        qp_solves: stats.qp_solves,
    };
    (label, rollout)
}

#[allow(clippy::too_many_arguments)]
fn run_pair(
    robot: &Robot,
    world: &CollisionWorld,
    traj: &Trajectory,
    object: &HeldObject,
    anchor: &AnchorGrasp,
    criterion: Option<&TaskCriterion>,
    s: &PairSettings,
    stats: &mut StepStats,
    rollout: &mut Rollout,
) -> Option<Failure> {
    let start = traj.poses[0];
    let standing = (object.shape.clone(), start * object.offset);
    let collided = |c: Contact, phase: &str, at_s: f64| {
        Some(Failure::Collision {
            link: c.link,
            with: c.with,
            phase: phase.into(),
            at_s,
        })
    };
    // The posture with its joint frames and link poses, computed once per posture and shared
    // by the controller, the collision checks and the TCP.
    let mut at = Posture::new(
        robot,
        s.start.clone().unwrap_or_else(|| robot.home().to_vec()),
    );
    let mut clock = 0.0;
    rollout.times.push(clock);
    rollout.joints.push(at.q.clone());
    rollout.object.push(start);
    // The arm against the standing object (whose own contacts, resting on the table, are the
    // scene's), with the graze it may make.
    let hits_standing = |p: &Posture| {
        world
            .standing_contact_links(&p.links, &standing.0, &standing.1)
            .map(|(c, _)| c)
    };
    let mut axes = SeparatingAxes::default();
    if let Some(c) = world
        .check_links(&at.links, None, &mut axes)
        .or_else(|| hits_standing(&at))
    {
        return collided(c, "approach", 0.0);
    }
    // Home → via point (passed within the tracking tolerance) → pre-grasp → grasp (met within
    // the grasp tolerance; the controller keeps going for 1 mm / 0.01 rad while it gains).
    let mut via = anchor.pregrasp;
    via.translation.vector.z += s.via_height_m;
    let legs = [
        (
            "approach",
            &via,
            (s.tolerance_m, s.tolerance_rad),
            (s.tolerance_m, s.tolerance_rad),
        ),
        (
            "pre-grasp",
            &anchor.pregrasp,
            (1e-3, 1e-2),
            (s.grasp_tolerance_m, s.grasp_tolerance_rad),
        ),
        (
            "grasp",
            &anchor.grasp,
            (1e-3, 1e-2),
            (s.grasp_tolerance_m, s.grasp_tolerance_rad),
        ),
    ];
    for (phase, target, stop, accept) in legs {
        let mut best = f64::INFINITY;
        let mut since_best = 0;
        for _ in 0..s.approach_steps {
            let (dp, dr) = pose_error(&at.tcp(robot), target);
            if dp.norm() <= stop.0 && dr.norm() <= stop.1 {
                break;
            }
            // Stalled (10 steps without gaining 0.1 mm): as close as it gets.
            let e = dp.norm() + 0.1 * dr.norm();
            if e < best - 1e-4 {
                (best, since_best) = (e, 0);
            } else {
                since_best += 1;
                if since_best >= 10 {
                    break;
                }
            }
            let dq = ik::step_at(robot, &at.kin, &at.q, target, &s.controller, stats);
            let next = at.q.iter().zip(dq.iter()).map(|(a, d)| a + d).collect();
            let after = Posture::new(robot, next);
            clock += s.controller.dt;
            rollout.times.push(clock);
            rollout.joints.push(after.q.clone());
            rollout.object.push(start);
            if let Some(c) = check_motion(world, robot, &at, &after, None, s.max_check_m, &mut axes)
                .or_else(|| hits_standing(&after))
            {
                return collided(c, phase, 0.0);
            }
            at = after;
        }
        let (dp, dr) = pose_error(&at.tcp(robot), target);
        if dp.norm() > accept.0 || dr.norm() > accept.1 {
            return Some(Failure::Unreachable {
                phase: phase.into(),
                at_s: 0.0,
                position_m: dp.norm(),
                rotation_rad: dr.norm(),
                pose_has_ik_solution: None,
            });
        }
        rollout.leg_postures.push(at.q.clone());
    }
    let keep = |rollout: &mut Rollout, q: &[f64], obj: Isometry3<f64>, t: f64| {
        rollout.times.push(t);
        rollout.joints.push(q.to_vec());
        rollout.object.push(obj);
    };
    // Attach: the TCP in the object frame, fixed from now on.
    let tcp0 = at.tcp(robot);
    let g = start.inverse() * tcp0;
    let g_inv = g.inverse();
    rollout.executed.push(tcp0 * g_inv);
    let tick = 0.05;
    let grasped_at = clock;
    let mut follow = FollowClock::new(traj.duration_s(), tick, s.catch_up);
    while let Some(t) = follow.next() {
        let target = traj.at(t) * g;
        let before = at;
        let (mut q, mut kin) = (before.q.clone(), before.kin.clone());
        for _ in 0..s.substeps {
            let dq = ik::step_at(robot, &kin, &q, &target, &s.controller, stats);
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
            kin = robot.forward(&q);
        }
        at = Posture {
            links: robot.link_poses(&kin),
            q,
            kin,
        };
        let tcp = at.tcp(robot);
        keep(rollout, &at.q, tcp * g_inv, grasped_at + follow.elapsed_s);
        if let Some(c) = check_motion(
            world,
            robot,
            &before,
            &at,
            Some((object, &g_inv)),
            s.max_check_m,
            &mut axes,
        ) {
            return collided(c, "trajectory", t);
        }
        rollout.executed.push(tcp * g_inv);
        let (dp, dr) = pose_error(&tcp, &target);
        if dp.norm() <= s.tolerance_m && dr.norm() <= s.tolerance_rad {
            follow.on_target();
        } else if !follow.behind() {
            return Some(target_lost(
                robot,
                &at.q,
                &target,
                t,
                (dp.norm(), dr.norm()),
                s,
            ));
        }
    }
    criterion
        .and_then(|c| c.check(&rollout.executed, traj.poses))
        .map(|reason| Failure::Criterion { reason })
}

/// Why a follower at posture `q`, `off` (m, rad) from `target`, lost it at `t` s for good: a
/// joint at its limit, or the pose unreached — and, where the settings ask (execution), whether
/// IK reaches that pose at all (kinematic and rapier followers alike).
pub(crate) fn target_lost(
    robot: &Robot,
    q: &[f64],
    target: &Isometry3<f64>,
    t: f64,
    off: (f64, f64),
    s: &PairSettings,
) -> Failure {
    if let Some((j, _)) = robot
        .joints
        .iter()
        .zip(q)
        .find(|(j, v)| **v <= j.lower + 1e-3 || **v >= j.upper - 1e-3)
    {
        return Failure::JointLimit {
            joint: j.name.clone(),
            at_s: t,
        };
    }
    Failure::Unreachable {
        phase: "trajectory".into(),
        at_s: t,
        position_m: off.0,
        rotation_rad: off.1,
        // Its own stats: the label reports the follower's steps only.
        pose_has_ik_solution: s
            .explain_unreachable
            .then(|| ik::solve(robot, target, Some(q), &mut StepStats::default()).is_ok()),
    }
}

/// The object centre u of a trajectory whose first pose is the object frame (the origin).
pub fn centre(traj: &Trajectory) -> Point3<f64> {
    Point3::from(traj.poses[0].translation.vector)
}

impl Failure {
    /// `unreachable`, `joint-limit`, `collision` or `criterion`.
    pub fn kind(&self) -> &'static str {
        match self {
            Failure::Unreachable { .. } => "unreachable",
            Failure::JointLimit { .. } => "joint-limit",
            Failure::Collision { .. } => "collision",
            Failure::Criterion { .. } => "criterion",
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Unreachable {
                phase,
                at_s,
                position_m,
                rotation_rad,
                pose_has_ik_solution,
            } => {
                write!(
                    f,
                    "{phase} target not reached at {at_s:.2} s (off by {position_m:.3} m, {rotation_rad:.3} rad)"
                )?;
                match pose_has_ik_solution {
                    Some(true) => write!(
                        f,
                        "; the pose has an IK solution: the controller settled short of it"
                    ),
                    Some(false) => write!(
                        f,
                        "; IK finds no posture of the arm that reaches the pose (10 seeds)"
                    ),
                    None => Ok(()),
                }
            }
            Failure::JointLimit { joint, at_s } => {
                write!(f, "`{joint}` at its limit at {at_s:.2} s")
            }
            Failure::Collision {
                link,
                with,
                phase,
                at_s,
            } => write!(f, "{link} hits {with} during {phase} at {at_s:.2} s"),
            Failure::Criterion { reason } => write!(f, "task criterion not met: {reason}"),
        }
    }
}
