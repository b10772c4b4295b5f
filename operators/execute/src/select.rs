//! Choosing the grasp (paper §3.5): each candidate takes the score of the anchor grasp with
//! the smallest rotation difference, and the best-scored candidate runs. The naive baseline
//! of the ablation picks a candidate at random instead. Test-time simulation (beyond the
//! paper, which found it too slow at 9.68 s a pair) rehearses the candidates in simulation,
//! best-scored first, and runs the first that succeeds ([`crate::evaluate::run_trial`]).

use nalgebra::UnitQuaternion;
use psi_sim::AnchorGrasp;
use serde::{Deserialize, Serialize};

use crate::grasps::GraspCandidate;

/// How a grasp is chosen among the candidates.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Selection {
    /// The policy's score of the nearest anchor (full PSI).
    #[default]
    Policy,
    /// A random candidate (the "naive grasp" ablation), seeded.
    Random,
    /// Test-time simulation: the candidates in [`ranked`] order, each rehearsed in simulation
    /// with the predicted motion; the first that succeeds runs, and the best-scored one when
    /// none does.
    Simulated,
}

/// The chosen candidate and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chosen {
    pub candidate: usize,
    /// Its nearest anchor, and that anchor's predicted success probability.
    pub anchor: usize,
    pub score: f32,
    /// The rotation between the candidate and its anchor, radians.
    pub rotation_difference_rad: f64,
}

/// The magnitude of the rotation between two orientations (radians, in [0, π]).
pub fn rotation_difference(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// The anchor nearest `candidate` in rotation (the first of equals), and the difference.
pub fn nearest_anchor(candidate: &GraspCandidate, anchors: &[AnchorGrasp]) -> Option<(usize, f64)> {
    anchors
        .iter()
        .enumerate()
        .map(|(k, a)| {
            (
                k,
                rotation_difference(&candidate.grasp.rotation, &a.grasp.rotation),
            )
        })
        .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
}

/// splitmix64: the naive baseline's deterministic "random" choice.
fn splitmix(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Every candidate with its nearest anchor's score, best first (candidate order among equal
/// scores).
pub fn ranked(
    candidates: &[GraspCandidate],
    anchors: &[AnchorGrasp],
    probabilities: &[f32],
) -> Vec<Chosen> {
    let mut scored = scored(candidates, anchors, probabilities);
    scored.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.candidate.cmp(&b.candidate))
    });
    scored
}

fn scored(
    candidates: &[GraspCandidate],
    anchors: &[AnchorGrasp],
    probabilities: &[f32],
) -> Vec<Chosen> {
    candidates
        .iter()
        .enumerate()
        .filter_map(|(i, c)| {
            let (k, d) = nearest_anchor(c, anchors)?;
            Some(Chosen {
                candidate: i,
                anchor: k,
                score: probabilities.get(k).copied().unwrap_or(0.0),
                rotation_difference_rad: d,
            })
        })
        .collect()
}

/// Choose among `candidates` given the K anchors and the policy's K probabilities; `seed`
/// drives [`Selection::Random`]. `None` without candidates. [`Selection::Simulated`] chooses
/// as [`Selection::Policy`] here: its rehearsals need the arm ([`crate::evaluate::run_trial`]).
pub fn choose(
    candidates: &[GraspCandidate],
    anchors: &[AnchorGrasp],
    probabilities: &[f32],
    how: Selection,
    seed: u64,
) -> Option<Chosen> {
    let scored = scored(candidates, anchors, probabilities);
    match how {
        Selection::Policy | Selection::Simulated => scored
            .into_iter()
            .reduce(|best, c| if c.score > best.score { c } else { best }),
        Selection::Random => {
            if scored.is_empty() {
                return None;
            }
            let i = (splitmix(seed) % scored.len() as u64) as usize;
            scored.into_iter().nth(i)
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};
    use psi_sim::AnchorGrid;

    use super::*;

    fn candidate_near(a: &AnchorGrasp, tilt: f64) -> GraspCandidate {
        let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt) * a.grasp.rotation;
        let mut g = a.grasp;
        g.rotation = r;
        GraspCandidate {
            grasp: g,
            pregrasp: a.pregrasp,
            source: "test".into(),
        }
    }

    #[test]
    fn each_candidate_takes_its_nearest_anchors_score_and_the_best_wins() {
        let anchors = AnchorGrid::default().grasps(&Point3::new(0.4, 0.0, 0.1));
        // Candidates a little off anchors 1, 6 and 3.
        let cands = vec![
            candidate_near(&anchors[1], 0.1),
            candidate_near(&anchors[6], -0.15),
            candidate_near(&anchors[3], 0.05),
        ];
        for (c, k) in cands.iter().zip([1, 6, 3]) {
            let (n, d) = nearest_anchor(c, &anchors).unwrap();
            assert_eq!(n, k);
            assert!(d > 0.0 && d < 0.2);
        }
        let mut p = vec![0.1f32; 8];
        p[6] = 0.9;
        p[3] = 0.5;
        let best = choose(&cands, &anchors, &p, Selection::Policy, 0).unwrap();
        assert_eq!((best.candidate, best.anchor, best.score), (1, 6, 0.9));
        p[3] = 0.95;
        assert_eq!(
            choose(&cands, &anchors, &p, Selection::Policy, 0)
                .unwrap()
                .candidate,
            2
        );
    }

    #[test]
    fn the_naive_baseline_is_seeded_and_covers_every_candidate() {
        let anchors = AnchorGrid::default().grasps(&Point3::new(0.4, 0.0, 0.1));
        let cands: Vec<GraspCandidate> = anchors.iter().map(|a| candidate_near(a, 0.0)).collect();
        let p = vec![0.5f32; 8];
        let picks: Vec<usize> = (0..64)
            .map(|s| {
                choose(&cands, &anchors, &p, Selection::Random, s)
                    .unwrap()
                    .candidate
            })
            .collect();
        let again: Vec<usize> = (0..64)
            .map(|s| {
                choose(&cands, &anchors, &p, Selection::Random, s)
                    .unwrap()
                    .candidate
            })
            .collect();
        assert_eq!(picks, again);
        for i in 0..8 {
            assert!(picks.contains(&i), "candidate {i} never picked");
        }
        assert!(choose(&[], &anchors, &p, Selection::Policy, 0).is_none());
    }
}
