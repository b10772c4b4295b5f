//! Bag files, read front to back: rosbag2 with MCAP storage (a `.mcap` file, or the bag's
//! folder with its `metadata.yaml`) and ROS 1 bags (`.bag`, what RealSense Viewer and
//! `rs-record` write).
//!
//! The format is told by the file's first bytes, not its name. A file cut short (its writer
//! was killed) yields every message before the damage and says so in [`Ending`]; a file that is
//! no bag is an error naming it.
//!
//! [`Bag::read_selected`] reads only the topics (or the first bytes of the messages) a reader
//! asks for: an MCAP bag with a trustworthy index of uncompressed chunks (`mcap_index`) by
//! reading those bytes where they lie, any other by reading it front to back.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::os::unix::fs::FileExt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::mcap_index::{Channel, McapIndex, channel};
use crate::msg::types;
use crate::wire::Wire;

const ROS1_MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// What can go wrong reading a bag; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("`{path}`: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("`{path}` is not a bag: it is neither MCAP (rosbag2) nor a ROS 1 bag (`#ROSBAG V2.0`)")]
    NotABag { path: PathBuf },
    #[error("`{path}`: {reason}")]
    Unsupported { path: PathBuf, reason: String },
    #[error("`{path}`: {reason}")]
    Damaged { path: PathBuf, reason: String },
    /// A consumer's error about one message, located by the reader.
    #[error("`{path}`, topic `{topic}`: {reason}")]
    Message {
        path: PathBuf,
        topic: String,
        reason: String,
    },
}

/// Which kind of bag.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// rosbag2, MCAP storage, CDR messages.
    Rosbag2Mcap,
    /// ROS 1 bag format 2.0 (RealSense `.bag` files are these).
    Ros1,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::Rosbag2Mcap => "rosbag2 (MCAP)",
            Format::Ros1 => "ROS 1 bag",
        }
    }
}

/// One message as stored.
#[derive(Clone, Copy, Debug)]
pub struct Message<'a> {
    pub topic: &'a str,
    /// The type's ROS 2 name (`sensor_msgs/msg/Image`), whichever ROS wrote it.
    pub type_name: &'a str,
    /// How the payload is serialized; `None` for an encoding psi does not read (a rosbag2
    /// channel in JSON or protobuf).
    pub wire: Option<Wire>,
    /// When the recorder received it (not the header's stamp).
    pub log_time_ns: u64,
    pub data: &'a [u8],
}

/// What a reader's callback wants next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// Stop reading (the read then ends [`Ending::Stopped`]).
    Stop,
}

/// How reading ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ending {
    Complete,
    /// The callback asked to stop.
    Stopped,
    /// The file stops early or is damaged from some point on; every message before that point
    /// was read.
    CutShort(String),
}

/// What a selective read ([`Bag::read_selected`]) wants of a topic's messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Want {
    Skip,
    /// The first bytes of each message, at most this many (a header, its stamp).
    Prefix(usize),
    Whole,
}

/// A bag's topics: name → (type, messages).
pub type Topics = BTreeMap<String, (String, u64)>;

