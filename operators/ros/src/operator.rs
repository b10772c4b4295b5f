//! `capture.rosbag`: episodes from a bag, streamed as `capture.folder` streams folders.
//!
//! Same outputs as the other capture sources (`episode`, `color`, `depth`, `mask`,
//! `calibration`, `ground_truth`; see `psi_capture::operator`); a bag has no masks and no
//! ground truth, so those two stay silent. The bag is surveyed when the graph is built — a
//! missing topic or an unknown encoding fails the build, naming the file and the topic —
//! and read again, frame by frame, as the graph runs.

use psi_capture::operator::{outputs, send_frame};
use psi_msgs::EpisodeInfo;
use psi_operator::{BoxError, BuildInfo, Context, Instance, OperatorDef, PortSpec, Shape, Source};

use crate::import::{ImportConfig, ImportError, Survey};

/// `capture.rosbag`: see the module docs.
pub struct Rosbag;

impl OperatorDef for Rosbag {
    const NAME: &'static str = "capture.rosbag";
    const SUMMARY: &'static str = "episodes from a rosbag2 (MCAP) or a RealSense / ROS 1 bag: \
                                   color and depth paired by stamp, intrinsics from camera info";
    const SHAPE: Shape = Shape::Source;
    type Config = ImportConfig;
    fn outputs() -> Vec<PortSpec> {
        outputs()
    }
    fn check(c: &ImportConfig) -> Result<(), String> {
        if !c.path.exists() {
            return Err(format!("`path`: `{}` does not exist", c.path.display()));
        }
        if let Some(t) = &c.task
            && t.parse::<psi_capture::scene::Task>().is_err()
        {
            return Err(format!(
                "`task`: unknown task `{t}` (pick-place, pour, stir, draw)"
            ));
        }
        Ok(())
    }
    fn build(c: &ImportConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        let survey = Survey::of(c)?;
        Ok(Instance::Source(Box::new(BagSource { survey })))
    }
}

struct BagSource {
    survey: Survey,
}

impl Source for BagSource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        for w in &self.survey.warnings {
            tracing::warn!("{}: {w}", self.survey.color_topic());
        }
        let infos: Vec<EpisodeInfo> = self
            .survey
            .episodes
            .iter()
            .map(|(i, _)| i.clone())
            .collect();
        let total = infos.len() as u64;
        let mut announced = None;
        let mut failure: Option<BoxError> = None;
        let result = self.survey.frames(&mut |fr| {
            if ctx.stopping() {
                return Err(ImportError::Bad {
                    path: Default::default(),
                    reason: "stopping".into(),
                });
            }
            let info = &infos[fr.episode];
            if announced != Some(fr.episode) {
                if let Some(prev) = announced {
                    ctx.progress(prev as u64 + 1, total);
                }
                if let Err(e) = ctx.send("episode", info) {
                    failure = Some(e.into());
                    return Err(ImportError::Bad {
                        path: Default::default(),
                        reason: "send failed".into(),
                    });
                }
                announced = Some(fr.episode);
            }
            if let Err(e) = send_frame(ctx, info, fr.frame, &fr.rgbd) {
                failure = Some(e);
                return Err(ImportError::Bad {
                    path: Default::default(),
                    reason: "send failed".into(),
                });
            }
            Ok(())
        });
        if let Some(e) = failure {
            return Err(e);
        }
        if ctx.stopping() {
            return Ok(());
        }
        result?;
        ctx.progress(total, total);
        Ok(())
    }
}

/// Register `capture.rosbag`.
pub fn register(r: &mut psi_operator::Registry) {
    r.register::<Rosbag>();
}
