//! `psi-record`: pipeline streams to MCAP and back.
//!
//! * [`Recorder`] writes messages of known streams to an MCAP file: one channel per stream
//!   (topic = the stream's zenoh key expression, `<namespace>/<graph>/<node>/<output>`), its
//!   schema beside it, log and publish time from the message header, sequence numbers kept;
//!   chunked (uncompressed by default; lz4 or zstd on request), indexed, with a summary. [`RecordMcap`] is the same as a graph
//!   operator (`record.mcap`), and what `psi run --record` adds to a graph.
//! * [`Reader`] streams a recording back in file order. A file whose writer was killed still
//!   yields every message of every complete chunk; [`Reader::ending`] says that it was cut
//!   short. A file that is not MCAP is a clear error, never a panic.
//! * [`replay`] puts recorded streams in place of the nodes that produced them (`psi replay
//!   --graph`), paced at the recorded rate, a multiple of it, or as fast as possible.
//! * [`inspect()`] summarises a recording (`psi inspect`).
//! * [`McapJournalStore`] keeps a distributed pool's finished jobs in an MCAP file, from which
//!   a restarted coordinator resumes (`psi run --journal DIR`).
//!
//! The body bytes recorded are exactly the bytes the producer encoded (the dataflow encodes
//! once), so a replay feeds downstream operators the very messages of the original run.
//!
//! Why these crates: `mcap` is the format's reference implementation (the one Foxglove's own
//! tools use), with a sans-io reader that recovers truncated files; `globset` (ripgrep's) for
//! topic patterns.

pub mod bench;
pub mod inspect;
pub mod journal;
pub mod operator;
pub mod read;
pub mod replay;
pub mod topics;
pub mod write;

use std::path::{Path, PathBuf};

pub use inspect::{Inspection, inspect};
pub use journal::McapJournalStore;
pub use operator::{RecordMcap, register};
pub use read::{Channel, Ending, Reader, RecordedMessage};
pub use replay::{Rate, ReplayPlan};
pub use topics::TopicFilter;
pub use write::{Compression, RecordOptions, Recorder};

/// What can go wrong with a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("`{path}`: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("`{path}` is not an MCAP file (no MCAP magic or header at its start)")]
    NotMcap { path: PathBuf },
    #[error("`{path}`: {reason}")]
    Mcap { path: PathBuf, reason: String },
    #[error("bad recording options: {reason}")]
    Options { reason: String },
    #[error("message of stream `{stream}`, which the recorder was not told about")]
    UnknownStream { stream: String },
    #[error("{0}")]
    Replay(String),
    #[error("bad topic pattern `{pattern}`: {reason}")]
    Topics { pattern: String, reason: String },
    #[error("unknown compression `{0}` (none, lz4 or zstd)")]
    UnknownCompression(String),
    #[error("`{0}` is not a rate (a positive factor such as 1 or 0.5, or `max`)")]
    BadRate(String),
}

impl RecordError {
    pub(crate) fn mcap(path: &Path, e: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }
}
