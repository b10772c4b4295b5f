//! One evaluation trial (paper §4, simulation proxy evaluation): a held-out episode's
//! observation → the policy's prediction → candidate grasps → the chosen grasp → the motion
//! on the simulated arm → the task criterion against the held-out demonstration.

use nalgebra::{Isometry3, Point3};
use psi_msgs::{ObjectTrajectory, PolicyPrediction, Pose};
use psi_sim::{AnchorGrid, TaskCriterion};
use serde::{Deserialize, Serialize};

use crate::backend::{BackendError, Execution, Rehearsal, RobotBackend};
use crate::grasps::{AnchorGridGrasps, GraspCandidate, GraspGenerator, GraspScene, for_object};
use crate::plan::MotionPlan;
use crate::select::{Chosen, Selection, choose, ranked};

/// What a trial sees of the held-out episode.
pub struct Observation<'a> {
    pub prediction: &'a PolicyPrediction,
    /// The object centre u (from the first frame, as the tracker computed it).
    pub centre: Point3<f64>,
    /// The object's size as the tracker saw it (its collision cylinder while standing and
    /// held): the size the pair labels were computed with.
    pub object_radius_m: f64,
    pub object_height_m: f64,
    /// The object's first-frame points and the camera position (base frame), for the
    /// grasp generators.
    pub cloud: &'a [Point3<f64>],
    pub camera: Point3<f64>,
    pub object: Option<&'a str>,
}

/// How trials run.
#[derive(Clone, Debug)]
pub struct TrialSettings {
    pub selection: Selection,
    pub grid: AnchorGrid,
    /// The motion's duration: the 16 waypoints are spread over it.
    pub duration_s: f64,
    /// Seeds the naive baseline's choice (mixed with the episode number).
    pub seed: u64,
}

impl Default for TrialSettings {
    fn default() -> Self {
        TrialSettings {
            selection: Selection::Policy,
            grid: AnchorGrid::default(),
            duration_s: 4.0,
            seed: 0,
        }
    }
}

/// The outcome of one trial.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Trial {
    pub name: String,
    pub task: Option<String>,
    pub selection: Selection,
    pub generator: String,
    pub candidates: usize,
    pub chosen: Option<Chosen>,
    pub success: bool,
    /// `no-candidate`, an execution failure (`unreachable`, `joint-limit`, `collision`) or
    /// `criterion`.
    pub failure: Option<String>,
    pub reason: Option<String>,
    /// Candidates rehearsed in simulation before the run ([`Selection::Simulated`]).
    #[serde(default)]
    pub rehearsals: usize,
    /// Wall-clock seconds the rehearsals took (their cost; not part of the result).
    #[serde(default)]
    pub rehearsal_s: f64,
}

/// Everything a trial made, for reports and pictures.
pub struct TrialRecord {
    pub trial: Trial,
    pub candidates: Vec<GraspCandidate>,
    pub plan: Option<MotionPlan>,
    pub execution: Option<Execution>,
}

/// The candidates for an observation: the object's built-in generator, or the anchor grid
/// when that finds none (an antipodal sampler on a cloud too sparse for normals).
pub fn candidates(obs: &Observation, grid: &AnchorGrid) -> (String, Vec<GraspCandidate>) {
    let scene = GraspScene {
        centre: obs.centre,
        cloud: obs.cloud.to_vec(),
        camera: obs.camera,
    };
    let g = for_object(obs.object, grid);
    let c = g.candidates(&scene);
    if !c.is_empty() {
        return (g.name().to_string(), c);
    }
    let fallback = AnchorGridGrasps { grid: grid.clone() };
    (
        format!("{} → anchor-grid", g.name()),
        fallback.candidates(&scene),
    )
}

