//! A distributed pool's journal as an MCAP file (`psi run --journal DIR`): the coordinator's
//! record of finished jobs, from which a restarted coordinator resumes.
//!
//! One file per pool, `DIR/<graph>.<pool>.journal.mcap`, readable by every MCAP tool and by
//! `psi inspect`. Each pool output is a channel (its schema and `psi.stream` as a recording
//! has them); a finished job is its outputs followed by one message on the channel
//! `_psi/journal/done` (body: job id u64 LE | number of outputs u32 LE), whose metadata names
//! the graph and the pool. Messages are written unchunked and flushed to the operating system
//! after every job, so a coordinator killed at any point leaves every job it had finished
//! (a job whose `done` record is missing or cut is not finished). A power cut may lose the
//! jobs of the last seconds: they run again.
//!
//! Opened again, the journal is read (a file cut short is recovered up to its last whole
//! job), rewritten to a fresh file with those jobs, and appended to from there.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use psi_dataflow::{Bytes, Header, Message, StreamInfo};
use psi_zenoh::{FinishedJob, JournalStore, JournalWriter};

use crate::read::Reader;
use crate::write::STREAM_KEY;

const DONE_TOPIC: &str = "_psi/journal/done";
const GRAPH_KEY: &str = "psi.journal.graph";
const POOL_KEY: &str = "psi.journal.pool";
const OUTPUT_KEY: &str = "psi.journal.output";

/// Journals in a folder, one MCAP file per pool.
#[derive(Clone, Debug)]
pub struct McapJournalStore {
    dir: PathBuf,
}

impl McapJournalStore {
    pub fn new(dir: impl Into<PathBuf>) -> McapJournalStore {
        McapJournalStore { dir: dir.into() }
    }

    /// The journal file of `pool` of `graph`.
    pub fn path(&self, graph: &str, pool: &str) -> PathBuf {
        self.dir.join(format!("{graph}.{pool}.journal.mcap"))
    }

    /// For [`psi_zenoh::ZenohOverrides::journal`].
    pub fn into_journal(self) -> psi_zenoh::Journal {
        psi_zenoh::Journal(Arc::new(self))
    }
}

impl JournalStore for McapJournalStore {
    fn open(
        &self,
        graph: &str,
        pool: &str,
        outputs: &[StreamInfo],
    ) -> Result<(Vec<FinishedJob>, Box<dyn JournalWriter>), String> {
        std::fs::create_dir_all(&self.dir)
            .map_err(|e| format!("cannot create journal folder `{}`: {e}", self.dir.display()))?;
        let path = self.path(graph, pool);
        // A file of zero bytes is a journal whose process died before writing anything.
        let written = std::fs::metadata(&path).is_ok_and(|m| m.len() > 0);
        let finished = if written {
            read(&path, graph, pool, outputs)?
        } else {
            Vec::new()
        };
        // Rewrite what was read to a fresh file (the old one stays until the new one is whole),
        // then append to it.
        let fresh = path.with_extension("mcap.new");
        let mut w = McapJournal::create(&fresh, &path, graph, pool, outputs)?;
        for job in &finished {
            w.append(job)?;
        }
        std::fs::rename(&fresh, &path).map_err(|e| {
            format!(
                "cannot replace journal `{}` with `{}`: {e}",
                path.display(),
                fresh.display()
            )
        })?;
        Ok((finished, Box::new(w)))
    }
}