/// A bag, ready to be read (as often as needed: each [`Bag::read`] starts at the beginning).
#[derive(Clone, Debug)]
pub struct Bag {
    path: PathBuf,
    files: Vec<PathBuf>,
    format: Format,
    /// Where every message of each file lies, for an MCAP bag whose files all carry a complete
    /// index of uncompressed chunks ([`crate::mcap_index`]); `None`: read front to back.
    indexes: Option<Arc<Vec<McapIndex>>>,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn sniff(path: &Path) -> Result<Format, BagError> {
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let mut head = [0u8; 16];
    let n = read_full(&mut f, &mut head).map_err(io(path))?;
    if n >= 8 && head[..8] == *mcap::MAGIC {
        Ok(Format::Rosbag2Mcap)
    } else if n >= 13 && head[..13] == *ROS1_MAGIC {
        Ok(Format::Ros1)
    } else if n >= 16 && head.starts_with(b"SQLite format") {
        Err(BagError::Unsupported {
            path: path.to_path_buf(),
            reason: "a rosbag2 in SQLite storage; psi reads MCAP storage \
                     (`ros2 bag convert` or record with `-s mcap`)"
                .into(),
        })
    } else {
        Err(BagError::NotABag {
            path: path.to_path_buf(),
        })
    }
}

impl Bag {
    /// Open a bag file, or a rosbag2 folder (its `.mcap` files are read in name order).
    pub fn open(path: &Path) -> Result<Bag, BagError> {
        let meta = std::fs::metadata(path).map_err(io(path))?;
        if meta.is_dir() {
            let mut files = Vec::new();
            let mut sqlite = false;
            for entry in std::fs::read_dir(path).map_err(io(path))? {
                let p = entry.map_err(io(path))?.path();
                match p.extension().and_then(|e| e.to_str()) {
                    Some("mcap") => files.push(p),
                    Some("db3") => sqlite = true,
                    _ => {}
                }
            }
            // rosbag2 numbers its splits `<name>_0.mcap`, `_1`, … `_10`: in number order.
            files.sort_by_key(|f| {
                let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned());
                let stem = stem.unwrap_or_default();
                let (base, n) = match stem.rsplit_once('_') {
                    Some((b, n)) if n.parse::<u64>().is_ok() => {
                        (b.to_string(), n.parse::<u64>().unwrap_or(0))
                    }
                    _ => (stem.clone(), 0),
                };
                (base, n, stem)
            });
            if files.is_empty() {
                let reason = if sqlite {
                    "a rosbag2 in SQLite storage (`.db3`); psi reads MCAP storage \
                     (`ros2 bag convert` or record with `-s mcap`)"
                } else {
                    "a folder without `.mcap` files: not a rosbag2"
                };
                return Err(BagError::Unsupported {
                    path: path.to_path_buf(),
                    reason: reason.into(),
                });
            }
            for f in &files {
                if sniff(f)? != Format::Rosbag2Mcap {
                    return Err(BagError::NotABag { path: f.clone() });
                }
            }
            let indexes = mcap_indexes(&files);
            return Ok(Bag {
                path: path.to_path_buf(),
                files,
                format: Format::Rosbag2Mcap,
                indexes,
            });
        }
        let format = sniff(path)?;
        if format == Format::Ros1 {
            ros1_check(path)?;
        }
        let files = vec![path.to_path_buf()];
        let indexes = (format == Format::Rosbag2Mcap)
            .then(|| mcap_indexes(&files))
            .flatten();
        Ok(Bag {
            path: path.to_path_buf(),
            files,
            format,
            indexes,
        })
    }

    /// Whether reads may go by the files' indexes (see [`Bag::read_selected`]).
    pub fn indexed(&self) -> bool {
        self.indexes.is_some()
    }

    /// Every topic with its type and message count: from the index where there is one, else by
    /// reading the bag (how that read ended is returned beside them).
    pub fn topics(&self) -> Result<(Topics, Ending), BagError> {
        let mut topics = Topics::new();
        let mut count = |topic: &str, type_name: &str| {
            topics
                .entry(topic.to_string())
                .or_insert_with(|| (type_name.to_string(), 0))
                .1 += 1;
        };
        if let Some(indexes) = &self.indexes {
            for index in indexes.iter() {
                for m in &index.messages {
                    let c = &index.channels[&m.channel];
                    count(&c.topic, &c.type_name);
                }
            }
            return Ok((topics, Ending::Complete));
        }
        let ending = self.read(&mut |m| {
            count(m.topic, m.type_name);
            Ok(Flow::Continue)
        })?;
        Ok((topics, ending))
    }

