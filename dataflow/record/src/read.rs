//! Reading a recording front to back, recovering what a killed writer left.
//!
//! The reader streams the file (memory stays at one chunk) with mcap's sans-io linear reader,
//! which needs no summary: a file cut short (the writer was killed) yields every message of
//! every complete chunk, and [`Reader::ending`] then says how the file ended. A chunk that is
//! cut or damaged is dropped whole, never half-delivered. A record or chunk larger than
//! [`psi_dataflow::limits::max_record_bytes`] (256 MiB, `PSI_MAX_RECORD_BYTES`) is damage (or a
//! crafted file): reading stops there rather than allocating it.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use psi_dataflow::Bytes;

use crate::RecordError;
use crate::write::STREAM_KEY;

/// The records of a chunk: decompressed into at most its stated size (checked against
/// [`psi_dataflow::limits::max_record_bytes`] by the caller), its CRC checked when it has one,
/// each record's length checked against what is left.
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<Record<'static>>, String> {
    let size = header.uncompressed_size;
    let mut out = Vec::new();
    let limit = size.saturating_add(1);
    let read = match header.compression.as_str() {
        "" => std::io::Read::read_to_end(&mut std::io::Read::take(data, limit), &mut out),
        "zstd" => zstd::stream::read::Decoder::new(data)
            .and_then(|d| std::io::Read::read_to_end(&mut std::io::Read::take(d, limit), &mut out)),
        "lz4" => lz4::Decoder::new(data)
            .and_then(|d| std::io::Read::read_to_end(&mut std::io::Read::take(d, limit), &mut out)),
        other => return Err(format!("unknown compression `{other}`")),
    };
    read.map_err(|e| format!("cannot decompress: {e}"))?;
    if out.len() as u64 != size {
        return Err(format!("{} bytes where it says {size}", out.len()));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&out) != header.uncompressed_crc {
        return Err("CRC mismatch".into());
    }
    let mut records = Vec::new();
    let mut rest = &out[..];
    while !rest.is_empty() {
        let (Some(&opcode), Some(len)) = (rest.first(), rest.get(1..9)) else {
            return Err("a record cut short".into());
        };
        let len = u64::from_le_bytes(len.try_into().map_err(|_| "a record cut short")?);
        let body = usize::try_from(len)
            .ok()
            .and_then(|n| rest.get(9..9usize.checked_add(n)?))
            .ok_or_else(|| format!("a record of {len} bytes in the {} left", rest.len() - 9))?;
        let r = mcap::parse_record(opcode, body).map_err(|e| e.to_string())?;
        records.push(r.into_owned());
        rest = &rest[9 + body.len()..];
    }
    Ok(records)
}

/// A schema as recorded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schema {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel (one recorded stream).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    pub id: u16,
    /// The topic: for psi recordings, the stream's zenoh key expression.
    pub topic: String,
    /// `<node>/<output>` when a psi graph recorded it.
    pub stream: Option<String>,
    pub message_encoding: String,
    pub schema: Option<Arc<Schema>>,
    pub metadata: BTreeMap<String, String>,
}

impl Channel {
    /// The schema name (empty without a schema).
    pub fn schema_name(&self) -> &str {
        self.schema
            .as_ref()
            .map(|s| s.name.as_str())
            .or_else(|| self.metadata.get("psi.schema").map(String::as_str))
            .unwrap_or("")
    }
}

/// One message read back.
#[derive(Clone, Debug)]
pub struct RecordedMessage {
    pub channel: Arc<Channel>,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Bytes,
}

/// How the file ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Footer and end magic found: the writer finished.
    Complete,
    /// The file stops early (a killed writer) or is damaged from some point on; everything
    /// before that point was read.
    CutShort { reason: String },
}

/// Streams the messages of a recording in file order.
pub struct Reader {
    path: PathBuf,
    file: File,
    linear: LinearReader,
    schemas: HashMap<u16, Arc<Schema>>,
    channels: BTreeMap<u16, Arc<Channel>>,
    pending: VecDeque<RecordedMessage>,
    header_seen: bool,
    footer_seen: bool,
    data_end_seen: bool,
    eof: bool,
    chunks: u64,
    file_bytes: u64,
    ending: Option<Ending>,
}

