//! Replay: recorded streams in place of the nodes that produced them.
//!
//! [`ReplayPlan::apply`] takes a graph and a recording and decides, stream by stream:
//! a node is **replaced** when the recording (after `--topics`) has a channel for one of its
//! outputs; every output of it that some node reads must then be in the recording, with the
//! same schema. A replaced node becomes a source that emits its recorded messages, bodies byte
//! for byte. Nodes whose outputs only fed replaced nodes are **dropped** (they would compute
//! what the recording already holds). Everything else runs as usual on the recorded streams.
//!
//! Without a graph, [`ReplayPlan::to_zenoh`] publishes the recorded streams on zenoh under
//! their recorded keys, as their producers did: any psi process (or zenoh client) of that
//! graph consumes them.
//!
//! Pacing: all replay sources share one clock, so streams keep their recorded interleaving in
//! time at `--rate 1` (or 2×, 0.5×, …); `--rate max` sends as fast as downstream takes them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use psi_dataflow::{BoxError, Context, Graph, Instance, Replacement, Shape, Source};

use crate::RecordError;
use crate::read::Reader;
use crate::topics::TopicFilter;

/// How fast to replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    /// As fast as downstream consumes.
    Max,
    /// A multiple of the recorded rate (1 = as recorded).
    Times(f64),
}

impl std::str::FromStr for Rate {
    type Err = crate::RecordError;
    fn from_str(s: &str) -> Result<Rate, crate::RecordError> {
        if s == "max" {
            return Ok(Rate::Max);
        }
        match s.parse::<f64>() {
            Ok(r) if r > 0.0 && r.is_finite() => Ok(Rate::Times(r)),
            _ => Err(crate::RecordError::BadRate(s.to_string())),
        }
    }
}

/// What to replay, and how.
#[derive(Clone, Debug)]
pub struct ReplayPlan {
    pub path: PathBuf,
    pub topics: TopicFilter,
    pub rate: Rate,
    /// Seconds from the recording's first message; messages before are skipped.
    pub start_s: Option<f64>,
    /// Seconds from the recording's first message; messages after are skipped.
    pub end_s: Option<f64>,
    /// Start over at the end (until stopped).
    pub looped: bool,
}

/// What [`ReplayPlan::apply`] decided.
pub struct Applied {
    /// The graph to run: replaced nodes are sources now, dropped nodes are gone.
    pub graph: Graph,
    /// The stand-ins for the replaced nodes (for `RunOptions::replace`).
    pub replace: BTreeMap<String, Replacement>,
    pub replaced: Vec<String>,
    pub dropped: Vec<String>,
}

/// A recorded channel selected for replay.
#[derive(Clone, Debug)]
struct Selected {
    channel: u16,
    output: String,
}

impl ReplayPlan {
    /// One pass over the recording: its channels (in the returned reader) and the time of
    /// its first message, the origin of `--start`/`--end` and of pacing.
    fn scan(&self) -> Result<(Reader, u64), RecordError> {
        let mut reader = Reader::open(&self.path)?;
        let mut first: Option<u64> = None;
        while let Some(m) = reader.next_message()? {
            first = Some(first.map_or(m.log_time, |t| t.min(m.log_time)));
        }
        if let Some(crate::read::Ending::CutShort { reason }) = reader.ending() {
            tracing::warn!(
                "{}: cut short ({reason}); replaying the {} complete chunks",
                self.path.display(),
                reader.chunks()
            );
        }
        Ok((reader, first.unwrap_or(0)))
    }

