//! `psi inspect`: what a recording holds.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::RecordError;
use crate::read::{Ending, Reader};

/// One channel's figures.
#[derive(Clone, Debug, Serialize)]
pub struct ChannelSummary {
    pub id: u16,
    pub topic: String,
    pub stream: Option<String>,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
    pub bytes: u64,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    /// Messages per second over the channel's own time span.
    pub rate_hz: Option<f64>,
}

/// A whole recording's figures.
#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    pub path: String,
    pub file_bytes: u64,
    pub messages: u64,
    pub chunks: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_s: f64,
    /// True when the writer did not finish (killed) or the file is damaged.
    pub cut_short: bool,
    /// Why, when cut short.
    pub cut_reason: Option<String>,
    pub channels: Vec<ChannelSummary>,
}

/// Read the whole file (it has to be read anyway to recover a cut-short one, and the summary
/// section has no per-channel byte counts).
pub fn inspect(path: &Path) -> Result<Inspection, RecordError> {
    let mut reader = Reader::open(path)?;
    let mut per: BTreeMap<u16, (u64, u64, Option<u64>, Option<u64>)> = BTreeMap::new();
    while let Some(m) = reader.next_message()? {
        let e = per.entry(m.channel.id).or_default();
        e.0 += 1;
        e.1 += m.data.len() as u64;
        e.2 = Some(e.2.map_or(m.log_time, |t| t.min(m.log_time)));
        e.3 = Some(e.3.map_or(m.log_time, |t| t.max(m.log_time)));
    }
    let channels: Vec<ChannelSummary> = reader
        .channels()
        .map(|c| {
            let (messages, bytes, first_ns, last_ns) = per.get(&c.id).copied().unwrap_or_default();
            let span = match (first_ns, last_ns) {
                (Some(a), Some(b)) if b > a => Some((b - a) as f64 / 1e9),
                _ => None,
            };
            ChannelSummary {
                id: c.id,
                topic: c.topic.clone(),
                stream: c.stream.clone(),
                schema: c.schema_name().to_string(),
                schema_encoding: c
                    .schema
                    .as_ref()
                    .map(|s| s.encoding.clone())
                    .unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                messages,
                bytes,
                first_ns,
                last_ns,
                rate_hz: span.map(|s| (messages.saturating_sub(1)) as f64 / s),
            }
        })
        .collect();
    let start_ns = channels.iter().filter_map(|c| c.first_ns).min();
    let end_ns = channels.iter().filter_map(|c| c.last_ns).max();
    let (cut_short, cut_reason) = match reader.ending() {
        Some(Ending::CutShort { reason }) => (true, Some(reason.clone())),
        _ => (false, None),
    };
    Ok(Inspection {
        path: path.display().to_string(),
        file_bytes: reader.file_bytes(),
        messages: channels.iter().map(|c| c.messages).sum(),
        chunks: reader.chunks(),
        start_ns,
        end_ns,
        duration_s: match (start_ns, end_ns) {
            (Some(a), Some(b)) => (b - a) as f64 / 1e9,
            _ => 0.0,
        },
        cut_short,
        cut_reason,
        channels,
    })
}

impl Inspection {
    /// The table `psi inspect` prints.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{}: {} in {} messages, {} chunks, {:.3} s",
            self.path,
            human_bytes(self.file_bytes),
            self.messages,
            self.chunks,
            self.duration_s
        );
        if let Some(why) = &self.cut_reason {
            let _ = writeln!(
                s,
                "cut short: {why}; recovered {} messages in {} complete chunks",
                self.messages, self.chunks
            );
        }
        let _ = writeln!(
            s,
            "{:<40} {:<28} {:>9} {:>10} {:>9}",
            "topic", "schema", "messages", "bytes", "rate Hz"
        );
        for c in &self.channels {
            let rate = c
                .rate_hz
                .map(|r| format!("{r:.1}"))
                .unwrap_or_else(|| "-".into());
            let schema = if c.schema.is_empty() {
                format!("({})", c.message_encoding)
            } else {
                format!("{} ({})", c.schema, c.message_encoding)
            };
            let _ = writeln!(
                s,
                "{:<40} {:<28} {:>9} {:>10} {:>9}",
                c.topic,
                schema,
                c.messages,
                human_bytes(c.bytes),
                rate
            );
        }
        s
    }
}

pub(crate) fn human_bytes(b: u64) -> String {
    match b {
        b if b >= 1 << 30 => format!("{:.2} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.2} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}