impl Reader {
    /// Open `path`; fails at once if it is not an MCAP file.
    pub fn open(path: &Path) -> Result<Reader, RecordError> {
        let io = |e: std::io::Error| RecordError::Io {
            path: path.to_path_buf(),
            source: e,
        };
        let mut file = File::open(path).map_err(io)?;
        let file_bytes = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        let n = read_full(&mut file, &mut magic).map_err(io)?;
        if n < 8 || magic != *mcap::MAGIC {
            return Err(RecordError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(psi_dataflow::limits::max_record_bytes() as usize);
        Ok(Reader {
            path: path.to_path_buf(),
            file,
            linear: LinearReader::new_with_options(options),
            schemas: HashMap::new(),
            channels: BTreeMap::new(),
            pending: VecDeque::new(),
            header_seen: false,
            footer_seen: false,
            data_end_seen: false,
            eof: false,
            chunks: 0,
            file_bytes,
            ending: None,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn file_bytes(&self) -> u64 {
        self.file_bytes
    }

    /// Channels seen so far (all of them once the reader has reached the end).
    pub fn channels(&self) -> impl Iterator<Item = &Arc<Channel>> {
        self.channels.values()
    }

    /// Complete chunks read so far.
    pub fn chunks(&self) -> u64 {
        self.chunks
    }

    /// How the file ended; `None` until the reader got there.
    pub fn ending(&self) -> Option<&Ending> {
        self.ending.as_ref()
    }

    fn cut(&mut self, reason: String) {
        if self.ending.is_none() {
            self.ending = Some(Ending::CutShort { reason });
        }
    }

    /// The next message, or `None` at the end of what could be read.
    pub fn next_message(&mut self) -> Result<Option<RecordedMessage>, RecordError> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Ok(Some(m));
            }
            if self.ending.is_some() {
                return Ok(None);
            }
            let Some(event) = self.linear.next_event() else {
                if self.footer_seen {
                    self.ending = Some(Ending::Complete);
                } else {
                    self.cut("the file ends before its footer".into());
                }
                continue;
            };
            match event {
                Err(e) => {
                    if !self.header_seen {
                        return Err(RecordError::NotMcap {
                            path: self.path.clone(),
                        });
                    }
                    let why = if self.eof {
                        "the file ends in the middle of a record".to_string()
                    } else {
                        format!("damaged from here on ({e})")
                    };
                    self.cut(why);
                }
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    if self.eof {
                        self.cut(if self.data_end_seen {
                            "the summary is cut short".into()
                        } else {
                            "the file ends in the middle of a record".into()
                        });
                        continue;
                    }
                    let buf = self.linear.insert(need.max(64 * 1024));
                    let n = read_full(&mut self.file, buf).map_err(|e| RecordError::Io {
                        path: self.path.clone(),
                        source: e,
                    })?;
                    self.linear.notify_read(n);
                    if n == 0 {
                        self.eof = true;
                    }
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r.into_owned(),
                        Err(e) => {
                            if !self.header_seen {
                                return Err(RecordError::NotMcap {
                                    path: self.path.clone(),
                                });
                            }
                            self.cut(format!("damaged record ({e})"));
                            continue;
                        }
                    };
                    if !self.header_seen && !matches!(record, Record::Header(_)) {
                        return Err(RecordError::NotMcap {
                            path: self.path.clone(),
                        });
                    }
                    self.take(record);
                }
            }
        }
    }

    fn take(&mut self, record: Record<'static>) {
        match record {
            Record::Header(_) => self.header_seen = true,
            Record::Footer(_) => self.footer_seen = true,
            Record::DataEnd(_) => self.data_end_seen = true,
            Record::Chunk { header, data } => {
                let max = psi_dataflow::limits::max_record_bytes();
                if header.uncompressed_size > max {
                    return self.cut(format!(
                        "a chunk that says it holds {} bytes (at most {max}, PSI_MAX_RECORD_BYTES)",
                        header.uncompressed_size
                    ));
                }
                // Decode the whole chunk first: a damaged chunk is dropped, not half-read.
                let records = match chunk_records(&header, &data) {
                    Ok(r) => r,
                    Err(e) => return self.cut(format!("damaged chunk ({e})")),
                };
                let before = self.pending.len();
                for r in records {
                    if let Err(why) = self.data_record(r) {
                        self.pending.truncate(before);
                        return self.cut(why);
                    }
                }
                self.chunks += 1;
            }
            r => {
                if let Err(why) = self.data_record(r) {
                    self.cut(why);
                }
            }
        }
    }

    fn data_record(&mut self, record: Record<'static>) -> Result<(), String> {
        match record {
            Record::Schema { header, data } => {
                let s = Schema {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                };
                self.schemas.insert(s.id, Arc::new(s));
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return Ok(()); // repeated in the summary section
                }
                let schema = if c.schema_id == 0 {
                    None
                } else {
                    Some(self.schemas.get(&c.schema_id).cloned().ok_or_else(|| {
                        format!("channel `{}` names unknown schema {}", c.topic, c.schema_id)
                    })?)
                };
                let ch = Channel {
                    id: c.id,
                    stream: c.metadata.get(STREAM_KEY).cloned(),
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema,
                    metadata: c.metadata,
                };
                self.channels.insert(ch.id, Arc::new(ch));
            }
            Record::Message { header, data } => {
                let channel = self
                    .channels
                    .get(&header.channel_id)
                    .cloned()
                    .ok_or_else(|| {
                        format!("a message names unknown channel {}", header.channel_id)
                    })?;
                self.pending.push_back(RecordedMessage {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: Bytes::from(data.into_owned()),
                });
            }
            _ => {}
        }
        Ok(())
    }
}

impl Iterator for Reader {
    type Item = Result<RecordedMessage, RecordError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().transpose()
    }
}

/// Read until `buf` is full or the file ends.
fn read_full(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}