    /// Put the recording's streams in place of their producers in `graph`.
    pub fn apply(&self, mut graph: Graph) -> Result<Applied, RecordError> {
        let (reader, origin) = self.scan()?;
        let mut by_node: BTreeMap<String, Vec<Selected>> = BTreeMap::new();
        for c in reader.channels() {
            let Some(stream) = c.stream.clone().or_else(|| stream_of_topic(&c.topic)) else {
                continue;
            };
            if !self.topics.matches(&c.topic, Some(&stream)) {
                continue;
            }
            let Some((node, output)) = stream.split_once('/') else {
                continue;
            };
            let Some(def) = graph.node(node) else {
                continue;
            };
            let Some(out) = def.output(output) else {
                return Err(RecordError::Replay(format!(
                    "the recording has `{stream}`, but node `{node}` of graph `{}` has no output `{output}`",
                    graph.name
                )));
            };
            if out.schema != c.schema_name() {
                return Err(RecordError::Replay(format!(
                    "recorded `{stream}` carries `{}`, but the graph's `{node}/{output}` carries `{}`",
                    c.schema_name(),
                    out.schema
                )));
            }
            by_node.entry(node.to_string()).or_default().push(Selected {
                channel: c.id,
                output: output.to_string(),
            });
        }
        if by_node.is_empty() {
            return Err(RecordError::Replay(format!(
                "no recorded stream{} belongs to a node of graph `{}`",
                if self.topics.is_all() {
                    String::new()
                } else {
                    format!(" matching {}", self.topics.patterns().join(", "))
                },
                graph.name
            )));
        }
        // Every output of a replaced node that someone reads must be recorded.
        for (node, sel) in &by_node {
            let def = graph.node(node).expect("selected above");
            for o in &def.outputs {
                let read_by: Vec<String> = graph
                    .consumers(node, o.name)
                    .map(|(n, i)| format!("{}.{}", n.id, i.name))
                    .collect();
                if !read_by.is_empty() && !sel.iter().any(|s| s.output == o.name) {
                    return Err(RecordError::Replay(format!(
                        "node `{node}` is replayed, but the recording has no `{node}/{}` (read by {}); record it or leave `{node}` out of --topics",
                        o.name,
                        read_by.join(", ")
                    )));
                }
            }
        }
        // Drop nodes that now feed nothing that runs.
        let replaced: BTreeSet<String> = by_node.keys().cloned().collect();
        let mut dropped: BTreeSet<String> = BTreeSet::new();
        loop {
            let mut changed = false;
            for n in &graph.nodes {
                if replaced.contains(&n.id) || dropped.contains(&n.id) || n.outputs.is_empty() {
                    continue;
                }
                let feeds_running = graph.nodes.iter().any(|m| {
                    !dropped.contains(&m.id)
                        && !replaced.contains(&m.id)
                        && m.inputs
                            .iter()
                            .any(|i| i.from.iter().any(|r| r.node == n.id))
                });
                // A node that feeds replaced nodes only is no longer needed.
                let feeds_any = graph.nodes.iter().any(|m| {
                    m.inputs
                        .iter()
                        .any(|i| i.from.iter().any(|r| r.node == n.id))
                });
                if feeds_any && !feeds_running {
                    dropped.insert(n.id.clone());
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        graph.nodes.retain(|n| !dropped.contains(&n.id));
        let clock: Arc<OnceLock<Instant>> = Arc::new(OnceLock::new());
        let mut replace = BTreeMap::new();
        for n in graph.nodes.iter_mut().filter(|n| replaced.contains(&n.id)) {
            n.inputs.clear();
            n.shape = Shape::Source;
            n.workers = 1;
            n.pool = false;
            n.operator = "replay.mcap";
            let source = ReplaySource {
                path: self.path.clone(),
                channels: by_node[&n.id]
                    .iter()
                    .map(|s| (s.channel, s.output.clone()))
                    .collect(),
                rate: self.rate,
                origin,
                start_ns: self
                    .start_s
                    .map(|s| origin.saturating_add((s * 1e9) as u64)),
                end_ns: self.end_s.map(|s| origin.saturating_add((s * 1e9) as u64)),
                looped: self.looped,
                clock: clock.clone(),
            };
            let make = move |_: &psi_dataflow::BuildInfo| -> Result<Instance, BoxError> {
                Ok(Instance::Source(Box::new(source.clone())))
            };
            replace.insert(n.id.clone(), Replacement(Arc::new(make)));
        }
        Ok(Applied {
            graph,
            replace,
            replaced: replaced.into_iter().collect(),
            dropped: dropped.into_iter().collect(),
        })
    }
}

/// What a replay onto zenoh sent.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Published {
    /// Key → messages sent on it.
    pub streams: BTreeMap<String, u64>,
}

impl ReplayPlan {
    /// Publish the selected streams on zenoh under their recorded keys (no graph): each
    /// waits for a subscriber first (at most `wait`), and ends with end-of-stream.
    pub fn to_zenoh(
        &self,
        settings: &psi_dataflow::graph::ZenohSettings,
        overrides: &psi_zenoh::ZenohOverrides,
        wait: Duration,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Result<Published, RecordError> {
        use psi_zenoh::streams::{StreamPublisher, split_key};
        use std::sync::atomic::Ordering;
        let (reader, origin) = self.scan()?;
        let transport =
            |e: psi_dataflow::transport::TransportError| RecordError::Replay(e.to_string());
        let mut publisher = StreamPublisher::open(settings, overrides).map_err(transport)?;
        let mut index: BTreeMap<u16, (usize, std::sync::Arc<str>, u64)> = BTreeMap::new();
        for c in reader.channels() {
            let stream = c.stream.clone().or_else(|| stream_of_topic(&c.topic));
            if !self.topics.matches(&c.topic, stream.as_deref()) {
                continue;
            }
            let Some((_, node, output)) = split_key(&c.topic) else {
                return Err(RecordError::Replay(format!(
                    "recorded topic `{}` is not a psi stream key (<namespace>/<graph>/<node>/<output>)",
                    c.topic
                )));
            };
            let i = publisher.declare(&c.topic).map_err(transport)?;
            index.insert(c.id, (i, format!("{node}/{output}").into(), 0));
        }
        if index.is_empty() {
            return Err(RecordError::Replay(if self.topics.is_all() {
                "the recording has no streams".to_string()
            } else {
                format!(
                    "no recorded stream matches {}",
                    self.topics.patterns().join(", ")
                )
            }));
        }
        if let Err(missing) = publisher.wait_for_subscribers(wait) {
            return Err(RecordError::Replay(format!(
                "nobody subscribed within {:.0} s to: {}",
                wait.as_secs_f64(),
                missing.join(", ")
            )));
        }
        let clock = OnceLock::new();
        let stopping = || stop.load(Ordering::Relaxed);
        let window_start = self
            .start_s
            .map(|s| origin.saturating_add((s * 1e9) as u64))
            .unwrap_or(origin);
        let end_ns = self.end_s.map(|s| origin.saturating_add((s * 1e9) as u64));
        let mut offset = Duration::ZERO;
        loop {
            let mut reader = Reader::open(&self.path)?;
            let mut last = Duration::ZERO;
            let mut gaps = GapCap::default();
            while let Some(m) = reader.next_message()? {
                if stopping() {
                    break;
                }
                if m.log_time < window_start || end_ns.is_some_and(|e| m.log_time > e) {
                    continue;
                }
                // Over every message of the file, so that all streams keep one clock.
                let t = gaps.offset(&self.path, window_start, m.log_time);
                let Some((i, stream, seq)) = index.get_mut(&m.channel.id) else {
                    continue;
                };
                last = last.max(t);
                pace(&clock, self.rate, offset + t, &stopping);
                let msg = psi_dataflow::Message {
                    header: psi_dataflow::Header {
                        stream: stream.clone(),
                        seq: *seq,
                        timestamp_ns: m.log_time,
                        schema: m.channel.schema_name().into(),
                        encoding: m.channel.message_encoding.as_str().into(),
                    },
                    body: m.data,
                };
                publisher.put(*i, &msg).map_err(transport)?;
                *seq += 1;
            }
            if !self.looped || stopping() {
                break;
            }
            offset += last + Duration::from_millis(1);
        }
        publisher.finish(Duration::from_secs(10));
        let streams = reader
            .channels()
            .filter_map(|c| index.get(&c.id).map(|(_, _, n)| (c.topic.clone(), *n)))
            .collect();
        Ok(Published { streams })
    }
}

/// `<node>/<output>` from a key expression `<namespace…>/<graph>/<node>/<output>`.
fn stream_of_topic(topic: &str) -> Option<String> {
    let mut parts = topic.rsplitn(3, '/');
    let output = parts.next()?;
    let node = parts.next()?;
    parts.next()?;
    Some(format!("{node}/{output}"))
}

/// Emits one node's recorded messages on its outputs.
#[derive(Clone)]
struct ReplaySource {
    path: PathBuf,
    channels: BTreeMap<u16, String>,
    rate: Rate,
    origin: u64,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
    looped: bool,
    /// When the replay started: shared by every replay source of the run.
    clock: Arc<OnceLock<Instant>>,
}

/// The longest pause a replay makes between two messages, recorded time: a longer gap (a
/// recording paused for the night, or a crafted file whose stamps are centuries apart) is
/// replayed as this long, with a warning, instead of holding the replay for that time.
pub const MAX_GAP: Duration = Duration::from_secs(10);

/// Recorded time since the window's start, less the part of gaps longer than [`MAX_GAP`].
#[derive(Default)]
struct GapCap {
    prev_ns: Option<u64>,
    skipped_ns: u64,
}

impl GapCap {
    /// `log_time`'s offset from `window_start` (messages in file order); `path` for the warning.
    fn offset(&mut self, path: &Path, window_start: u64, log_time: u64) -> Duration {
        if let Some(prev) = self.prev_ns {
            let gap = log_time.saturating_sub(prev);
            let max = MAX_GAP.as_nanos() as u64;
            if gap > max {
                tracing::warn!(recording = %path.display(), "a gap of {:.0} s between two messages; replaying it as {} s", gap as f64 / 1e9, MAX_GAP.as_secs());
                self.skipped_ns = self.skipped_ns.saturating_add(gap - max);
            }
        }
        self.prev_ns = Some(self.prev_ns.map_or(log_time, |p| p.max(log_time)));
        Duration::from_nanos(
            log_time
                .saturating_sub(window_start)
                .saturating_sub(self.skipped_ns),
        )
    }
}

/// Sleep until recorded time `offset` (since the replay window's start) comes up at `rate`,
/// on a clock that starts at its first use; returns early when `stopping` says so.
fn pace(clock: &OnceLock<Instant>, rate: Rate, offset: Duration, stopping: &dyn Fn() -> bool) {
    let Rate::Times(r) = rate else { return };
    let due = *clock.get_or_init(Instant::now) + offset.div_f64(r);
    while !stopping() {
        let now = Instant::now();
        if now >= due {
            return;
        }
        std::thread::sleep((due - now).min(Duration::from_millis(50)));
    }
}

impl ReplaySource {
    fn wait_until(&self, offset: Duration, ctx: &Context) {
        pace(&self.clock, self.rate, offset, &|| ctx.stopping());
    }

    fn pass(
        &self,
        ctx: &mut Context,
        path: &Path,
        loop_offset: Duration,
    ) -> Result<Duration, BoxError> {
        let mut reader = Reader::open(path)?;
        let window_start = self.start_ns.unwrap_or(self.origin);
        let mut last = Duration::ZERO;
        let mut gaps = GapCap::default();
        while let Some(m) = reader.next_message()? {
            if ctx.stopping() {
                break;
            }
            if m.log_time < window_start || self.end_ns.is_some_and(|e| m.log_time > e) {
                continue;
            }
            // Over every message of the file, so that every replayed node keeps one clock.
            let t = gaps.offset(path, window_start, m.log_time);
            let Some(output) = self.channels.get(&m.channel.id) else {
                continue;
            };
            last = last.max(t);
            self.wait_until(loop_offset + t, ctx);
            ctx.send_encoded(output, m.data)?;
        }
        Ok(last)
    }
}

impl Source for ReplaySource {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let mut offset = Duration::ZERO;
        loop {
            let span = self.pass(ctx, &self.path.clone(), offset)?;
            if !self.looped || ctx.stopping() {
                return Ok(());
            }
            // The next pass starts one frame interval or so after this one ended.
            offset += span + Duration::from_millis(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_longer_than_the_cap_is_replayed_as_the_cap() {
        let mut g = GapCap::default();
        let p = Path::new("r.mcap");
        let s = 1_000_000_000u64;
        assert_eq!(g.offset(p, 0, 0), Duration::ZERO);
        assert_eq!(g.offset(p, 0, 2 * s), Duration::from_secs(2));
        // Centuries later: 10 s later, and the rest keeps its spacing.
        assert_eq!(g.offset(p, 0, u64::MAX - s), Duration::from_secs(12));
        assert_eq!(g.offset(p, 0, u64::MAX), Duration::from_secs(13));
    }
}