    /// The messages `want` asks for (by topic and type), in file order, each whole or its first
    /// bytes, to `f`. An indexed MCAP bag reads only those bytes (a survey of a 200 MB bag's
    /// image stamps reads a few kilobytes); any other is read front to back and filtered.
    pub fn read_selected(
        &self,
        want: &dyn Fn(&str, &str) -> Want,
        f: &mut dyn FnMut(Message<'_>) -> Result<Flow, BagError>,
    ) -> Result<Ending, BagError> {
        let Some(indexes) = &self.indexes else {
            return self.read(&mut |m| match want(m.topic, m.type_name) {
                Want::Skip => Ok(Flow::Continue),
                Want::Whole => f(m),
                Want::Prefix(n) => f(Message {
                    data: &m.data[..n.min(m.data.len())],
                    ..m
                }),
            });
        };
        let mut buf = Vec::new();
        for (file, index) in self.files.iter().zip(indexes.iter()) {
            let handle = std::fs::File::open(file).map_err(io(file))?;
            let wants: HashMap<u16, Want> = index
                .channels
                .iter()
                .map(|(&id, c)| (id, want(&c.topic, &c.type_name)))
                .collect();
            for m in &index.messages {
                let n = match wants[&m.channel] {
                    Want::Skip => continue,
                    Want::Whole => m.data_len,
                    Want::Prefix(n) => m.data_len.min(n as u64),
                };
                let n = usize::try_from(n).map_err(|_| BagError::Damaged {
                    path: file.clone(),
                    reason: format!("a message of {n} bytes"),
                })?;
                if buf.len() < n {
                    buf.resize(n, 0);
                }
                // A file changed since it was indexed: its bytes are no longer where they were.
                handle
                    .read_exact_at(&mut buf[..n], m.data_offset)
                    .map_err(io(file))?;
                let c = &index.channels[&m.channel];
                let flow = f(Message {
                    topic: &c.topic,
                    type_name: &c.type_name,
                    wire: c.wire,
                    log_time_ns: m.log_time_ns,
                    data: &buf[..n],
                })?;
                if flow == Flow::Stop {
                    return Ok(Ending::Stopped);
                }
            }
        }
        Ok(Ending::Complete)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn format(&self) -> Format {
        self.format
    }

    /// Every message in file order, to `f`; an error `f` returns stops the reading and is
    /// returned.
    pub fn read(
        &self,
        f: &mut dyn FnMut(Message<'_>) -> Result<Flow, BagError>,
    ) -> Result<Ending, BagError> {
        match self.format {
            Format::Rosbag2Mcap => {
                for file in &self.files {
                    match read_mcap(file, f)? {
                        Ending::CutShort(why) => {
                            return Ok(Ending::CutShort(format!("`{}`: {why}", file.display())));
                        }
                        Ending::Stopped => return Ok(Ending::Stopped),
                        Ending::Complete => {}
                    }
                }
                Ok(Ending::Complete)
            }
            Format::Ros1 => read_ros1(&self.path, f),
        }
    }
}

/// Every file's index, or `None` if one of them has none.
fn mcap_indexes(files: &[PathBuf]) -> Option<Arc<Vec<McapIndex>>> {
    let limit = psi_operator::limits::max_record_bytes() as usize;
    let indexes: Option<Vec<McapIndex>> = files
        .iter()
        .map(|f| crate::mcap_index::build(f, limit))
        .collect();
    indexes.map(Arc::new)
}

fn read_mcap(
    path: &Path,
    f: &mut dyn FnMut(Message<'_>) -> Result<Flow, BagError>,
) -> Result<Ending, BagError> {
    let mut file = std::fs::File::open(path).map_err(io(path))?;
    let options = LinearReaderOptions::default()
        .with_record_length_limit(psi_operator::limits::max_record_bytes() as usize);
    let mut linear = LinearReader::new_with_options(options);
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, Channel> = HashMap::new();
    let (mut eof, mut footer) = (false, false);
    let damaged = |reason: String| BagError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    let mut records = 0u64;
    while let Some(event) = linear.next_event() {
        match event {
            Err(e) => {
                if records == 0 {
                    return Err(damaged(format!("not a readable MCAP file ({e})")));
                }
                let why = if eof {
                    "the file ends in the middle of a record".to_string()
                } else {
                    format!("damaged from here on ({e})")
                };
                return Ok(Ending::CutShort(why));
            }
            Ok(LinearReadEvent::ReadRequest(need)) => {
                if eof {
                    return Ok(Ending::CutShort(
                        "the file ends in the middle of a record".into(),
                    ));
                }
                let buf = linear.insert(need.max(256 * 1024));
                let n = read_full(&mut file, buf).map_err(io(path))?;
                linear.notify_read(n);
                eof |= n == 0;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                records += 1;
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => return Ok(Ending::CutShort(format!("damaged record ({e})"))),
                };
                match record {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).map(String::as_str);
                        channels.insert(c.id, channel(&c.topic, schema, &c.message_encoding));
                    }
                    Record::Message { header, data } => {
                        let Some(c) = channels.get(&header.channel_id) else {
                            return Ok(Ending::CutShort(format!(
                                "a message on channel {} before that channel's record",
                                header.channel_id
                            )));
                        };
                        let flow = f(Message {
                            topic: &c.topic,
                            type_name: &c.type_name,
                            wire: c.wire,
                            log_time_ns: header.log_time,
                            data: &data,
                        })?;
                        if flow == Flow::Stop {
                            return Ok(Ending::Stopped);
                        }
                    }
                    Record::Footer(_) => footer = true,
                    _ => {}
                }
            }
        }
    }
    Ok(if footer {
        Ending::Complete
    } else {
        Ending::CutShort("the file ends before its footer".into())
    })
}

/// A ROS 1 record header's fields, `name=value` each behind its `u32` length.
fn ros1_fields(header: &[u8]) -> Option<Vec<(&[u8], &[u8])>> {
    let mut out = Vec::new();
    let mut rest = header;
    while !rest.is_empty() {
        let len = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?) as usize;
        let field = rest.get(4..4usize.checked_add(len)?)?;
        let eq = field.iter().position(|&b| b == b'=')?;
        out.push((&field[..eq], &field[eq + 1..]));
        rest = &rest[4 + len..];
    }
    Some(out)
}

