//! Recording round trips, cut-short files and garbage, through the crate's public API.

use std::path::Path;

use psi_dataflow::{Bytes, Header, Message, StreamInfo};
use psi_record::{Compression, Ending, Reader, RecordOptions, Recorder};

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

fn messages(n: u64, body_len: usize) -> Vec<Message> {
    (0..n)
        .map(|i| {
            let s = if i % 3 == 0 { "a/out" } else { "b/out" };
            let mut body = format!("{{\"i\":{i}}}").into_bytes();
            body.resize(body_len.max(body.len()), b' ');
            Message {
                header: Header {
                    stream: s.into(),
                    seq: i,
                    timestamp_ns: 1_000_000_000 + i * 1_000,
                    schema: "psi.test.Thing".into(),
                    encoding: "json".into(),
                },
                body: Bytes::from(body),
            }
        })
        .collect()
}

fn record(path: &Path, msgs: &[Message], options: &RecordOptions) {
    let mut r = Recorder::create(path, "test", options).unwrap();
    r.add_stream(&stream("a/out")).unwrap();
    r.add_stream(&stream("b/out")).unwrap();
    for m in msgs {
        r.write(m).unwrap();
    }
    r.finish().unwrap();
}

fn read_all(path: &Path) -> (Vec<(String, u32, u64, Bytes)>, Reader) {
    let mut reader = Reader::open(path).unwrap();
    let mut out = Vec::new();
    while let Some(m) = reader.next_message().unwrap() {
        out.push((
            m.channel.stream.clone().unwrap(),
            m.sequence,
            m.log_time,
            m.data,
        ));
    }
    (out, reader)
}

#[test]
fn round_trip_keeps_streams_sequence_times_bodies_and_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let msgs = messages(500, 10);
    for compression in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let path = dir.path().join(format!("{compression}.mcap"));
        record(
            &path,
            &msgs,
            &RecordOptions {
                compression,
                chunk_size: 4096,
                crcs: compression == Compression::Zstd,
                ..Default::default()
            },
        );
        let (got, reader) = read_all(&path);
        assert_eq!(reader.ending(), Some(&Ending::Complete));
        assert!(reader.chunks() > 1, "small chunks: several of them");
        assert_eq!(got.len(), msgs.len());
        for (g, m) in got.iter().zip(&msgs) {
            assert_eq!(g.0, &*m.header.stream);
            assert_eq!(g.1 as u64, m.header.seq);
            assert_eq!(g.2, m.header.timestamp_ns);
            assert_eq!(g.3, m.body);
        }
        let channels: Vec<_> = reader.channels().collect();
        assert_eq!(channels.len(), 2);
        assert_eq!(channels[0].topic, "psi/test/a/out");
        assert_eq!(channels[0].schema.as_ref().unwrap().name, "psi.test.Thing");
        assert_eq!(channels[0].schema.as_ref().unwrap().encoding, "jsonschema");
        assert_eq!(channels[0].message_encoding, "json");
    }
}

#[test]
fn a_file_cut_anywhere_yields_every_message_of_every_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    // Messages larger than the chunk size: one message per chunk.
    let msgs = messages(40, 1500);
    record(
        &path,
        &msgs,
        &RecordOptions {
            chunk_size: 1024,
            ..Default::default()
        },
    );
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk_ends: Vec<u64> = summary
        .chunk_indexes
        .iter()
        .map(|c| c.chunk_start_offset + c.chunk_length)
        .collect();
    assert_eq!(chunk_ends.len(), msgs.len());
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(997).collect();
    cuts.extend(
        chunk_ends
            .iter()
            .flat_map(|&e| [e as usize - 1, e as usize, e as usize + 1]),
    );
    for cut in cuts.into_iter().filter(|&c| c >= 8 && c < bytes.len()) {
        let part = dir.path().join("cut.mcap");
        std::fs::write(&part, &bytes[..cut]).unwrap();
        let (got, reader) = read_all(&part);
        let complete = chunk_ends.iter().filter(|&&e| e as usize <= cut).count();
        assert_eq!(got.len(), complete, "cut at {cut} of {}", bytes.len());
        for (g, m) in got.iter().zip(&msgs) {
            assert_eq!(
                g.3, m.body,
                "recovered messages are the original ones, in order"
            );
        }
        assert!(
            matches!(reader.ending(), Some(Ending::CutShort { .. })),
            "cut at {cut}: {:?}",
            reader.ending()
        );
    }
}

#[test]
fn garbage_is_an_error_or_a_cut_short_file_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.mcap");
    for junk in [
        &b""[..],
        b"hello world, not mcap",
        &[0u8; 100],
        &[0xffu8; 5000],
    ] {
        std::fs::write(&p, junk).unwrap();
        let e = Reader::open(&p).err().expect("not MCAP");
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
    }
    // Valid magic, then noise: either refused or read as cut short, with nothing invented.
    let mut state = 12345u64;
    for len in [0usize, 1, 9, 100, 4096] {
        let mut junk = mcap::MAGIC.to_vec();
        junk.extend((0..len).map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u8
        }));
        std::fs::write(&p, &junk).unwrap();
        if let Ok(mut r) = Reader::open(&p) {
            match r.next_message() {
                Ok(None) => assert!(matches!(r.ending(), Some(Ending::CutShort { .. }))),
                Ok(Some(m)) => panic!("a message out of noise: {m:?}"),
                Err(e) => assert!(e.to_string().contains("not an MCAP file"), "{e}"),
            }
        }
    }
    // A missing file names itself.
    let e = Reader::open(&dir.path().join("missing.mcap"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("missing.mcap"), "{e}");
}

#[test]
fn rgbd_frames_record_as_foxglove_raw_images() {
    let dir = tempfile::tempdir().unwrap();
    let (msgs, streams) = psi_msgs::sensor::synthetic_rgbd(2, 64, 48);
    let path = dir.path().join("rgbd.mcap");
    let mut r = Recorder::create(&path, "test", &RecordOptions::default()).unwrap();
    for s in &streams {
        r.add_stream(s).unwrap();
    }
    for m in &msgs {
        r.write(m).unwrap();
    }
    r.finish().unwrap();
    let mut reader = Reader::open(&path).unwrap();
    let mut n = 0;
    while let Some(m) = reader.next_message().unwrap() {
        let schema = m.channel.schema.clone().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            ("foxglove.RawImage", "protobuf")
        );
        let img = <psi_msgs::sensor::RawImage as psi_dataflow::Payload>::decode(&m.data).unwrap();
        assert_eq!((img.0.width, img.0.height), (64, 48));
        n += 1;
    }
    assert_eq!(n, 4);
}

#[test]
fn unknown_streams_and_bad_options_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mcap");
    let mut r = Recorder::create(&path, "test", &RecordOptions::default()).unwrap();
    let e = r.write(&messages(1, 1)[0]).unwrap_err();
    assert!(e.to_string().contains("a/out"), "{e}");
    let e = Recorder::create(
        &path,
        "test",
        &RecordOptions {
            chunk_size: 1,
            ..Default::default()
        },
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("chunk_size"), "{e}");
}
