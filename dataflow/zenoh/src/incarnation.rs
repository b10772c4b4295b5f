//! Who sent a sample: each producer process has an *incarnation*, a random id drawn when it
//! starts, carried in the psi header's extension of every sample, in end-of-stream markers and
//! in the tags of a work pool's jobs.
//!
//! A consumer follows one incarnation per stream. A sample of another incarnation is either
//! the stream's producer **restarted** (its sequence starts again at 0: the consumer drops the
//! messages it already has, by sequence number, and takes the rest), or a **stranger's** (a
//! process of another run on the same key, a stale sample of the dead incarnation): ignored and
//! counted. A restart is accepted only from a *replayable* stream, one whose producer sends the
//! same messages in the same order every time it runs (every psi producer, by the rule that the
//! same graph, inputs and seed give the same results; not an unordered work pool's outputs,
//! which come in completion order, unless its coordinator resumes from a journal).
//!
//! # Wire format of the extension
//!
//! A sequence of fields `tag: u8 | len: u8 | value`; unknown tags are skipped. Tag 1, the
//! producer: `incarnation: u64 LE | flags: u8` (bit 0: replayable).

use std::hash::{BuildHasher, Hasher};

/// The liveliness token by which a process announces that it produces `node`'s streams as
/// incarnation `incarnation`: `<base>/_psi/incarnation/<node>/<incarnation, 16 hex digits>`.
/// A consumer takes samples and ends only from announced incarnations, so a peer that merely
/// puts on a stream key (a forged end of stream, say) is a stranger.
pub(crate) fn token_key(base: &str, node: &str, incarnation: u64) -> String {
    format!("{base}/_psi/incarnation/{node}/{incarnation:016x}")
}

/// The incarnation a token key announces.
pub(crate) fn of_token_key(key: &str) -> Option<u64> {
    let hex = key.rsplit('/').next()?;
    (hex.len() == 16).then(|| u64::from_str_radix(hex, 16).ok())?
}

const TAG_PRODUCER: u8 = 1;
const REPLAYABLE: u8 = 1;

/// The producer of a stream, as its samples say.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Producer {
    pub incarnation: u64,
    pub replayable: bool,
}

impl Producer {
    pub(crate) fn encode(&self) -> [u8; 11] {
        let mut out = [0u8; 11];
        out[0] = TAG_PRODUCER;
        out[1] = 9;
        out[2..10].copy_from_slice(&self.incarnation.to_le_bytes());
        out[10] = if self.replayable { REPLAYABLE } else { 0 };
        out
    }

    /// The producer field of a header extension, if it has a well-formed one.
    pub(crate) fn decode(mut ext: &[u8]) -> Option<Producer> {
        while let [tag, len, rest @ ..] = ext {
            let len = *len as usize;
            let value = rest.get(..len)?;
            if *tag == TAG_PRODUCER && len == 9 {
                return Some(Producer {
                    incarnation: u64::from_le_bytes(value[..8].try_into().ok()?),
                    replayable: value[8] & REPLAYABLE != 0,
                });
            }
            ext = &rest[len..];
        }
        None
    }
}

/// A fresh incarnation id: random (the standard library's per-process random hasher keys,
/// mixed with the time and the process id), never 0.
pub(crate) fn new_incarnation() -> u64 {
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0),
    );
    h.write_u32(std::process::id());
    h.finish().max(1)
}

/// What a consumer does with a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Admit {
    /// New: deliver it.
    Deliver,
    /// Already delivered (sent again by a restarted producer): drop it.
    Again,
    /// From another incarnation that is no restart of this stream's producer: drop it.
    Stranger,
    /// The producer restarted, but its stream cannot be resumed: the run must fail.
    NotResumable,
}

/// A consumer's view of one stream's producer.
#[derive(Debug, Default)]
pub(crate) struct Follow {
    following: Option<Producer>,
    /// The next sequence number to deliver.
    next_seq: u64,
    /// Messages delivered that carried no producer field (a foreign client's).
    unmarked: u64,
    pub again: u64,
    pub strangers: u64,
    pub restarts: u64,
}

impl Follow {
    /// What to do with message `seq` from `from`; `announced` says whether an incarnation
    /// was announced by a process of the producer (see [`token_key`]).
    pub(crate) fn admit(
        &mut self,
        seq: u64,
        from: Option<Producer>,
        announced: impl Fn(u64) -> bool,
    ) -> Admit {
        let Some(from) = from else {
            self.unmarked += 1;
            return Admit::Deliver;
        };
        // `announced` is asked only when the producer is new to this stream (the steady path,
        // the followed incarnation again, takes no lock).
        match self.following {
            Some(f) if f.incarnation == from.incarnation => {}
            _ if !announced(from.incarnation) => {
                self.strangers += 1;
                return Admit::Stranger;
            }
            None => self.following = Some(from),
            Some(f) if seq == 0 => {
                // The producer started again from the beginning.
                if !(f.replayable && from.replayable) {
                    return Admit::NotResumable;
                }
                self.following = Some(from);
                self.restarts += 1;
            }
            Some(_) => {
                self.strangers += 1;
                return Admit::Stranger;
            }
        }
        if seq < self.next_seq {
            self.again += 1;
            return Admit::Again;
        }
        self.next_seq = seq + 1;
        Admit::Deliver
    }

