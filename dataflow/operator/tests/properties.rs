//! Property: the PSI1 wire format's readers return an error or a message for any bytes, never
//! panic, and what `to_wire` writes reads back as it was.

use psi_operator::message::HeaderDecoder;
use psi_operator::{Bytes, Header, Message};
use psi_testkit::proptest::prelude::*;
use psi_testkit::{check, mutated};

fn valid() -> Vec<u8> {
    Message {
        header: Header {
            stream: "capture/episode".into(),
            seq: 7,
            timestamp_ns: 1_700_000_000_000_000_000,
            schema: "psi.msgs.EpisodeInfo".into(),
            encoding: "json".into(),
        },
        body: Bytes::from_static(b"{\"episode\":0}"),
    }
    .to_wire_with_extension(&[1, 9, 1, 2, 3, 4, 5, 6, 7, 8, 1])
    .unwrap()
}

#[test]
fn psi1_frames_mutated_never_panic_the_readers() {
    check("psi1 frame", mutated(valid()), |frame| {
        let from_wire = Message::from_wire(Bytes::from(frame.clone()));
        let mut d = HeaderDecoder::default();
        // Twice: the decoder's fast path (a header like the previous one) too.
        let first = d.decode_with_extension(&valid()).map(|(h, _)| h);
        let decoded = d.decode_with_extension(&frame).map(|(h, _)| h);
        if first.is_err() {
            return Err("the valid frame does not decode".into());
        }
        match (from_wire, decoded) {
            (Ok(m), Ok(h)) if m.header != h => {
                Err(format!("the two readers disagree: {:?} vs {h:?}", m.header))
            }
            _ => Ok(()),
        }
    });
}

#[test]
fn any_header_is_written_or_refused_and_reads_back() {
    let text = "\\PC{0,40}";
    check(
        "psi1 header write",
        (
            text,
            any::<u64>(),
            any::<u64>(),
            text,
            "[a-z0-9-]{0,300}",
            prop::collection::vec(any::<u8>(), 0..64),
        ),
        |(stream, seq, t, schema, encoding, body)| {
            let m = Message {
                header: Header {
                    stream: stream.as_str().into(),
                    seq,
                    timestamp_ns: t,
                    schema: schema.as_str().into(),
                    encoding: encoding.as_str().into(),
                },
                body: Bytes::from(body),
            };
            match m.to_wire() {
                Ok(w) => match Message::from_wire(Bytes::from(w)) {
                    Ok(back) if back == m => Ok(()),
                    other => Err(format!("read back as {other:?}")),
                },
                Err(_) if encoding.len() > 255 => Ok(()),
                Err(e) => Err(format!("refused: {e}")),
            }
        },
    );
}