/// The finished jobs of the journal at `path`, checked to be pool `pool`'s of `graph` with
/// outputs `outputs`.
pub fn read(
    path: &Path,
    graph: &str,
    pool: &str,
    outputs: &[StreamInfo],
) -> Result<Vec<FinishedJob>, String> {
    let at = |e: &dyn std::fmt::Display| format!("journal `{}`: {e}", path.display());
    let mut reader = Reader::open(path).map_err(|e| e.to_string())?;
    let mut finished = Vec::new();
    let mut pending: Vec<(String, Message)> = Vec::new();
    let mut checked = false;
    while let Some(m) = reader.next_message().map_err(|e| e.to_string())? {
        let c = &m.channel;
        if c.topic == DONE_TOPIC {
            if !checked {
                let (g, p) = (c.metadata.get(GRAPH_KEY), c.metadata.get(POOL_KEY));
                if g.map(String::as_str) != Some(graph) || p.map(String::as_str) != Some(pool) {
                    return Err(at(&format!(
                        "it is the journal of pool `{}` of graph `{}`, not of pool `{pool}` of graph `{graph}`",
                        p.map_or("?", |s| s),
                        g.map_or("?", |s| s)
                    )));
                }
                checked = true;
            }
            let job = m
                .data
                .get(..8)
                .and_then(|b| b.try_into().ok())
                .map(u64::from_le_bytes);
            let count = m
                .data
                .get(8..12)
                .and_then(|b| b.try_into().ok())
                .map(u32::from_le_bytes);
            match (job, count) {
                (Some(job), Some(n)) if n as usize == pending.len() && m.data.len() == 12 => {
                    finished.push(FinishedJob {
                        job,
                        outputs: std::mem::take(&mut pending),
                    });
                }
                _ => {
                    return Err(at(&format!(
                        "a `done` record (message {}) that does not match the {} output(s) before it",
                        finished.len(),
                        pending.len()
                    )));
                }
            }
            continue;
        }
        let output = c
            .metadata
            .get(OUTPUT_KEY)
            .ok_or_else(|| at(&format!("channel `{}` is no pool output", c.topic)))?;
        let Some(info) = outputs
            .iter()
            .find(|o| o.stream.rsplit('/').next() == Some(output))
        else {
            return Err(at(&format!(
                "it holds output `{output}`, which pool `{pool}` does not have"
            )));
        };
        if c.schema_name() != info.schema.name {
            return Err(at(&format!(
                "output `{output}` carries `{}` there, but `{}` in the graph: it is another graph's journal; remove it to start afresh",
                c.schema_name(),
                info.schema.name
            )));
        }
        pending.push((
            output.clone(),
            Message {
                header: Header {
                    stream: info.stream.as_str().into(),
                    seq: u64::from(m.sequence),
                    timestamp_ns: m.log_time,
                    schema: info.schema.name.into(),
                    encoding: info.encoding.into(),
                },
                body: Bytes::clone(&m.data),
            },
        ));
    }
    if let Some(crate::read::Ending::CutShort { reason }) = reader.ending() {
        tracing::info!(journal = %path.display(), "the journal was cut short ({reason}): {} whole job(s) recovered", finished.len());
    }
    Ok(finished)
}

/// An open journal, appended to job by job.
struct McapJournal {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel of each output name.
    channels: BTreeMap<String, u16>,
    done: u16,
}

impl McapJournal {
    /// A journal written at `file`, known as `path` (it is renamed there once whole).
    fn create(
        file: &Path,
        path: &Path,
        graph: &str,
        pool: &str,
        outputs: &[StreamInfo],
    ) -> Result<McapJournal, String> {
        let at = |e: &dyn std::fmt::Display| format!("journal `{}`: {e}", file.display());
        let f = File::create(file).map_err(|e| at(&e))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("psi")
            .library(concat!("psi-record ", env!("CARGO_PKG_VERSION")))
            .use_chunks(false)
            .create(BufWriter::new(f))
            .map_err(|e| at(&e))?;
        let mut channels = BTreeMap::new();
        for o in outputs {
            let schema = if o.schema.encoding.is_empty() {
                0
            } else {
                writer
                    .add_schema(o.schema.name, o.schema.encoding, &o.schema.data)
                    .map_err(|e| at(&e))?
            };
            let name = o.stream.rsplit('/').next().unwrap_or(&o.stream).to_string();
            let mut meta = BTreeMap::new();
            meta.insert(STREAM_KEY.to_string(), o.stream.clone());
            meta.insert("psi.schema".to_string(), o.schema.name.to_string());
            meta.insert(OUTPUT_KEY.to_string(), name.clone());
            let id = writer
                .add_channel(schema, &o.key, o.encoding, &meta)
                .map_err(|e| at(&e))?;
            channels.insert(name, id);
        }
        let mut meta = BTreeMap::new();
        meta.insert(GRAPH_KEY.to_string(), graph.to_string());
        meta.insert(POOL_KEY.to_string(), pool.to_string());
        let done = writer
            .add_channel(0, DONE_TOPIC, "x-psi-raw", &meta)
            .map_err(|e| at(&e))?;
        // The header and channels reach the file now: a journal killed before its first job
        // is an empty journal, not a broken file.
        writer.flush().map_err(|e| at(&e))?;
        Ok(McapJournal {
            path: path.to_path_buf(),
            writer,
            channels,
            done,
        })
    }
}

