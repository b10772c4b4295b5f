//! Writing a recording: one MCAP channel per stream, chunked, indexed, with a summary.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use psi_dataflow::{Message, StreamInfo};
use serde::{Deserialize, Serialize};

use crate::RecordError;

/// Chunk compression.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    /// No compression (the default): 30 fps of 640×480 RGB-D costs ~2 % of a core, at 0.97×
    /// the speed of a plain file write (`psi bench record`).
    #[default]
    None,
    /// LZ4 (mcap's encoder): 1.8× smaller RGB-D files, ~18 % of a core at 30 fps here —
    /// slower than zstd level 1 on these machines.
    Lz4,
    /// Zstandard level 1: 2.4× smaller RGB-D files, ~14 % of a core at 30 fps.
    Zstd,
}

impl std::str::FromStr for Compression {
    type Err = RecordError;
    fn from_str(s: &str) -> Result<Self, RecordError> {
        match s {
            "none" => Ok(Compression::None),
            "lz4" => Ok(Compression::Lz4),
            "zstd" => Ok(Compression::Zstd),
            _ => Err(RecordError::UnknownCompression(s.to_string())),
        }
    }
}

impl std::fmt::Display for Compression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Compression::None => "none",
            Compression::Lz4 => "lz4",
            Compression::Zstd => "zstd",
        })
    }
}

/// How a recording is written. The defaults come from `psi bench record` on a 2-core VM
/// (README "Recording"): no compression, 4 MiB chunks, no CRCs — the only setting that keeps a
/// 30 fps RGB-D stream under 10 % of a core; pick `zstd` for files 2.4× smaller.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordOptions {
    pub compression: Compression,
    /// Bytes of messages per chunk before it is compressed and written.
    pub chunk_size: u64,
    /// CRC32 of every chunk and of the data section. They cost about as much as LZ4 itself
    /// and protect only against disk corruption; off unless asked for.
    pub crcs: bool,
    /// Close the current chunk at least this often, so a writer killed mid-run loses at most
    /// this much of a slow stream (a fast stream fills chunks sooner).
    pub flush_s: f64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            compression: Compression::None,
            chunk_size: 4 << 20,
            crcs: false,
            flush_s: 1.0,
        }
    }
}

impl RecordOptions {
    pub fn check(&self) -> Result<(), RecordError> {
        let bad = |reason: String| Err(RecordError::Options { reason });
        if self.chunk_size < 1024 {
            return bad(format!(
                "chunk_size {} is too small (at least 1024 bytes)",
                self.chunk_size
            ));
        }
        if !(self.flush_s > 0.0 && self.flush_s.is_finite()) {
            return bad(format!(
                "flush_s must be a positive number of seconds, not {}",
                self.flush_s
            ));
        }
        Ok(())
    }
}

/// Metadata key of a channel: the stream `<node>/<output>` it recorded.
pub const STREAM_KEY: &str = "psi.stream";
/// Metadata key of a channel: the graph it came from.
pub const GRAPH_KEY: &str = "psi.graph";

/// Writes messages of known streams to an MCAP file.
///
/// Topic = the stream's zenoh key expression (`<namespace>/<graph>/<node>/<output>`); log time
/// and publish time = the header's timestamp; MCAP's 32-bit sequence = the header's sequence
/// number (mod 2³²). A recorder dropped without [`Recorder::finish`] still finishes the file
/// (mcap's writer does on drop); a killed process leaves a file without a summary that
/// readers recover up to the last complete chunk.
pub struct Recorder {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    graph: String,
    channels: HashMap<String, u16>,
    schemas: HashMap<(String, String), u16>,
    flush_every: Duration,
    last_flush: Instant,
    messages: u64,
    bytes: u64,
}

impl Recorder {
    /// Create (or replace) `path`.
    pub fn create(
        path: &Path,
        graph: &str,
        options: &RecordOptions,
    ) -> Result<Recorder, RecordError> {
        options.check()?;
        let io = |e: std::io::Error| RecordError::Io {
            path: path.to_path_buf(),
            source: e,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let compression = match options.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let writer = mcap::WriteOptions::new()
            .profile("psi")
            .library(concat!("psi-record ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(1)
            .chunk_size(Some(options.chunk_size))
            .calculate_chunk_crcs(options.crcs)
            .calculate_data_section_crc(options.crcs)
            .calculate_summary_section_crc(options.crcs)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| RecordError::mcap(path, e))?;
        Ok(Recorder {
            path: path.to_path_buf(),
            writer: Some(writer),
            graph: graph.to_string(),
            channels: HashMap::new(),
            schemas: HashMap::new(),
            flush_every: Duration::from_secs_f64(options.flush_s),
            last_flush: Instant::now(),
            messages: 0,
            bytes: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.writer
            .as_mut()
            .expect("a recorder is not used after finish")
    }

    /// Declare a stream (its channel and schema are written once, before its first message).
    pub fn add_stream(&mut self, info: &StreamInfo) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(&info.stream) {
            return Ok(id);
        }
        let path = self.path.clone();
        let schema = &info.schema;
        // MCAP: schema id 0 means "no schema" (opaque or self-describing bodies).
        let schema_id = if schema.encoding.is_empty() {
            0
        } else {
            let k = (schema.name.to_string(), schema.encoding.to_string());
            match self.schemas.get(&k) {
                Some(&id) => id,
                None => {
                    let id = self
                        .writer()
                        .add_schema(schema.name, schema.encoding, &schema.data)
                        .map_err(|e| RecordError::mcap(&path, e))?;
                    self.schemas.insert(k, id);
                    id
                }
            }
        };
        let mut metadata = BTreeMap::new();
        metadata.insert(STREAM_KEY.to_string(), info.stream.clone());
        metadata.insert(GRAPH_KEY.to_string(), self.graph.clone());
        metadata.insert("psi.schema".to_string(), schema.name.to_string());
        let id = self
            .writer()
            .add_channel(schema_id, &info.key, info.encoding, &metadata)
            .map_err(|e| RecordError::mcap(&path, e))?;
        self.channels.insert(info.stream.clone(), id);
        Ok(id)
    }

    /// Write one message of a declared stream.
    pub fn write(&mut self, msg: &Message) -> Result<(), RecordError> {
        let Some(&channel_id) = self.channels.get(&*msg.header.stream) else {
            return Err(RecordError::UnknownStream {
                stream: msg.header.stream.to_string(),
            });
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: msg.header.seq as u32,
            log_time: msg.header.timestamp_ns,
            publish_time: msg.header.timestamp_ns,
        };
        let path = self.path.clone();
        self.writer()
            .write_to_known_channel(&header, &msg.body)
            .map_err(|e| RecordError::mcap(&path, e))?;
        self.messages += 1;
        self.bytes += msg.body.len() as u64;
        if self.last_flush.elapsed() >= self.flush_every {
            self.writer()
                .flush()
                .map_err(|e| RecordError::mcap(&path, e))?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Messages and body bytes written so far.
    pub fn written(&self) -> (u64, u64) {
        (self.messages, self.bytes)
    }

    /// Write the last chunk, the indexes and the summary, and close the file.
    pub fn finish(mut self) -> Result<(u64, u64), RecordError> {
        let path = self.path.clone();
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| RecordError::mcap(&path, e))?;
            let mut buf = w.into_inner();
            std::io::Write::flush(&mut buf).map_err(|e| RecordError::Io {
                path: path.clone(),
                source: e,
            })?;
        }
        Ok((self.messages, self.bytes))
    }
}