    /// Whether an end-of-stream from `incarnation` is this stream's: from the incarnation it
    /// follows, or (before any sample) from an announced one. An end that names no producer
    /// (a foreign client playing the node) counts only while no psi process has announced
    /// itself as the producer (`any_announced`) and no psi sample has come.
    pub(crate) fn owns_end(
        &self,
        incarnation: Option<u64>,
        announced: impl Fn(u64) -> bool,
        any_announced: bool,
    ) -> bool {
        match (self.following, incarnation) {
            (Some(f), Some(i)) => f.incarnation == i,
            (None, Some(i)) => announced(i),
            (None, None) => !any_announced,
            (Some(_), None) => false,
        }
    }

    /// Messages delivered: what an end-of-stream's count is checked against.
    pub(crate) fn delivered(&self) -> u64 {
        self.next_seq + self.unmarked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: Producer = Producer {
        incarnation: 7,
        replayable: true,
    };
    const B: Producer = Producer {
        incarnation: 9,
        replayable: true,
    };

    #[test]
    fn the_producer_field_round_trips_and_garbage_is_none() {
        for p in [
            A,
            Producer {
                incarnation: 3,
                replayable: false,
            },
        ] {
            assert_eq!(Producer::decode(&p.encode()), Some(p));
        }
        // Behind an unknown field.
        let mut ext = vec![42, 2, 0, 0];
        ext.extend_from_slice(&A.encode());
        assert_eq!(Producer::decode(&ext), Some(A));
        for bad in [&[][..], &[1], &[1, 9, 0], &[1, 200, 1, 2], &[2, 0]] {
            assert_eq!(Producer::decode(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn a_restarted_producer_is_followed_from_where_the_consumer_was() {
        let mut f = Follow::default();
        for seq in 0..5 {
            assert_eq!(f.admit(seq, Some(A), |_| true), Admit::Deliver);
        }
        // B is A restarted: its first five are dropped, the rest delivered.
        for seq in 0..5 {
            assert_eq!(f.admit(seq, Some(B), |_| true), Admit::Again);
        }
        assert_eq!(f.admit(5, Some(B), |_| true), Admit::Deliver);
        // A late sample of the dead incarnation is a stranger's now.
        assert_eq!(f.admit(6, Some(A), |_| true), Admit::Stranger);
        assert!(!f.owns_end(Some(A.incarnation), |_| true, true));
        assert!(f.owns_end(Some(B.incarnation), |_| true, true));
        assert_eq!(
            (f.delivered(), f.restarts, f.again, f.strangers),
            (6, 1, 5, 1)
        );
    }

    #[test]
    fn a_stranger_mid_stream_is_ignored_and_an_unordered_pool_cannot_resume() {
        let mut f = Follow::default();
        assert_eq!(f.admit(0, Some(A), |_| true), Admit::Deliver);
        assert_eq!(f.admit(3, Some(B), |_| true), Admit::Stranger);
        assert_eq!(f.admit(1, Some(A), |_| true), Admit::Deliver);
        let unordered = Producer {
            incarnation: 11,
            replayable: false,
        };
        assert_eq!(f.admit(0, Some(unordered), |_| true), Admit::NotResumable);
        let mut g = Follow::default();
        assert_eq!(g.admit(0, Some(unordered), |_| true), Admit::Deliver);
        assert_eq!(g.admit(0, Some(A), |_| true), Admit::NotResumable);
    }

    #[test]
    fn only_announced_incarnations_are_taken_and_can_end_a_stream() {
        let known = |i: u64| i == A.incarnation;
        let mut f = Follow::default();
        // A forged end before any sample: from no announced producer, or naming none.
        assert!(!f.owns_end(Some(B.incarnation), known, true));
        assert!(!f.owns_end(None, known, true));
        assert!(f.owns_end(Some(A.incarnation), known, true));
        // A foreign client playing the node (nothing announced) may end it without a name.
        assert!(f.owns_end(None, known, false));
        assert_eq!(f.admit(0, Some(B), known), Admit::Stranger);
        assert_eq!(f.admit(0, Some(A), known), Admit::Deliver);
        assert!(!f.owns_end(None, known, true));
        assert_eq!(of_token_key(&token_key("ns/g", "n", 0xabc)), Some(0xabc));
        assert_eq!(of_token_key("ns/g/_psi/incarnation/n/xyz"), None);
    }

    #[test]
    fn incarnations_differ() {
        assert_ne!(new_incarnation(), new_incarnation());
    }
}