impl JournalWriter for McapJournal {
    fn append(&mut self, job: &FinishedJob) -> Result<(), String> {
        let mut write = |channel: u16, seq: u64, time: u64, body: &[u8]| {
            self.writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: seq as u32,
                        log_time: time,
                        publish_time: time,
                    },
                    body,
                )
                .map_err(|e| e.to_string())
        };
        let mut last_time = 0;
        for (output, m) in &job.outputs {
            let Some(&channel) = self.channels.get(output) else {
                return Err(format!(
                    "job {} has output `{output}`, which the pool does not",
                    job.job
                ));
            };
            write(channel, m.header.seq, m.header.timestamp_ns, &m.body)?;
            last_time = last_time.max(m.header.timestamp_ns);
        }
        let mut done = job.job.to_le_bytes().to_vec();
        done.extend_from_slice(&(job.outputs.len() as u32).to_le_bytes());
        write(self.done, job.job, last_time, &done)?;
        self.writer.flush().map_err(|e| e.to_string())
    }

    fn describe(&self) -> String {
        format!("`{}`", self.path.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outputs() -> Vec<StreamInfo> {
        vec![StreamInfo {
            stream: "label/labels".into(),
            key: "psi/test/g/label/labels".into(),
            encoding: "x-psi-raw",
            schema: psi_dataflow::SchemaDef::none(),
        }]
    }

    fn job(id: u64, n: usize) -> FinishedJob {
        FinishedJob {
            job: id,
            outputs: (0..n)
                .map(|i| {
                    (
                        "labels".to_string(),
                        Message {
                            header: Header {
                                stream: "label/labels".into(),
                                seq: i as u64,
                                timestamp_ns: 1_000 + i as u64,
                                schema: "".into(),
                                encoding: "x-psi-raw".into(),
                            },
                            body: Bytes::from(format!("job {id} output {i}")),
                        },
                    )
                })
                .collect(),
        }
    }

    #[test]
    fn a_reopened_journal_holds_what_was_appended_and_appends_after_it() {
        let dir = tempfile::tempdir().unwrap();
        let store = McapJournalStore::new(dir.path());
        let (before, mut w) = store.open("g", "label", &outputs()).unwrap();
        assert!(before.is_empty());
        let jobs = [job(3, 2), job(0, 0), job(1, 1)];
        for j in &jobs {
            w.append(j).unwrap();
        }
        // A killed coordinator never finishes the file.
        std::mem::forget(w);
        let (again, mut w) = store.open("g", "label", &outputs()).unwrap();
        assert_eq!(again, jobs);
        w.append(&job(2, 1)).unwrap();
        drop(w);
        let (all, _) = store.open("g", "label", &outputs()).unwrap();
        assert_eq!(all.len(), 4);
        assert_eq!(all[3], job(2, 1));
    }

    #[test]
    fn a_journal_cut_mid_job_keeps_the_whole_jobs_before() {
        let dir = tempfile::tempdir().unwrap();
        let store = McapJournalStore::new(dir.path());
        let (_, mut w) = store.open("g", "label", &outputs()).unwrap();
        w.append(&job(0, 2)).unwrap();
        let whole = std::fs::metadata(store.path("g", "label")).unwrap().len();
        w.append(&job(1, 2)).unwrap();
        std::mem::forget(w);
        let path = store.path("g", "label");
        let bytes = std::fs::read(&path).unwrap();
        // Every cut within the second job leaves the first, and only it.
        for cut in (whole as usize..bytes.len()).step_by(7) {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let jobs = read(&path, "g", "label", &outputs()).unwrap();
            assert_eq!(jobs, vec![job(0, 2)], "cut at {cut}");
        }
    }

    #[test]
    fn another_pools_journal_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let store = McapJournalStore::new(dir.path());
        let (_, mut w) = store.open("g", "label", &outputs()).unwrap();
        w.append(&job(0, 1)).unwrap();
        drop(w);
        let path = store.path("g", "label");
        let e = read(&path, "g", "other", &outputs()).unwrap_err();
        assert!(
            e.contains(&path.display().to_string()) && e.contains("pool `label`"),
            "{e}"
        );
        std::fs::write(&path, b"not an mcap file").unwrap();
        let Err(e) = store.open("g", "label", &outputs()) else {
            panic!("a file that is no MCAP opened as a journal");
        };
        assert!(e.contains(&path.display().to_string()), "{e}");
    }
}
