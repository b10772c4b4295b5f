//! `psi demo generate`: synthetic demonstrations written as episode folders ([`crate::folder`]).

use std::path::{Path, PathBuf};

use crate::folder::{EpisodeWriter, FolderError};
use crate::scene::Task;
use crate::synth::{EpisodeOptions, RgbdFrame, SyntheticEpisode};

/// What was written.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpisodeSummary {
    pub dir: PathBuf,
    pub task: Task,
    pub seed: u64,
    pub frames: usize,
    /// The goal point in the first image (pixels).
    pub goal_px: [f32; 2],
    pub hard_case: Option<String>,
}

/// Render episode `seed` of `task` into `dir` (created).
pub fn generate(
    task: Task,
    seed: u64,
    options: &EpisodeOptions,
    dir: &Path,
) -> Result<EpisodeSummary, FolderError> {
    let mut episode = SyntheticEpisode::new(task, seed, options);
    let info = episode.info(0, 0);
    let mut writer = EpisodeWriter::create(dir, &info)?;
    let mut frame = RgbdFrame::default();
    for f in 0..episode.frames() {
        episode.render(f, &mut frame);
        writer.write_frame(&frame)?;
    }
    writer.finish(Some(&episode.ground_truth(0)), Some(seed))?;
    Ok(EpisodeSummary {
        dir: dir.to_path_buf(),
        task: episode.task,
        seed,
        frames: episode.frames(),
        goal_px: episode.goal_point_px(),
        hard_case: info.hard_case,
    })
}
