//! Safety before anything moves: what a driver for a real arm checks of the joint trajectory
//! [`crate::operator`] commands, and watches while it runs.
//!
//! * [`check`]: every point within the URDF's position limits (refused, the joint and point
//!   named), every segment within `velocity_scale` × the URDF's velocity limits — a faster
//!   trajectory is slowed uniformly to the limit (`on_too_fast: slow`, its `time_scale` says by
//!   how much) or refused (`refuse`). Velocities are then the finite differences of the timed
//!   positions.
//! * [`check_start`]: the arm's measured state within `start_tolerance_rad` of the first point
//!   on every joint, or nothing is sent.
//! * [`Monitor`]: while the arm moves, feedback older than `stale_feedback_s` (100 ms) or a
//!   joint more than `tracking_tolerance_rad` from where the trajectory puts it at that time
//!   is a stop.

use psi_msgs::JointTrajectory;
use psi_robot::Robot;
use serde::Deserialize;

/// What a too-fast trajectory gets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TooFast {
    /// Stretch its timing until every joint is within its allowed velocity.
    #[default]
    Slow,
    /// Refuse it, naming the joint.
    Refuse,
}

/// The safety settings (`execute.robot`'s `safety`).
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// The fraction of each joint's URDF velocity limit a trajectory may use, (0, 1].
    pub velocity_scale: f64,
    pub on_too_fast: TooFast,
    /// How far the measured start may be from the trajectory's first point, per joint.
    pub start_tolerance_rad: f64,
    /// Feedback (`JointState`) older than this stops the arm, seconds.
    pub stale_feedback_s: f64,
    /// A joint further than this from the trajectory stops the arm.
    pub tracking_tolerance_rad: f64,
}

impl Default for SafetyConfig {
    fn default() -> SafetyConfig {
        SafetyConfig {
            velocity_scale: 0.5,
            on_too_fast: TooFast::Slow,
            start_tolerance_rad: 0.05,
            stale_feedback_s: 0.1,
            tracking_tolerance_rad: 0.1,
        }
    }
}

impl SafetyConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.velocity_scale > 0.0 && self.velocity_scale <= 1.0) {
            return Err(format!(
                "`safety.velocity_scale` must be in (0, 1], not {}",
                self.velocity_scale
            ));
        }
        for (name, v) in [
            ("start_tolerance_rad", self.start_tolerance_rad),
            ("stale_feedback_s", self.stale_feedback_s),
            ("tracking_tolerance_rad", self.tracking_tolerance_rad),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("`safety.{name}` must be positive, not {v}"));
            }
        }
        Ok(())
    }
}

/// Why a trajectory is not sent, or the arm stopped.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SafetyError {
    #[error(
        "joint `{joint}` at point {point} ({t_s:.2} s): {value:.4} is outside its limits \
         [{lower:.4}, {upper:.4}]"
    )]
    Position {
        joint: String,
        point: usize,
        t_s: f64,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error(
        "joint `{joint}` between points {point} and {} ({t_s:.2} s): {speed:.3} rad/s, over \
         the {allowed:.3} allowed ({scale} × its limit of {limit:.3})", point + 1
    )]
    Velocity {
        joint: String,
        point: usize,
        t_s: f64,
        speed: f64,
        allowed: f64,
        scale: f64,
        limit: f64,
    },
    #[error(
        "joint `{joint}` is at {measured:.4} but the trajectory starts at {planned:.4} (more \
         than {tolerance} apart): move the arm to the start first"
    )]
    Start {
        joint: String,
        measured: f64,
        planned: f64,
        tolerance: f64,
    },
    #[error("the trajectory does not fit the arm: {0}")]
    Malformed(String),
}

