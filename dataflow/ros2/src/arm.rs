//! The arm driver: psi's commanded joint trajectories to a ros2_control
//! `JointTrajectoryController` (the interface the xArm, Franka and UR ROS 2 drivers accept),
//! `sensor_msgs/JointState` back as feedback.
//!
//! For each trajectory ([`Arm::run`]): an unarmed one is only logged. Otherwise the driver
//! waits for a joint state (`feedback_timeout_s`), checks that the arm stands within
//! `start_tolerance_rad` of the trajectory's first point ([`safety::check_start`]), publishes
//! the `trajectory_msgs/JointTrajectory` (stamp 0: start on arrival), and watches the joint
//! states ([`safety::Monitor`]): feedback older than `stale_feedback_s` or a joint further than
//! `tracking_tolerance_rad` from the trajectory is a stop — an empty trajectory, on which the
//! controller holds its position. The limits themselves were checked when `execute.robot` made
//! the trajectory.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use psi_execute::safety::{self, Monitor, SafetyConfig, Verdict};
use psi_msgs::JointTrajectory;
use psi_ros::msg::{Header2, JointState};
use psi_ros::wire::{Wire, encode_cdr};

use crate::names;
use crate::node::{NodeConfig, Publisher, Ros2Error, Ros2Node, Subscription};

/// The driver's settings.
#[derive(Clone, Debug, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// The ROS 2 node the driver is.
    pub node: NodeConfig,
    /// The controller's command topic.
    pub trajectory_topic: String,
    /// The arm's joint states.
    pub joint_states_topic: String,
    pub safety: SafetyConfig,
    /// How long to wait for the first joint state before refusing, seconds.
    pub feedback_timeout_s: f64,
}

impl Default for ArmConfig {
    fn default() -> ArmConfig {
        ArmConfig {
            node: NodeConfig {
                name: "psi_arm".into(),
                ..NodeConfig::default()
            },
            trajectory_topic: "/joint_trajectory_controller/joint_trajectory".into(),
            joint_states_topic: "/joint_states".into(),
            safety: SafetyConfig::default(),
            feedback_timeout_s: 2.0,
        }
    }
}

/// What became of one trajectory.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "outcome", rename_all = "kebab-case")]
pub enum Outcome {
    /// Not armed: logged, nothing sent.
    Logged,
    /// Sent and followed to its end.
    Completed { seconds: f64 },
    /// Sent, then stopped.
    Stopped { reason: String },
    /// Not sent.
    Refused { reason: String },
}

type Feedback = Arc<Mutex<Option<(Instant, JointState<Header2>)>>>;

/// A connected driver.
pub struct Arm {
    config: ArmConfig,
    _node: Ros2Node,
    publisher: Publisher,
    _states: Subscription,
    feedback: Feedback,
    bad_states: Arc<Mutex<u64>>,
}

impl Arm {
    pub fn connect(config: &ArmConfig) -> Result<Arm, Ros2Error> {
        config.safety.validate().map_err(Ros2Error::Config)?;
        if !(config.feedback_timeout_s > 0.0 && config.feedback_timeout_s <= 600.0) {
            return Err(Ros2Error::Config(format!(
                "`feedback_timeout_s` must be in (0, 600], not {}",
                config.feedback_timeout_s
            )));
        }
        let node = Ros2Node::open(&config.node)?;
        let publisher = node.publisher(&config.trajectory_topic, &names::JOINT_TRAJECTORY, 10)?;
        let feedback: Feedback = Arc::new(Mutex::new(None));
        let bad_states = Arc::new(Mutex::new(0u64));
        let (f, bad) = (feedback.clone(), bad_states.clone());
        let states = node.subscribe(
            &config.joint_states_topic,
            &names::JOINT_STATE,
            10,
            move |r| match Wire::Cdr.decode::<JointState<Header2>>(&r.payload) {
                Ok(s) => *f.lock().unwrap_or_else(|p| p.into_inner()) = Some((Instant::now(), s)),
                Err(_) => *bad.lock().unwrap_or_else(|p| p.into_inner()) += 1,
            },
        )?;
        Ok(Arm {
            config: config.clone(),
            _node: node,
            publisher,
            _states: states,
            feedback,
            bad_states,
        })
    }

