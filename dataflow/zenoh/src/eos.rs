//! End of stream: a `delete` on the stream's key whose attachment says what was sent.
//!
//! Wire format of the attachment: `PSIE` | sent: u64 LE | last_seq: u64 LE (`u64::MAX` when
//! nothing was sent) | incarnation: u64 LE (the producer's, see [`crate::incarnation`]; an end
//! of another incarnation than the samples a consumer follows is a stranger's, ignored). A consumer ends its input only on a well-formed end, and only once it
//! has received `sent` messages on that key: a `delete` without it (any zenoh client's, or one
//! from an older psi) is ignored and counted, never ends a stream; an end that says more was
//! sent than arrived fails the run naming the stream, instead of ending it short.

/// The attachment's magic.
pub(crate) const MAGIC: &[u8; 4] = b"PSIE";

/// What a producer says at the end of a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct End {
    /// Messages published on the key.
    pub sent: u64,
    /// The last message's sequence number, if any was sent.
    pub last_seq: Option<u64>,
    /// The producer's incarnation (`None` in an end without one).
    pub incarnation: Option<u64>,
}

impl End {
    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut a = MAGIC.to_vec();
        a.extend_from_slice(&self.sent.to_le_bytes());
        a.extend_from_slice(&self.last_seq.unwrap_or(u64::MAX).to_le_bytes());
        if let Some(i) = self.incarnation {
            a.extend_from_slice(&i.to_le_bytes());
        }
        a
    }

    /// `None` for anything that is not a well-formed end.
    pub(crate) fn decode(att: &[u8]) -> Option<End> {
        if !(att.len() == 20 || att.len() == 28) || &att[..4] != MAGIC {
            return None;
        }
        let sent = u64::from_le_bytes(att[4..12].try_into().ok()?);
        let last = u64::from_le_bytes(att[12..20].try_into().ok()?);
        let incarnation = match att.get(20..28) {
            Some(i) => Some(u64::from_le_bytes(i.try_into().ok()?)),
            None => None,
        };
        Some(End {
            sent,
            last_seq: (last != u64::MAX).then_some(last),
            incarnation,
        })
    }
}

/// Counts what a publisher sent, for its [`End`].
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Sent {
    count: u64,
    last_seq: Option<u64>,
}

impl Sent {
    pub(crate) fn record(&mut self, seq: u64) {
        self.count += 1;
        self.last_seq = Some(seq);
    }

    pub(crate) fn end(&self, incarnation: u64) -> End {
        End {
            sent: self.count,
            last_seq: self.last_seq,
            incarnation: Some(incarnation),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_end_round_trips_and_nothing_else_is_one() {
        for end in [
            End {
                sent: 0,
                last_seq: None,
                incarnation: None,
            },
            End {
                sent: 17,
                last_seq: Some(16),
                incarnation: Some(5),
            },
        ] {
            assert_eq!(End::decode(&end.encode()), Some(end));
        }
        let good = End {
            sent: 3,
            last_seq: Some(2),
            incarnation: Some(1),
        }
        .encode();
        for bad in [
            &b""[..],
            b"PSIE",
            &good[..19],
            &good[..27],
            b"PSIBxxxxxxxxxxxxxxxx",
        ] {
            assert_eq!(End::decode(bad), None, "{bad:?}");
        }
    }
}