/// Check `traj` against `robot`'s limits, slowing it where `c` says so, and fill in its
/// velocities. See the module docs.
pub fn check(
    robot: &Robot,
    traj: &mut JointTrajectory,
    c: &SafetyConfig,
) -> Result<(), SafetyError> {
    let joints = &robot.joints;
    let names: Vec<&str> = joints.iter().map(|j| j.name.as_str()).collect();
    if traj
        .joint_names
        .iter()
        .map(String::as_str)
        .ne(names.iter().copied())
    {
        return Err(SafetyError::Malformed(format!(
            "joints {:?}, the arm has {:?}",
            traj.joint_names, names
        )));
    }
    let mut last_t = f64::NEG_INFINITY;
    for (i, p) in traj.points.iter().enumerate() {
        if p.positions.len() != joints.len() {
            return Err(SafetyError::Malformed(format!(
                "point {i} has {} positions for {} joints",
                p.positions.len(),
                joints.len()
            )));
        }
        if !(p.time_from_start_s > last_t) || !p.time_from_start_s.is_finite() {
            return Err(SafetyError::Malformed(format!(
                "point {i}'s time {} s does not follow the previous one",
                p.time_from_start_s
            )));
        }
        last_t = p.time_from_start_s;
        for (j, (&q, joint)) in p.positions.iter().zip(joints).enumerate() {
            if !(q >= joint.lower && q <= joint.upper) {
                return Err(SafetyError::Position {
                    joint: names[j].into(),
                    point: i,
                    t_s: p.time_from_start_s,
                    value: q,
                    lower: joint.lower,
                    upper: joint.upper,
                });
            }
        }
    }
    // The worst segment's speed over its allowance.
    let mut worst: Option<(f64, SafetyError)> = None;
    for (i, w) in traj.points.windows(2).enumerate() {
        let dt = w[1].time_from_start_s - w[0].time_from_start_s;
        for (j, joint) in joints.iter().enumerate() {
            let speed = (w[1].positions[j] - w[0].positions[j]).abs() / dt;
            let allowed = joint.velocity * c.velocity_scale;
            let ratio = speed / allowed;
            if ratio > 1.0 && worst.as_ref().is_none_or(|(r, _)| ratio > *r) {
                worst = Some((
                    ratio,
                    SafetyError::Velocity {
                        joint: names[j].into(),
                        point: i,
                        t_s: w[0].time_from_start_s,
                        speed,
                        allowed,
                        scale: c.velocity_scale,
                        limit: joint.velocity,
                    },
                ));
            }
        }
    }
    if let Some((ratio, e)) = worst {
        match c.on_too_fast {
            TooFast::Refuse => return Err(e),
            TooFast::Slow => {
                // A hair over the ratio, so the slowed trajectory is within the limit after
                // rounding.
                let k = ratio * (1.0 + 1e-9);
                if !k.is_finite() {
                    return Err(e);
                }
                for p in &mut traj.points {
                    p.time_from_start_s *= k;
                }
                for g in &mut traj.gripper {
                    g.time_from_start_s *= k;
                }
                traj.time_scale *= k;
            }
        }
    }
    fill_velocities(traj);
    Ok(())
}

/// Central finite differences of the positions, 0 at the first and last points.
fn fill_velocities(traj: &mut JointTrajectory) {
    let n = traj.points.len();
    let v: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let dof = traj.points[i].positions.len();
            if i == 0 || i + 1 == n {
                return vec![0.0; dof];
            }
            let (a, b) = (&traj.points[i - 1], &traj.points[i + 1]);
            let dt = b.time_from_start_s - a.time_from_start_s;
            (0..dof)
                .map(|j| (b.positions[j] - a.positions[j]) / dt)
                .collect()
        })
        .collect();
    for (p, v) in traj.points.iter_mut().zip(v) {
        p.velocities = v;
    }
}

/// The arm's measured joint positions against the trajectory's first point.
pub fn check_start(
    traj: &JointTrajectory,
    measured: &[f64],
    tolerance_rad: f64,
) -> Result<(), SafetyError> {
    let first = traj
        .points
        .first()
        .ok_or_else(|| SafetyError::Malformed("no points".into()))?;
    if measured.len() != first.positions.len() {
        return Err(SafetyError::Malformed(format!(
            "{} measured joints for {} in the trajectory",
            measured.len(),
            first.positions.len()
        )));
    }
    for (j, (&m, &p)) in measured.iter().zip(&first.positions).enumerate() {
        if !((m - p).abs() <= tolerance_rad) {
            return Err(SafetyError::Start {
                joint: traj
                    .joint_names
                    .get(j)
                    .cloned()
                    .unwrap_or_else(|| format!("#{j}")),
                measured: m,
                planned: p,
                tolerance: tolerance_rad,
            });
        }
    }
    Ok(())
}

