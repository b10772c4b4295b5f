//! A distributed pool's journal: the jobs its coordinator has finished, kept where a restarted
//! coordinator finds them.
//!
//! The coordinator appends each finished job (its id and its outputs, in the order they left
//! the pool) before it publishes them. Restarted with the same journal, it publishes the
//! journaled outputs again, with the same sequence numbers (consumers that have them drop
//! them, see [`crate::incarnation`]), skips those jobs when its upstream produces them again,
//! and leases only the others: no finished job runs twice.
//!
//! The transport knows nothing of files: a [`JournalStore`] (psi-record's MCAP journal, for
//! `psi run --journal DIR`) opens one journal per pool.

use std::fmt;
use std::sync::Arc;

use crate::message::Message;
use crate::operator::StreamInfo;

/// One finished job: its id (the upstream message's sequence number) and its outputs, each
/// with the name of the pool output it was sent on.
#[derive(Clone, Debug, PartialEq)]
pub struct FinishedJob {
    pub job: u64,
    pub outputs: Vec<(String, Message)>,
}

/// Appends finished jobs to an open journal; each append is durable when it returns.
pub trait JournalWriter: Send {
    fn append(&mut self, job: &FinishedJob) -> Result<(), String>;
    /// Where the journal is, for messages.
    fn describe(&self) -> String;
}

/// Opens pools' journals.
pub trait JournalStore: Send + Sync {
    /// The journal of pool `pool` of graph `graph` whose outputs are `outputs`: the jobs it
    /// holds (in the order they were finished) and a writer for more. An error names the file.
    fn open(
        &self,
        graph: &str,
        pool: &str,
        outputs: &[StreamInfo],
    ) -> Result<(Vec<FinishedJob>, Box<dyn JournalWriter>), String>;
}

/// A journal store to hand to [`crate::ZenohOverrides`].
#[derive(Clone)]
pub struct Journal(pub Arc<dyn JournalStore>);

impl fmt::Debug for Journal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Journal")
    }
}
