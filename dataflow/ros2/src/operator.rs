//! `ros2.arm`: the arm driver as a graph node. Each `commands` message (a
//! `psi.msgs.JointTrajectory` from `execute.robot`) is run on the arm ([`crate::arm`]); what
//! became of it goes out on `results`.

use psi_msgs::JointTrajectory;
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, Payload, PortSpec,
    Shape,
};
use serde::{Deserialize, Serialize};

use crate::arm::{Arm, ArmConfig, Outcome};

/// What `ros2.arm` did with one trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ArmResult {
    pub episode: u32,
    pub name: String,
    /// `logged`, `completed`, `stopped` or `refused`.
    pub outcome: String,
    pub reason: Option<String>,
}

psi_msgs::json_payload!(ArmResult, "psi.ros2.ArmResult");

/// `ros2.arm`.
pub struct ArmOp;

impl OperatorDef for ArmOp {
    const NAME: &'static str = "ros2.arm";
    const SUMMARY: &'static str = "drives a ROS 2 arm through rmw_zenoh: the commanded joint \
                                   trajectories to its JointTrajectoryController, its joint \
                                   states watched (stale feedback or tracking error: stop)";
    const SHAPE: Shape = Shape::Operator;
    type Config = ArmConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<JointTrajectory>(
            "commands",
            "execute.robot's commanded trajectories (only `armed` ones move the arm)",
        )]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<ArmResult>(
            "results",
            "what became of each trajectory: logged, completed, stopped or refused, and why",
        )]
    }
    fn check(c: &ArmConfig) -> Result<(), String> {
        c.node.validate().map_err(|e| e.to_string())?;
        c.safety.validate()
    }
    fn build(c: &ArmConfig, b: &BuildInfo) -> Result<Instance, BoxError> {
        if b.workers > 1 {
            return Err(format!("`{}` drives one arm: it cannot be a work pool", b.node).into());
        }
        Ok(Instance::Operator(Box::new(ArmRunner {
            arm: Arm::connect(c)?,
        })))
    }
}

struct ArmRunner {
    arm: Arm,
}

impl Operator for ArmRunner {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        ctx: &mut Context,
    ) -> Result<(), BoxError> {
        let t = JointTrajectory::decode(&msg.body)?;
        let outcome = {
            let stopping = || ctx.stopping();
            self.arm.run(&t, &stopping)?
        };
        let (outcome, reason) = match outcome {
            Outcome::Logged => ("logged", None),
            Outcome::Completed { .. } => ("completed", None),
            Outcome::Stopped { reason } => ("stopped", Some(reason)),
            Outcome::Refused { reason } => ("refused", Some(reason)),
        };
        if let Some(r) = &reason {
            tracing::warn!(episode = %t.name, "{outcome}: {r}");
        }
        ctx.send(
            "results",
            &ArmResult {
                episode: t.episode,
                name: t.name.clone(),
                outcome: outcome.into(),
                reason,
            },
        )?;
        Ok(())
    }
}

/// Register `ros2.arm` and `ros2.camera`.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<ArmOp>().register::<crate::camera::CameraOp>();
}