/// What the monitor says.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    Continue,
    /// Send the stop command now.
    Stop(String),
}

/// Watches a running trajectory: stale feedback and tracking error are stops. Times are the
/// driver's clock in seconds; `start_s` is when the trajectory started.
pub struct Monitor {
    traj: JointTrajectory,
    config: SafetyConfig,
    start_s: f64,
    last_feedback_s: f64,
}

impl Monitor {
    /// Start watching at `start_s` (the start counts as the first feedback).
    pub fn new(traj: JointTrajectory, config: SafetyConfig, start_s: f64) -> Monitor {
        Monitor {
            traj,
            config,
            start_s,
            last_feedback_s: start_s,
        }
    }

    /// Where the trajectory puts the joints `t_s` after its start (linear between points,
    /// held at the ends).
    pub fn desired(&self, t_s: f64) -> Vec<f64> {
        let p = &self.traj.points;
        let Some(first) = p.first() else {
            return Vec::new();
        };
        if !(t_s > first.time_from_start_s) {
            return first.positions.clone();
        }
        let i = p.partition_point(|q| q.time_from_start_s < t_s);
        if i >= p.len() {
            return p[p.len() - 1].positions.clone();
        }
        let (a, b) = (&p[i - 1], &p[i]);
        let s = (t_s - a.time_from_start_s) / (b.time_from_start_s - a.time_from_start_s);
        a.positions
            .iter()
            .zip(&b.positions)
            .map(|(x, y)| x + (y - x) * s)
            .collect()
    }

    /// Feedback measured at `now_s`.
    pub fn feedback(&mut self, now_s: f64, measured: &[f64]) -> Verdict {
        self.last_feedback_s = self.last_feedback_s.max(now_s);
        let want = self.desired(now_s - self.start_s);
        if measured.len() != want.len() {
            return Verdict::Stop(format!(
                "feedback has {} joints, the trajectory {}",
                measured.len(),
                want.len()
            ));
        }
        for (j, (m, w)) in measured.iter().zip(&want).enumerate() {
            let e = (m - w).abs();
            if !(e <= self.config.tracking_tolerance_rad) {
                return Verdict::Stop(format!(
                    "joint `{}` is {e:.3} rad from the trajectory at {:.2} s (tolerance {})",
                    self.traj.joint_names.get(j).map_or("?", String::as_str),
                    now_s - self.start_s,
                    self.config.tracking_tolerance_rad
                ));
            }
        }
        Verdict::Continue
    }

    /// The clock at `now_s`: stale feedback is a stop.
    pub fn tick(&self, now_s: f64) -> Verdict {
        let age = now_s - self.last_feedback_s;
        if !(age <= self.config.stale_feedback_s) {
            return Verdict::Stop(format!(
                "no joint state for {:.0} ms (at most {:.0} ms)",
                age * 1e3,
                self.config.stale_feedback_s * 1e3
            ));
        }
        Verdict::Continue
    }