    /// The latest joint state, with its age.
    fn latest(&self) -> Option<(Instant, JointState<Header2>)> {
        self.feedback
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Joint states that did not decode as `sensor_msgs/JointState`, so far.
    pub fn bad_states(&self) -> u64 {
        *self.bad_states.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn stop(&self) -> Result<(), Ros2Error> {
        let empty = psi_ros::msg::JointTrajectory::<Header2> {
            joint_names: Vec::new(),
            ..Default::default()
        };
        self.publisher
            .put(encode_cdr(&empty).map_err(Ros2Error::Config)?)
    }

    /// Run one trajectory (see the module docs); `stopping` is polled while the arm moves.
    pub fn run(
        &self,
        traj: &JointTrajectory,
        stopping: &dyn Fn() -> bool,
    ) -> Result<Outcome, Ros2Error> {
        if !traj.armed {
            tracing::info!(
                episode = %traj.name,
                points = traj.points.len(),
                "trajectory not armed: logged, not sent (set `armed: true` on execute.robot)"
            );
            return Ok(Outcome::Logged);
        }
        let refuse = |reason: String| Ok(Outcome::Refused { reason });
        let Some(last) = traj.points.last() else {
            return refuse("the trajectory has no points".into());
        };
        let duration = last.time_from_start_s;
        // A fresh joint state first.
        let waited = Instant::now();
        let fresh = Duration::from_secs_f64(self.config.safety.stale_feedback_s);
        let start = loop {
            if let Some((at, s)) = self.latest()
                && at.elapsed() <= fresh
            {
                break s;
            }
            if waited.elapsed().as_secs_f64() > self.config.feedback_timeout_s || stopping() {
                return refuse(format!(
                    "no joint state on `{}` within {} s",
                    self.config.joint_states_topic, self.config.feedback_timeout_s
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let measured = match start.positions_of(&traj.joint_names) {
            Ok(q) => q,
            Err(e) => return refuse(e),
        };
        if let Err(e) = safety::check_start(traj, &measured, self.config.safety.start_tolerance_rad)
        {
            return refuse(e.to_string());
        }
        let msg = psi_ros::msg::JointTrajectory::from_psi(traj);
        self.publisher
            .put(encode_cdr(&msg).map_err(Ros2Error::Config)?)?;
        let clock = Instant::now();
        let mut monitor = Monitor::new(traj.clone(), self.config.safety.clone(), 0.0);
        let mut seen = clock;
        // Bounded: the trajectory's time and a little more for the arm to settle.
        while clock.elapsed().as_secs_f64() < duration + 5.0 {
            if stopping() {
                self.stop()?;
                return Ok(Outcome::Stopped {
                    reason: "the run was stopped".into(),
                });
            }
            if let Some((at, s)) = self.latest()
                && at > seen
            {
                seen = at;
                let now = at.duration_since(clock).as_secs_f64();
                let verdict = match s.positions_of(&traj.joint_names) {
                    Ok(q) => monitor.feedback(now, &q),
                    Err(e) => Verdict::Stop(e),
                };
                if let Verdict::Stop(reason) = verdict {
                    self.stop()?;
                    return Ok(Outcome::Stopped { reason });
                }
            }
            let now = clock.elapsed().as_secs_f64();
            if let Verdict::Stop(reason) = monitor.tick(now) {
                self.stop()?;
                return Ok(Outcome::Stopped { reason });
            }
            if monitor.finished(now) {
                return Ok(Outcome::Completed { seconds: now });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.stop()?;
        Ok(Outcome::Stopped {
            reason: format!("not finished {:.1} s after its end", 5.0),
        })
    }
}
