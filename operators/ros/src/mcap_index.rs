//! Where an MCAP file's messages lie, from its summary and the message indexes after each
//! chunk: what lets a reader take the few header bytes of each image it needs, or only the
//! topics it wants, instead of the whole file.
//!
//! A rosbag2 recording is a sequence of chunks, each followed by one message index per channel
//! (log time and offset of every message in the chunk), and ends with a summary that lists the
//! chunks, the channels and (in the statistics) how many messages there are. For a file whose
//! chunks are uncompressed, a message's bytes then lie at a known file offset: the chunk's
//! records start ([`ChunkIndex::compressed_data_offset`]) plus the message's offset in them.
//!
//! The index is built only where it can be trusted: a complete summary (a file cut short has
//! none), every chunk uncompressed, the indexes counting every message the statistics count
//! (a message outside any chunk would be missed), and each indexed record checked in place (its
//! opcode, channel, log time and length within its chunk). Anything else — no index, a
//! compressed chunk, a disagreement — leaves the file to the front-to-back reader, which reads
//! every file and says where one is damaged; the index is a shortcut, never the only way in.
//! The summary is read with the crate's sans-io [`SummaryReader`], the records with its parser;
//! what is written here is the arithmetic of the MCAP specification's record layout.

use std::collections::HashMap;
use std::fs::File;
use std::io::Seek;
use std::os::unix::fs::FileExt;
use std::path::Path;

use mcap::records::{ChunkIndex, Record, op};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use crate::msg::types;
use crate::wire::Wire;

/// A message record's bytes before its data: opcode, record length, channel id, sequence, log
/// time, publish time.
const MESSAGE_HEAD: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// A channel as a reader names it.
#[derive(Clone, Debug)]
pub(crate) struct Channel {
    pub topic: String,
    /// The ROS 2 type name, normalized (`sensor_msgs/msg/Image`).
    pub type_name: String,
    pub wire: Option<Wire>,
}

/// One message: where its data lies in the file.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Located {
    pub channel: u16,
    pub log_time_ns: u64,
    pub data_offset: u64,
    pub data_len: u64,
}

/// Every message of one MCAP file, in file order, and the channels they are on.
#[derive(Debug)]
pub(crate) struct McapIndex {
    pub channels: HashMap<u16, Channel>,
    pub messages: Vec<Located>,
}

/// The channel of a channel record (its schema's name normalized; CDR or an encoding psi does
/// not read).
pub(crate) fn channel(topic: &str, schema: Option<&str>, encoding: &str) -> Channel {
    Channel {
        topic: topic.to_string(),
        type_name: schema.map(types::normalize).unwrap_or_default(),
        wire: (encoding == "cdr").then_some(Wire::Cdr),
    }
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// The index of `path`, or `None` where the file must be read front to back (see the module
/// docs). `record_limit` bounds every record read (the summary's and each message index).
pub(crate) fn build(path: &Path, record_limit: usize) -> Option<McapIndex> {
    let mut file = File::open(path).ok()?;
    let size = file.metadata().ok()?.len();
    let options = SummaryReaderOptions::default()
        .with_file_size(size)
        .with_record_length_limit(record_limit);
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = crate::bag::read_full(&mut file, reader.insert(need)).ok()?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).ok()?;
                reader.notify_seeked(at);
            }
        }
    }
    let summary = reader.finish()?;
    let expected = summary.stats.as_ref()?.message_count;
    let channels: HashMap<u16, Channel> = summary
        .channels
        .iter()
        .map(|(&id, c)| {
            let schema = c.schema.as_ref().map(|s| s.name.as_str());
            (id, channel(&c.topic, schema, &c.message_encoding))
        })
        .collect();
    // (record offset, channel, log time, end of its chunk's records)
    let mut found: Vec<(u64, u16, u64, u64)> = Vec::new();
    for chunk in &summary.chunk_indexes {
        message_indexes(&file, chunk, record_limit, &mut found)?;
        if found.len() as u64 > expected {
            return None;
        }
    }
    if found.len() as u64 != expected {
        return None;
    }
    found.sort_unstable_by_key(|m| m.0);
    let mut head = [0u8; MESSAGE_HEAD];
    let mut messages = Vec::with_capacity(found.len());
    for (at, channel, log_time, end) in found {
        file.read_exact_at(&mut head, at).ok()?;
        let len = u64_at(&head, 1)?;
        let on = u16::from_le_bytes([head[9], head[10]]);
        let data_len = len.checked_sub((MESSAGE_HEAD - 9) as u64)?;
        let data_offset = at + MESSAGE_HEAD as u64;
        if head[0] != op::MESSAGE
            || on != channel
            || u64_at(&head, 15)? != log_time
            || data_offset.checked_add(data_len)? > end.min(size)
            || data_len > record_limit as u64
            || !channels.contains_key(&channel)
        {
            return None;
        }
        messages.push(Located {
            channel,
            log_time_ns: log_time,
            data_offset,
            data_len,
        });
    }
    Some(McapIndex { channels, messages })
}

/// The messages one uncompressed chunk's indexes list, as (record offset, channel, log time,
/// end of the chunk's records); `None` for a compressed chunk or an index that does not parse.
fn message_indexes(
    file: &File,
    chunk: &ChunkIndex,
    record_limit: usize,
    found: &mut Vec<(u64, u16, u64, u64)>,
) -> Option<()> {
    if !chunk.compression.is_empty() {
        return None;
    }
    let Some(&first) = chunk.message_index_offsets.values().min() else {
        // A chunk without messages.
        return Some(());
    };
    let records_start = chunk.compressed_data_offset().ok()?;
    let records_end = records_start.checked_add(chunk.uncompressed_size)?;
    let len = usize::try_from(chunk.message_index_length).ok()?;
    if len > record_limit {
        return None;
    }
    let mut buf = vec![0u8; len];
    file.read_exact_at(&mut buf, first).ok()?;
    let mut rest = &buf[..];
    while let Some((&opcode, tail)) = rest.split_first() {
        let body_len = usize::try_from(u64_at(tail, 0)?).ok()?;
        let body = tail.get(8..8usize.checked_add(body_len)?)?;
        rest = &tail[8 + body_len..];
        let Ok(Record::MessageIndex(index)) = mcap::parse_record(opcode, body) else {
            return None;
        };
        for e in index.records {
            let at = records_start.checked_add(e.offset)?;
            found.push((at, index.channel_id, e.log_time, records_end));
        }
    }
    Some(())
}