/// Walk a ROS 1 bag's records before the rosbag crate maps it: the bag header's `index_pos`
/// must fit the file (a killed writer leaves none that does), every record of the chunk
/// section must fit before it, and no chunk may say it holds more than
/// `PSI_MAX_RECORD_BYTES` (the crate sizes its decompression buffer from that).
fn ros1_check(path: &Path) -> Result<(), BagError> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let len = f.metadata().map_err(io(path))?.len();
    let damaged = |reason: String| BagError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    let max = psi_operator::limits::max_record_bytes();
    // One record's header fields, and where the record ends.
    let record_at = |f: &mut std::fs::File, at: u64| -> Result<(Vec<u8>, u64), BagError> {
        f.seek(SeekFrom::Start(at)).map_err(io(path))?;
        let mut n = [0u8; 4];
        if read_full(f, &mut n).map_err(io(path))? < 4 {
            return Err(damaged(format!("a record at byte {at} is cut short")));
        }
        let header_len = u32::from_le_bytes(n) as u64;
        if header_len > max.min(len) {
            return Err(damaged(format!(
                "a record at byte {at} with a {header_len}-byte header"
            )));
        }
        let mut header = vec![0u8; header_len as usize];
        if read_full(f, &mut header).map_err(io(path))? < header.len() || {
            read_full(f, &mut n).map_err(io(path))? < 4
        } {
            return Err(damaged(format!("a record at byte {at} is cut short")));
        }
        let data_len = u32::from_le_bytes(n) as u64;
        let end = at + 8 + header_len + data_len;
        if end > len {
            return Err(damaged(format!(
                "a record at byte {at} runs past the end of the file"
            )));
        }
        Ok((header, end))
    };
    let (header, mut at) = record_at(&mut f, ROS1_MAGIC.len() as u64)?;
    let fields = ros1_fields(&header).ok_or_else(|| damaged("a damaged bag header".into()))?;
    let index_pos = fields
        .iter()
        .find(|(k, _)| *k == b"index_pos")
        .and_then(|(_, v)| Some(u64::from_le_bytes((*v).try_into().ok()?)))
        .ok_or_else(|| damaged("the bag header has no `index_pos`".into()))?;
    if index_pos == 0 || index_pos > len || index_pos < at {
        return Err(damaged(
            "not a complete ROS 1 bag: its index is missing (was the recording cut short? \
             `rosbag reindex` repairs such a bag)"
                .into(),
        ));
    }
    while at < index_pos {
        let (header, end) = record_at(&mut f, at)?;
        let fields = ros1_fields(&header)
            .ok_or_else(|| damaged(format!("a damaged record header at byte {at}")))?;
        let field = |name: &[u8]| fields.iter().find(|(k, _)| *k == name).map(|(_, v)| *v);
        if field(b"op") == Some(&[5]) {
            let size = field(b"size")
                .and_then(|v| Some(u32::from_le_bytes(v.try_into().ok()?) as u64))
                .ok_or_else(|| damaged(format!("a chunk at byte {at} without its size")))?;
            if size > max {
                return Err(damaged(format!(
                    "a chunk at byte {at} says it holds {size} bytes (at most {max}, \
                     PSI_MAX_RECORD_BYTES)"
                )));
            }
            match field(b"compression") {
                Some(b"none") | Some(b"bz2") => {}
                Some(b"lz4") => {
                    // The crate inflates LZ4 chunks without a bound: inflate each here, at most
                    // one byte past its stated size, first.
                    let data_start = at + 8 + header.len() as u64;
                    let data_len = end - data_start;
                    if data_len > max {
                        return Err(damaged(format!(
                            "a chunk at byte {at} of {data_len} compressed bytes (at most {max})"
                        )));
                    }
                    f.seek(SeekFrom::Start(data_start)).map_err(io(path))?;
                    let mut data = vec![0u8; data_len as usize];
                    if read_full(&mut f, &mut data).map_err(io(path))? < data.len() {
                        return Err(damaged(format!("a chunk at byte {at} is cut short")));
                    }
                    let inflated = lz4::Decoder::new(&data[..]).and_then(|d| {
                        std::io::copy(&mut std::io::Read::take(d, size + 1), &mut std::io::sink())
                    });
                    match inflated {
                        Ok(n) if n == size => {}
                        Ok(n) => {
                            return Err(damaged(format!(
                                "an LZ4 chunk at byte {at} inflates to {}{n} bytes, not the {size} \
                                 it states",
                                if n > size { "more than " } else { "" }
                            )));
                        }
                        Err(e) => {
                            return Err(damaged(format!(
                                "an LZ4 chunk at byte {at} does not inflate: {e}"
                            )));
                        }
                    }
                }
                other => {
                    return Err(damaged(format!(
                        "a chunk at byte {at} compressed with `{}` (none, lz4 or bz2)",
                        String::from_utf8_lossy(other.unwrap_or_default())
                    )));
                }
            }
        }
        at = end;
    }
    if at != index_pos {
        return Err(damaged(format!(
            "the chunk section ends at byte {at}, not at the index (byte {index_pos})"
        )));
    }
    Ok(())
}

