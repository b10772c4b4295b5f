//! `psi-testkit`: property tests for every parser of `psi` (a dev-dependency only).
//!
//! The property each parser must hold, whatever bytes or text it is given: it returns an
//! error that names its input, or succeeds; it never panics (a panic fails the test with the
//! input that caused it, shrunk by proptest). Inputs are mostly *valid inputs mutated*
//! ([`mutated`], [`mutated_text`]): bytes flipped, cut short, inserted, and length-like
//! fields overwritten with huge values, which reach far deeper into a parser than random
//! bytes do.
//!
//! [`check`] runs `PSI_PROPERTY_CASES` cases (default 256; `.ci/run` sets more) and prints
//! `property NAME: N cases` so CI can sum them.
//!
//! Why `proptest`: the de facto property-testing crate on stable Rust, with shrinking and
//! composable strategies; `cargo fuzz` needs nightly and runs unbounded.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};

pub use proptest;

/// Cases per property: `PSI_PROPERTY_CASES`, or 256.
pub fn cases() -> u32 {
    std::env::var("PSI_PROPERTY_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(256)
}

/// Run `test` on [`cases`] inputs of `strategy`; panics with the (shrunk) failing input.
pub fn check<S: Strategy>(name: &str, strategy: S, test: impl Fn(S::Value) -> Result<(), String>)
where
    S::Value: std::fmt::Debug,
{
    let n = cases();
    let mut runner = TestRunner::new(Config {
        cases: n,
        failure_persistence: None,
        // Shrinking a parser's input is quick; a bound keeps a pathological case short.
        max_shrink_iters: 2048,
        ..Config::default()
    });
    if let Err(e) = runner.run(&strategy, |v| test(v).map_err(TestCaseError::fail)) {
        panic!("property `{name}` does not hold: {e}");
    }
    eprintln!("property {name}: {n} cases");
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
pub enum Edit {
    /// XOR the byte at (position mod length) with a non-zero mask.
    Flip(usize, u8),
    /// Cut the input at (position mod length + 1).
    Truncate(usize),
    /// Insert bytes at (position mod length + 1).
    Insert(usize, Vec<u8>),
    /// Overwrite 4 bytes at (position mod length) with a little-endian u32: lengths and
    /// counts become huge, zero or off by one.
    Length(usize, u32),
}

fn edit() -> impl Strategy<Value = Edit> {
    let length = prop_oneof![
        Just(0u32),
        Just(1),
        Just(u32::MAX),
        Just(u32::MAX / 2),
        Just(0x8000_0000),
        any::<u32>(),
    ];
    prop_oneof![
        4 => (any::<usize>(), 1..=255u8).prop_map(|(p, m)| Edit::Flip(p, m)),
        1 => any::<usize>().prop_map(Edit::Truncate),
        1 => (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(p, b)| Edit::Insert(p, b)),
        2 => (any::<usize>(), length).prop_map(|(p, v)| Edit::Length(p, v)),
    ]
}

/// Apply `edits` to `bytes`.
pub fn apply(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = bytes.len();
        if n == 0 {
            break;
        }
        match e {
            Edit::Flip(p, m) => bytes[p % n] ^= m,
            Edit::Truncate(p) => bytes.truncate(p % n),
            Edit::Insert(p, b) => {
                let at = (p % n) + 1;
                bytes.splice(at..at, b.iter().copied());
            }
            Edit::Length(p, v) => {
                let at = p % n;
                for (i, b) in v.to_le_bytes().iter().enumerate() {
                    if let Some(x) = bytes.get_mut(at + i) {
                        *x = *b;
                    }
                }
            }
        }
    }
    bytes
}

/// `valid` with 1 to 6 edits (and now and then none, so the valid input is tried too).
pub fn mutated(valid: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(edit(), 0..=6).prop_map(move |edits| apply(valid.clone(), &edits))
}

/// `valid` text with 1 to 6 edits, made UTF-8 again (invalid sequences replaced); also
/// numbers swapped for `nan`, `inf`, `-1`, `1e308` and `0`, where the numbers are.
pub fn mutated_text(valid: &str) -> impl Strategy<Value = String> + use<> {
    let numbers = valid.to_string();
    let spans: Vec<(usize, usize)> = number_spans(&numbers);
    let swap = (
        any::<usize>(),
        prop_oneof![
            Just("nan"),
            Just("inf"),
            Just("-1"),
            Just("1e308"),
            Just("0"),
            Just("-0.0"),
            Just("18446744073709551616"),
            Just("4294967295"),
        ],
    );
    (mutated(valid.as_bytes().to_vec()), prop::option::of(swap)).prop_map(move |(bytes, swap)| {
        let text = String::from_utf8_lossy(&bytes).into_owned();
        match swap {
            Some((i, with)) if !spans.is_empty() && text == numbers => {
                let (a, b) = spans[i % spans.len()];
                format!("{}{with}{}", &text[..a], &text[b..])
            }
            _ => text,
        }
    })
}

/// Where the numbers of `text` are (runs of digits, `.`, `-`, `e`).
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, c) in text.char_indices() {
        let numeric = c.is_ascii_digit() || (start.is_some() && matches!(c, '.' | 'e' | '-'));
        match (start, numeric) {
            (None, true) => start = Some(i),
            (Some(s), false) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, text.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_stay_in_bounds_and_numbers_are_found() {
        let b = apply(
            vec![1, 2, 3],
            &[
                Edit::Length(2, u32::MAX),
                Edit::Insert(9, vec![7]),
                Edit::Flip(100, 1),
                Edit::Truncate(1),
            ],
        );
        assert_eq!(b, vec![0]);
        assert_eq!(number_spans("a 12 b 3.5e-2"), vec![(2, 4), (7, 13)]);
    }
}