    /// Whether the trajectory's time is over at `now_s`.
    pub fn finished(&self, now_s: f64) -> bool {
        self.traj
            .points
            .last()
            .is_none_or(|p| now_s - self.start_s >= p.time_from_start_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use psi_msgs::{GripperCommand, JointTrajectoryPoint};

    fn trajectory(robot: &Robot, points: &[(f64, Vec<f64>)]) -> JointTrajectory {
        JointTrajectory {
            episode: 0,
            name: "t".into(),
            robot: robot.name.clone(),
            joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
            points: points
                .iter()
                .map(|(t, q)| JointTrajectoryPoint {
                    positions: q.clone(),
                    velocities: Vec::new(),
                    time_from_start_s: *t,
                })
                .collect(),
            gripper: vec![GripperCommand {
                time_from_start_s: 1.0,
                close: true,
            }],
            time_scale: 1.0,
            armed: false,
        }
    }

    #[test]
    fn a_point_past_a_joint_limit_is_refused_naming_the_joint() {
        let robot = Robot::load("xarm7").unwrap();
        let home = robot.config.home.clone();
        let mut beyond = home.clone();
        beyond[3] = robot.joints[3].upper + 0.01;
        let mut t = trajectory(&robot, &[(0.0, home.clone()), (1.0, beyond)]);
        let e = check(&robot, &mut t, &SafetyConfig::default()).unwrap_err();
        assert!(matches!(&e, SafetyError::Position { point: 1, .. }), "{e}");
        assert!(e.to_string().contains(&robot.joints[3].name), "{e}");
    }

    #[test]
    fn a_too_fast_trajectory_is_slowed_to_the_limit_or_refused() {
        let robot = Robot::load("panda").unwrap();
        let home = robot.config.home.clone();
        let mut moved = home.clone();
        // Joint 0 moves 1 rad in 0.5 s: 2 rad/s, against 0.5 × its URDF limit.
        moved[0] += 1.0;
        let allowed = robot.joints[0].velocity * 0.5;
        let points = [(0.0, home.clone()), (0.5, moved.clone()), (1.0, moved)];
        let mut t = trajectory(&robot, &points);
        check(&robot, &mut t, &SafetyConfig::default()).unwrap();
        let k = 2.0 / allowed;
        assert!((t.time_scale - k).abs() < 1e-6, "{} vs {k}", t.time_scale);
        assert!((t.points[1].time_from_start_s - 0.5 * k).abs() < 1e-6);
        assert!((t.gripper[0].time_from_start_s - k).abs() < 1e-6);
        // The middle point's velocity is the central difference; the ends are at rest.
        assert!((t.points[1].velocities[0] - 1.0 / (1.0 * k)).abs() < 1e-6);
        assert!(t.points[0].velocities.iter().all(|v| *v == 0.0));
        let mut t = trajectory(&robot, &points);
        let c = SafetyConfig {
            on_too_fast: TooFast::Refuse,
            ..SafetyConfig::default()
        };
        let e = check(&robot, &mut t, &c).unwrap_err();
        assert!(matches!(&e, SafetyError::Velocity { point: 0, .. }), "{e}");
        assert!(e.to_string().contains(&robot.joints[0].name), "{e}");
    }

    #[test]
    fn the_start_must_be_where_the_arm_is() {
        let robot = Robot::load("ur5e").unwrap();
        let home = robot.config.home.clone();
        let t = trajectory(&robot, &[(0.0, home.clone()), (1.0, home.clone())]);
        check_start(&t, &home, 0.05).unwrap();
        let mut off = home.clone();
        off[2] += 0.06;
        let e = check_start(&t, &off, 0.05).unwrap_err();
        assert!(e.to_string().contains(&robot.joints[2].name), "{e}");
    }

    #[test]
    fn stale_feedback_and_tracking_error_stop_the_arm() {
        let robot = Robot::load("gen3").unwrap();
        let home = robot.config.home.clone();
        let mut end = home.clone();
        end[1] += 0.4;
        let t = trajectory(&robot, &[(0.0, home.clone()), (2.0, end)]);
        let mut m = Monitor::new(t, SafetyConfig::default(), 10.0);
        // Halfway at 11 s, the arm where it should be: fine; 100 ms later without feedback: fine;
        // 150 ms: stale.
        let mut half = home.clone();
        half[1] += 0.2;
        assert_eq!(m.feedback(11.0, &half), Verdict::Continue);
        assert_eq!(m.tick(11.1), Verdict::Continue);
        assert!(matches!(m.tick(11.15), Verdict::Stop(r) if r.contains("150 ms")));
        // Still at home at 1.2 s (0.24 rad behind): stop, naming the joint.
        let v = m.feedback(11.2, &home);
        assert!(
            matches!(&v, Verdict::Stop(r) if r.contains(&robot.joints[1].name)),
            "{v:?}"
        );
        assert!(!m.finished(11.9) && m.finished(12.0));
    }
}
