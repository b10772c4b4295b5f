//! The grasp head on held-out labels: how well the policy's K grasp probabilities predict
//! Simulate's pair labels of episodes it never trained on, against two baselines.
//!
//! * **chance**: scores that know nothing (AUC ½, accuracy ½);
//! * **prior**: each anchor scored by how often it was feasible in the task's kept training
//!   trajectories — what a head that ignores the image would learn at best.
//!
//! Per (tracker, task) and split (validation, which tuning the head may look at, and test):
//! the head's and the prior's AUC (the probability
//! that a feasible pair scores above an infeasible one, ties counting ½; the Mann–Whitney
//! statistic) and accuracy at 0.5, and how often each one's top-scored anchor is feasible —
//! the choice it would make among the anchors themselves.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::stats::Rate;

/// What the plan knows of one dataset's labels for the grasp head's score.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GraspLabels {
    /// The dataset node and the tracker whose full PSI row is scored.
    pub samples: String,
    pub tracker: String,
    pub task: String,
    /// Per anchor, the fraction of the task's kept training trajectories it was feasible on.
    pub prior: Vec<f64>,
    /// Each test episode's K labels.
    pub test: BTreeMap<String, Vec<bool>>,
    /// Each validation episode's K labels.
    #[serde(default)]
    pub validation: BTreeMap<String, Vec<bool>>,
}

/// The grasp head of one full PSI row on one task's test split.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GraspHeadScore {
    pub tracker: String,
    pub task: String,
    /// `validation` or `test`.
    pub split: String,
    /// Scored (episode, anchor) pairs, and how many of them are feasible.
    pub pairs: usize,
    pub feasible: usize,
    pub auc: Option<f64>,
    pub accuracy: f64,
    pub prior_auc: Option<f64>,
    pub prior_accuracy: f64,
    /// Episodes whose top-scored anchor is feasible, by the head and by the prior.
    pub top_feasible: Rate,
    pub prior_top_feasible: Rate,
}

/// The Mann–Whitney AUC of `scored` (score, label); `None` without both classes.
pub fn auc(scored: &[(f64, bool)]) -> Option<f64> {
    let pos: Vec<f64> = scored.iter().filter(|s| s.1).map(|s| s.0).collect();
    let neg: Vec<f64> = scored.iter().filter(|s| !s.1).map(|s| s.0).collect();
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut wins = 0.0;
    for p in &pos {
        for n in &neg {
            wins += if p > n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(wins / (pos.len() * neg.len()) as f64)
}

/// The fraction of `scored` on the right side of 0.5 (1 with nothing scored).
pub fn accuracy(scored: &[(f64, bool)]) -> f64 {
    if scored.is_empty() {
        return 1.0;
    }
    let right = scored.iter().filter(|(s, l)| (*s >= 0.5) == *l).count();
    right as f64 / scored.len() as f64
}

/// The first anchor with the highest score.
fn top(scores: &[f64]) -> Option<usize> {
    (0..scores.len()).reduce(|best, k| if scores[k] > scores[best] { k } else { best })
}

/// Scores the head's probabilities per episode (`head`) against the labels of `split`
/// (`validation` or `test`).
pub fn score(
    labels: &GraspLabels,
    split: &str,
    head: &BTreeMap<String, Vec<f32>>,
) -> GraspHeadScore {
    let (mut by_head, mut by_prior) = (Vec::new(), Vec::new());
    let (mut top_ok, mut prior_ok, mut episodes) = (0, 0, 0);
    let episodes_of = match split {
        "validation" => &labels.validation,
        _ => &labels.test,
    };
    for (episode, l) in episodes_of {
        let Some(p) = head.get(episode) else { continue };
        let p: Vec<f64> = p.iter().map(|&x| x as f64).collect();
        episodes += 1;
        for (k, &feasible) in l.iter().enumerate() {
            by_head.push((p.get(k).copied().unwrap_or(0.0), feasible));
            by_prior.push((labels.prior.get(k).copied().unwrap_or(0.0), feasible));
        }
        let ok = |k: Option<usize>| k.and_then(|k| l.get(k)).copied().unwrap_or(false) as usize;
        top_ok += ok(top(&p));
        prior_ok += ok(top(&labels.prior));
    }
    GraspHeadScore {
        tracker: labels.tracker.clone(),
        task: labels.task.clone(),
        split: split.into(),
        pairs: by_head.len(),
        feasible: by_head.iter().filter(|s| s.1).count(),
        auc: auc(&by_head),
        accuracy: accuracy(&by_head),
        prior_auc: auc(&by_prior),
        prior_accuracy: accuracy(&by_prior),
        top_feasible: Rate::new(top_ok, episodes),
        prior_top_feasible: Rate::new(prior_ok, episodes),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_is_the_share_of_feasible_pairs_ranked_above_infeasible_ones() {
        assert_eq!(auc(&[(0.9, true), (0.1, false)]), Some(1.0));
        assert_eq!(auc(&[(0.1, true), (0.9, false)]), Some(0.0));
        assert_eq!(auc(&[(0.5, true), (0.5, false)]), Some(0.5));
        // 2 feasible × 2 infeasible: (0.8 > 0.3, 0.8 > 0.6, 0.4 > 0.3, 0.4 < 0.6) = 3/4.
        let s = [(0.8, true), (0.4, true), (0.3, false), (0.6, false)];
        assert_eq!(auc(&s), Some(0.75));
        assert_eq!(accuracy(&s), 0.5);
        assert_eq!(auc(&[(0.8, true)]), None);
    }

    #[test]
    fn the_head_and_the_prior_are_scored_on_the_same_test_pairs() {
        let labels = GraspLabels {
            samples: "data-model".into(),
            tracker: "model".into(),
            task: "pour".into(),
            prior: vec![0.9, 0.2, 0.6],
            test: [
                ("pour-20".to_string(), vec![false, true, true]),
                ("pour-21".to_string(), vec![true, false, false]),
                // No prediction for it: not scored.
                ("pour-22".to_string(), vec![true, true, true]),
            ]
            .into_iter()
            .collect(),
            validation: [("pour-12".to_string(), vec![false, false, true])]
                .into_iter()
                .collect(),
        };
        let head: BTreeMap<String, Vec<f32>> = [
            ("pour-20".to_string(), vec![0.1, 0.7, 0.8]),
            ("pour-21".to_string(), vec![0.6, 0.4, 0.2]),
        ]
        .into_iter()
        .collect();
        let s = score(&labels, "test", &head);
        assert_eq!((s.pairs, s.feasible), (6, 3));
        assert_eq!((s.auc, s.accuracy), (Some(1.0), 1.0));
        // The prior puts anchor 0 first: wrong on pour-20, right on pour-21.
        assert_eq!(
            (s.top_feasible.successes, s.prior_top_feasible.successes),
            (2, 1)
        );
        assert_eq!(s.top_feasible.trials, 2);
        assert!(s.prior_auc.unwrap() < 1.0);
        // The validation split is scored apart: no prediction for pour-12, nothing scored.
        let v = score(&labels, "validation", &head);
        assert_eq!(
            (v.split.as_str(), v.pairs, v.top_feasible.trials),
            ("validation", 0, 0)
        );
    }
}