/// The demonstration as the motion of the point `centre` (u) attached to the object, with the
/// base's axes at frame 0: the frame the policy's trajectories live in, so the executed
/// motion and the demonstration are compared point for point whatever reference point the
/// ground truth uses.
pub fn anchored_at(demo: &ObjectTrajectory, centre: &Point3<f64>) -> Vec<Isometry3<f64>> {
    let poses: Vec<Isometry3<f64>> = demo.poses.iter().map(Pose::to_isometry).collect();
    let Some(first) = poses.first() else {
        return poses;
    };
    let to_u = first.inverse() * Isometry3::translation(centre.x, centre.y, centre.z);
    poses.iter().map(|p| p * to_u).collect()
}

/// The motion plan of candidate `c` for this observation.
fn plan_for(
    obs: &Observation,
    demo: &ObjectTrajectory,
    s: &TrialSettings,
    c: &GraspCandidate,
) -> MotionPlan {
    let mut plan =
        MotionPlan::from_prediction(obs.prediction, &obs.centre, s.duration_s, c.clone());
    plan.object_radius_m = obs.object_radius_m;
    plan.object_height_m = obs.object_height_m;
    plan.obstacles = demo.obstacles.clone();
    plan
}

/// Run one trial on `backend`, judged by `criterion` against `demo` (the held-out
/// demonstration, base frame; it also gives the scene's obstacles and the object's size).
///
/// With [`Selection::Simulated`] and a `rehearsal`, each candidate (best-scored first) is
/// first simulated with the predicted motion and judged by `criterion` against that
/// prediction — the held-out demonstration is not known at test time — and the first that
/// succeeds runs; when none does, the best-scored one runs, as in full PSI.
pub fn run_trial(
    backend: &mut dyn RobotBackend,
    obs: &Observation,
    demo: &ObjectTrajectory,
    criterion: Option<&TaskCriterion>,
    s: &TrialSettings,
    rehearsal: Option<&Rehearsal>,
) -> Result<TrialRecord, BackendError> {
    let p = obs.prediction;
    let (generator, all) = candidates(obs, &s.grid);
    // Stable grasps the arm cannot reach are no candidates at all.
    let cands: Vec<GraspCandidate> = all.into_iter().filter(|c| backend.reachable(c)).collect();
    let anchors = s.grid.grasps(&obs.centre);
    let seed = s.seed ^ (p.episode as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut rehearsals = 0;
    let rehearsing = std::time::Instant::now();
    let chosen = match (s.selection, rehearsal) {
        (Selection::Simulated, Some(sim)) => {
            let order = ranked(&cands, &anchors, &p.grasp_probabilities);
            let feasible = order.iter().find(|c| {
                rehearsals += 1;
                sim.succeeds(&plan_for(obs, demo, s, &cands[c.candidate]), criterion)
            });
            feasible.or(order.first()).cloned()
        }
        _ => choose(&cands, &anchors, &p.grasp_probabilities, s.selection, seed),
    };
    let rehearsal_s = match rehearsals {
        0 => 0.0,
        _ => rehearsing.elapsed().as_secs_f64(),
    };
    let mut trial = Trial {
        name: p.name.clone(),
        task: p.task.clone(),
        selection: s.selection,
        generator,
        candidates: cands.len(),
        chosen: chosen.clone(),
        success: false,
        failure: None,
        reason: None,
        rehearsals,
        rehearsal_s,
    };
    let Some(c) = chosen else {
        trial.failure = Some("no-candidate".into());
        return Ok(TrialRecord {
            trial,
            candidates: cands,
            plan: None,
            execution: None,
        });
    };
    let plan = plan_for(obs, demo, s, &cands[c.candidate]);
    let e = backend.execute(&plan)?;
    if !e.completed {
        trial.failure = e.failure.clone();
        trial.reason = e.reason.clone();
    } else {
        let demo_poses = anchored_at(demo, &obs.centre);
        match criterion.map(|c| c.check(&e.executed_object, &demo_poses)) {
            Some(Some(reason)) => {
                trial.failure = Some("criterion".into());
                trial.reason = Some(reason);
            }
            _ => trial.success = true,
        }
    }
    Ok(TrialRecord {
        trial,
        candidates: cands,
        plan: Some(plan),
        execution: Some(e),
    })
}
