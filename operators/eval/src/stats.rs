//! How sure a success rate is, and whether one row beats another on the same episodes.
//!
//! * [`wilson`]: the 95 % Wilson score interval of a rate k/n. Unlike the normal
//!   approximation p ± z·√(p(1−p)/n) it stays inside [0, 1] and is not empty at k = 0 or
//!   k = n, which at 20 trials a cell is most cells:
//!   `(p̂ + z²/2n ± z·√(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)`, z = 1.96.
//! * [`mcnemar_exact`]: two rows run on the same episodes differ only on the *discordant*
//!   episodes, b where the first succeeds alone and c where the second does. Under "no
//!   difference" each discordant episode goes either way with probability ½, so the exact
//!   two-sided p-value is `min(1, 2·P[X ≤ min(b, c)])`, X ~ Binomial(b + c, ½) (McNemar's
//!   test without the χ² approximation, which is poor at these counts; the same as an exact
//!   sign test on the paired outcomes).

use serde::{Deserialize, Serialize};
use statrs::distribution::{Binomial, DiscreteCDF};

/// The normal quantile of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// The 95 % Wilson score interval of `successes` out of `trials` (`[0, 1]` with no trials).
pub fn wilson(successes: usize, trials: usize) -> [f64; 2] {
    if trials == 0 {
        return [0.0, 1.0];
    }
    let n = trials as f64;
    let p = successes.min(trials) as f64 / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The exact two-sided McNemar p-value of `b` episodes won by one row alone against `c` won
/// by the other alone (1 when there is no discordant episode).
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = (b + c) as u64;
    if n == 0 {
        return 1.0;
    }
    match Binomial::new(0.5, n) {
        Ok(x) => (2.0 * x.cdf(b.min(c) as u64)).min(1.0),
        Err(_) => 1.0,
    }
}

/// Successes out of trials with their 95 % Wilson interval.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Rate {
    pub successes: usize,
    pub trials: usize,
    pub interval: [f64; 2],
}

impl Rate {
    pub fn new(successes: usize, trials: usize) -> Rate {
        Rate {
            successes,
            trials,
            interval: wilson(successes, trials),
        }
    }
}

/// One row against another over the same episodes: the discordant counts and McNemar's
/// exact p-value.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Paired {
    /// Episodes this row succeeded on and the other did not.
    pub wins: usize,
    /// Episodes the other row succeeded on and this one did not.
    pub losses: usize,
    /// Episodes both ran (the pairs).
    pub episodes: usize,
    pub p_value: f64,
}

impl Paired {
    /// Pairs `a` and `b` by episode: (episode, success) lists in any order; episodes only one
    /// of them ran do not count.
    pub fn of(a: &[(String, bool)], b: &[(String, bool)]) -> Paired {
        let (mut wins, mut losses, mut episodes) = (0, 0, 0);
        for (e, sa) in a {
            if let Some((_, sb)) = b.iter().find(|(f, _)| f == e) {
                episodes += 1;
                wins += (*sa && !*sb) as usize;
                losses += (!*sa && *sb) as usize;
            }
        }
        Paired {
            wins,
            losses,
            episodes,
            p_value: mcnemar_exact(wins, losses),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values_and_stays_in_the_unit_interval() {
        // Newcombe (1998), Table I: 81/263 → 0.2553–0.3662; 15/148 → 0.0624–0.1605;
        // 0/10 → 0–0.2775; 10/10 → 0.7225–1.
        for (k, n, lo, hi) in [
            (81, 263, 0.2553, 0.3662),
            (15, 148, 0.0624, 0.1605),
            (0, 10, 0.0, 0.2775),
            (10, 10, 0.7225, 1.0),
        ] {
            let [a, b] = wilson(k, n);
            assert!(
                (a - lo).abs() < 5e-4 && (b - hi).abs() < 5e-4,
                "{k}/{n}: {a} {b}"
            );
        }
        // 16/20 (the paper's pick-place rate at 20 trials) is far from ±0 wide.
        let [a, b] = wilson(16, 20);
        assert!(
            (a - 0.584).abs() < 1e-3 && (b - 0.919).abs() < 1e-3,
            "{a} {b}"
        );
        assert_eq!(wilson(0, 0), [0.0, 1.0]);
    }

    #[test]
    fn mcnemar_is_the_exact_binomial_tail_on_the_discordant_pairs() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // 6 wins, 0 losses: 2 · 0.5⁶ = 0.03125.
        assert!((mcnemar_exact(6, 0) - 0.03125).abs() < 1e-12);
        assert!((mcnemar_exact(0, 6) - 0.03125).abs() < 1e-12);
        // 5 against 1: 2 · (1 + 6) / 64 = 0.21875.
        assert!((mcnemar_exact(5, 1) - 0.21875).abs() < 1e-12);
        assert_eq!(mcnemar_exact(3, 3), 1.0);
        let e = |v: &[(&str, bool)]| -> Vec<(String, bool)> {
            v.iter().map(|(n, s)| (n.to_string(), *s)).collect()
        };
        let a = e(&[("a", true), ("b", true), ("c", false), ("d", true)]);
        let b = e(&[("d", false), ("c", true), ("b", true), ("x", false)]);
        let p = Paired::of(&a, &b);
        assert_eq!((p.wins, p.losses, p.episodes), (1, 1, 3));
    }
}
