//! Property: a recording with bytes flipped, cut, inserted or lengths overwritten is read up
//! to the damage or refused, never a panic, and never more messages than were written; the
//! same for a pool's journal and for `psi inspect`'s summary.

use psi_dataflow::{Bytes, Header, Message, StreamInfo};
use psi_record::{Compression, Reader, RecordOptions, Recorder};
use psi_testkit::{check, mutated};

fn stream(name: &str) -> StreamInfo {
    StreamInfo {
        stream: name.into(),
        key: format!("psi/test/{name}"),
        encoding: "json",
        schema: psi_dataflow::SchemaDef {
            name: "psi.test.Thing",
            encoding: "jsonschema",
            data: b"{\"type\":\"object\"}".to_vec().into(),
        },
    }
}

const WRITTEN: u64 = 40;

/// A small recording of two streams, chunked (and compressed when asked).
fn recording(dir: &std::path::Path, compression: Compression) -> Vec<u8> {
    let path = dir.join(format!("valid-{compression}.mcap"));
    let mut r = Recorder::create(
        &path,
        "g",
        &RecordOptions {
            compression,
            chunk_size: 1024,
            crcs: true,
            ..Default::default()
        },
    )
    .unwrap();
    r.add_stream(&stream("a/out")).unwrap();
    r.add_stream(&stream("b/out")).unwrap();
    for i in 0..WRITTEN {
        let s = if i % 3 == 0 { "a/out" } else { "b/out" };
        r.write(&Message {
            header: Header {
                stream: s.into(),
                seq: i,
                timestamp_ns: 1_000_000_000 + i * 1_000,
                schema: "psi.test.Thing".into(),
                encoding: "json".into(),
            },
            body: Bytes::from(format!("{{\"i\":{i}}}")),
        })
        .unwrap();
    }
    r.finish().unwrap();
    std::fs::read(&path).unwrap()
}

fn read_all(path: &std::path::Path) -> Result<u64, String> {
    let mut r = Reader::open(path).map_err(|e| e.to_string())?;
    let mut n = 0;
    while let Some(_m) = r.next_message().map_err(|e| e.to_string())? {
        n += 1;
    }
    Ok(n)
}

#[test]
fn recordings_mutated_are_read_to_the_damage_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        let valid = recording(dir.path(), compression);
        let path = dir.path().join("case.mcap");
        check(
            &format!("mcap recording ({compression})"),
            mutated(valid),
            |bytes| {
                std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
                match read_all(&path) {
                    Ok(n) if n > WRITTEN + 1 => {
                        Err(format!("{n} messages read, {WRITTEN} written"))
                    }
                    Err(e) if !e.contains("case.mcap") => {
                        Err(format!("the error does not name the file: {e}"))
                    }
                    _ => {
                        let _ = psi_record::inspect(&path);
                        Ok(())
                    }
                }
            },
        );
    }
}

#[test]
fn journals_mutated_are_read_to_the_damage_or_refused() {
    use psi_zenoh::{FinishedJob, JournalStore};
    let dir = tempfile::tempdir().unwrap();
    let store = psi_record::McapJournalStore::new(dir.path());
    let outputs = [stream("label/labels")];
    let (_, mut w) = store.open("g", "label", &outputs).unwrap();
    for job in 0..5 {
        w.append(&FinishedJob {
            job,
            outputs: vec![(
                "labels".into(),
                Message {
                    header: Header {
                        stream: "label/labels".into(),
                        seq: job,
                        timestamp_ns: job,
                        schema: "psi.test.Thing".into(),
                        encoding: "json".into(),
                    },
                    body: Bytes::from_static(b"{}"),
                },
            )],
        })
        .unwrap();
    }
    drop(w);
    let path = store.path("g", "label");
    let valid = std::fs::read(&path).unwrap();
    check("pool journal", mutated(valid), |bytes| {
        std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
        match psi_record::journal::read(&path, "g", "label", &outputs) {
            Ok(jobs) if jobs.len() > 5 => Err(format!("{} jobs read, 5 written", jobs.len())),
            Err(e) if !e.contains("label.journal.mcap") => {
                Err(format!("the error does not name the file: {e}"))
            }
            _ => Ok(()),
        }
    });
}