fn read_ros1(
    path: &Path,
    f: &mut dyn FnMut(Message<'_>) -> Result<Flow, BagError>,
) -> Result<Ending, BagError> {
    use rosbag::{ChunkRecord, MessageRecord, RosBag};
    let damaged = |reason: String| BagError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    // The rosbag crate indexes its memory map with offsets from the file's records, checked
    // when the bag was opened ([`ros1_check`]); a panic on anything further in is a damaged
    // file, not a crash.
    let mut consumer_panic = None;
    let run = catch_unwind(AssertUnwindSafe(|| -> Result<Ending, BagError> {
        let bag = RosBag::new(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => damaged(format!("not a readable ROS 1 bag ({e})")),
            _ => BagError::Io {
                path: path.to_path_buf(),
                source: e,
            },
        })?;
        let mut connections: HashMap<u32, (String, String)> = HashMap::new();
        for record in bag.chunk_records() {
            let chunk = match record {
                Ok(ChunkRecord::Chunk(c)) => c,
                Ok(ChunkRecord::IndexData(_)) => continue,
                Err(e) => return Ok(Ending::CutShort(format!("damaged from here on ({e})"))),
            };
            for m in chunk.messages() {
                match m {
                    Ok(MessageRecord::Connection(c)) => {
                        connections.insert(c.id, (c.topic.to_string(), types::normalize(c.tp)));
                    }
                    Ok(MessageRecord::MessageData(d)) => {
                        let Some((topic, type_name)) = connections.get(&d.conn_id) else {
                            return Ok(Ending::CutShort(format!(
                                "a message on connection {} before that connection's record",
                                d.conn_id
                            )));
                        };
                        let message = Message {
                            topic,
                            type_name,
                            wire: Some(Wire::Ros1),
                            log_time_ns: d.time,
                            data: d.data,
                        };
                        // The consumer's own panic is its, not the bag's: carried out of the
                        // catch below and raised again.
                        match catch_unwind(AssertUnwindSafe(|| f(message))) {
                            Ok(flow) => {
                                if flow? == Flow::Stop {
                                    return Ok(Ending::Stopped);
                                }
                            }
                            Err(p) => {
                                consumer_panic = Some(p);
                                return Ok(Ending::Stopped);
                            }
                        }
                    }
                    Err(e) => {
                        return Ok(Ending::CutShort(format!("a damaged chunk ({e})")));
                    }
                }
            }
        }
        Ok(Ending::Complete)
    }));
    if let Some(p) = consumer_panic {
        std::panic::resume_unwind(p);
    }
    match run {
        Ok(r) => r,
        Err(_) => Err(damaged(
            "a damaged ROS 1 bag: a record points outside the file".into(),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_bag_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("frames.bag");
        std::fs::write(&p, b"P6\n640 480\n255\n").unwrap();
        let e = Bag::open(&p).unwrap_err();
        assert!(matches!(e, BagError::NotABag { .. }), "{e}");
        assert!(e.to_string().contains("frames.bag"), "{e}");
        let e = Bag::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("without `.mcap`"), "{e}");
        std::fs::write(dir.path().join("x_0.db3"), b"SQLite format 3\0").unwrap();
        let e = Bag::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("SQLite"), "{e}");
    }

    /// A small MCAP: three topics, the messages spread over several chunks compressed so.
    fn mcap_file(path: &Path, compression: Option<mcap::Compression>) {
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(64))
            .create(std::io::BufWriter::new(
                std::fs::File::create(path).unwrap(),
            ))
            .unwrap();
        let mut ids = Vec::new();
        for (topic, ty) in [
            ("/a", "std_msgs/msg/String"),
            ("/b", "sensor_msgs/msg/Image"),
            ("/c", "x/msg/Y"),
        ] {
            let schema = w.add_schema(ty, "ros2msg", b"").unwrap();
            ids.push(
                w.add_channel(schema, topic, "cdr", &Default::default())
                    .unwrap(),
            );
        }
        for i in 0..12u32 {
            let channel_id = ids[i as usize % 3];
            let data: Vec<u8> = (0..(10 + i as u8 * 3)).map(|b| b ^ i as u8).collect();
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: i,
                log_time: 1_000 + u64::from(i),
                publish_time: 0,
            };
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.finish().unwrap();
    }

    /// What a read hands over: (topic, type, log time, data).
    fn selected(bag: &Bag) -> (Vec<(String, String, u64, Vec<u8>)>, Ending) {
        let want = |topic: &str, _: &str| match topic {
            "/a" => Want::Whole,
            "/b" => Want::Prefix(5),
            _ => Want::Skip,
        };
        let mut seen = Vec::new();
        let ending = bag
            .read_selected(&want, &mut |m| {
                seen.push((
                    m.topic.into(),
                    m.type_name.into(),
                    m.log_time_ns,
                    m.data.to_vec(),
                ));
                Ok(Flow::Continue)
            })
            .unwrap();
        (seen, ending)
    }

    #[test]
    fn an_indexed_read_hands_over_what_the_front_to_back_read_does() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plain.mcap");
        mcap_file(&p, None);
        let bag = Bag::open(&p).unwrap();
        assert!(bag.indexed());
        let linear = Bag {
            indexes: None,
            ..bag.clone()
        };
        let (by_index, ending) = selected(&bag);
        assert_eq!((by_index.len(), ending), (8, Ending::Complete));
        assert_eq!(selected(&linear), (by_index.clone(), Ending::Complete));
        assert!(by_index.iter().all(|m| m.0 != "/b" || m.3.len() == 5));
        assert_eq!(bag.topics().unwrap(), linear.topics().unwrap());
        assert_eq!(
            bag.topics().unwrap().0["/b"],
            ("sensor_msgs/msg/Image".into(), 4)
        );

        // Compressed chunks are read front to back, to the same messages.
        let z = dir.path().join("zstd.mcap");
        mcap_file(&z, Some(mcap::Compression::Zstd));
        let zbag = Bag::open(&z).unwrap();
        assert!(!zbag.indexed());
        assert_eq!(selected(&zbag), (by_index, Ending::Complete));
    }

    #[test]
    fn a_file_its_index_does_not_describe_is_read_front_to_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plain.mcap");
        mcap_file(&p, None);
        let bytes = std::fs::read(&p).unwrap();
        let first = Bag::open(&p).unwrap().indexes.unwrap()[0].messages[0];
        // The first message's record names another channel than its index says.
        let mut moved = bytes.clone();
        moved[first.data_offset as usize - 31 + 9] ^= 0x02;
        std::fs::write(&p, &moved).unwrap();
        assert!(!Bag::open(&p).unwrap().indexed());
        // Cut short: no summary, so no index; the reader says where the file ends.
        std::fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let cut = Bag::open(&p).unwrap();
        assert!(!cut.indexed());
        assert!(matches!(selected(&cut).1, Ending::CutShort(_)));
    }

    #[test]
    fn a_ros_1_bag_cut_before_its_index_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cut.bag");
        // A bag header record whose index_pos is far past the end (a writer that never
        // finished leaves it unset or stale).
        let mut header = Vec::new();
        for (name, value) in [
            ("op", vec![3u8]),
            ("index_pos", 1_000_000u64.to_le_bytes().to_vec()),
            ("conn_count", 0u32.to_le_bytes().to_vec()),
            ("chunk_count", 0u32.to_le_bytes().to_vec()),
        ] {
            let field = [name.as_bytes(), b"=", &value].concat();
            header.extend_from_slice(&(field.len() as u32).to_le_bytes());
            header.extend_from_slice(&field);
        }
        let mut bytes = ROS1_MAGIC.to_vec();
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&header);
        bytes.extend_from_slice(&4u32.to_le_bytes());
        bytes.extend_from_slice(b"    ");
        std::fs::write(&p, &bytes).unwrap();
        // Found when the bag is opened, before any reading.
        let e = Bag::open(&p).unwrap_err().to_string();
        assert!(e.contains("cut.bag") && e.contains("reindex"), "{e}");
    }
}
