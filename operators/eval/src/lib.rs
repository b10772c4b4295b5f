//! `psi-eval`: the paper's experiments (§4) as nodes of the main job's graph.
//!
//! The evaluation sits above the four PSI stages, as the command line does: it is the one
//! crate that knows all of them. Its work is split so that every expensive part is a node of
//! its own that a lab can place and pool:
//!
//! ```text
//! imitate.dataset ─┐                    ┌─ jobs ─────► imitate.train (a pool) ─┐ policies
//! trackers ────────┼─► eval.plan ───────┼─ requests ─► imitate.predict ◄───────┘
//! oracle, frames ──┘      ▲             │                  │ predictions
//!   imitate.train ────────┘ pretrained  ├─ trials ───► execute.trials ─► outcomes
//!   (pretraining)                       └─ plan ─────────────────────────► eval.report
//! ```
//!
//! 1. [`experiment::plan`] (node `eval.plan`): once every sample, trajectory and first frame
//!    is in, split each task's episodes into training and held-out ones, and turn every row
//!    of the paper's tables (ablation, data scaling, embodiments, pretraining, diagnostics)
//!    into training jobs (one per policy; rows that share a policy share its job),
//!    prediction requests and trials.
//! 2. `imitate.train` trains the jobs (any number of workers, on any machines: a job carries
//!    its samples and starting weights), `imitate.predict` runs each trained policy on its
//!    held-out first frames, `execute.trials` runs each prediction on the simulated arm and
//!    judges it with the task criterion.
//! 3. [`experiment::tabulate`] (node `eval.report`): count each row's successes on the
//!    validation and the test split, with their Wilson intervals and each row's paired test
//!    against full PSI ([`stats`]), and write [`report`]'s folder: `results.json`,
//!    `report.md`, pictures.
//!
//! The outcome is the same whatever the placement: jobs are self-contained and seeded, and
//! the report orders every trial by its id in the plan, not by when it finished.

pub mod experiment;
pub mod grasp_head;
pub mod operator;
pub mod report;
pub mod stats;
