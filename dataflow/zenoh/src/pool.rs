//! Work pools over zenoh: jobs are leased, not pushed.
//!
//! A pool node (`workers: N > 1`, or `pool: true`) whose single input comes from another
//! machine is a *distributed pool*: every process started with `--machine <its machine>` runs N workers
//! for it, and processes may join or leave at any time.
//!
//! * The **coordinator** lives in the process of the pool's upstream producer. Each message of
//!   the upstream stream becomes a job (id = its sequence number). It answers job requests on
//!   the queryable `<base>/_psi/jobs/<pool>`, leasing one job per request with a deadline.
//! * A **worker process** pulls jobs into its pool's input queue only when the queue has room,
//!   runs them, and reports on `<base>/_psi/results/<pool>/<zid>`: each output (tagged with
//!   its job), then `done` for the job, and `finished` after its instances' `on_finish`.
//! * Only a worker process that holds a live liveliness token
//!   (`<base>/_psi/worker/<pool>/<zid>`, a well-formed id) is leased a job; any other query on
//!   the job key (a zenoh client's `get` on `**`) is answered "wait" and counted, and can
//!   neither hold a job nor keep the pool from ending.
//! * Every lease has an **attempt** number, sent with the job and echoed with its outputs and
//!   `done`: results are accepted only for a job's current lease, so a worker whose lease was
//!   re-issued (it expired, or its link dropped and came back) can neither lose the job's
//!   outputs nor have them counted twice. A lease that expires, or whose worker's token
//!   disappears, goes back to the queue. Results from unknown workers or stale leases are
//!   dropped and counted: every job's outputs are delivered exactly once however many workers
//!   die.
//! * Every job carries the coordinator's **incarnation** (a random id per process start), and
//!   results count only with it: a worker still at a job of a dead coordinator cannot have it
//!   counted by the restarted one.
//! * A coordinator given a **journal** appends each finished job to it before publishing its
//!   outputs; restarted, it publishes the journaled outputs again with their sequence numbers,
//!   skips those jobs when the upstream sends them again and leases only the rest.
//! * The coordinator publishes the pool's outputs itself, under the pool's keys, with one
//!   gap-free sequence and fresh timestamps in the order they leave the pool, in job order if
//!   the node says `ordered: true` (else completion order). When the upstream has ended,
//!   every job is done and every live worker process has finished, it ends the pool's
//!   outputs; a worker that has not finished `shutdown` after the last job (a hung process)
//!   is named and left behind.

use std::cell::Cell;
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use super::{RemoteSink, err};
use crate::incarnation::Producer;
use crate::journal::{FinishedJob, JournalWriter};
use crate::message::{Bytes, Header, Message};
use crate::operator::Publisher;
use crate::operator::SendError;
use crate::transport::{DistributedPool, TransportError};

const KIND_OUTPUT: u8 = 0;
const KIND_DONE: u8 = 1;
const KIND_FINISHED: u8 = 2;
/// The job id of outputs sent from `on_finish` (no job).
const NO_JOB: u64 = u64::MAX;

/// Reply attachments of the job queryable besides a job: `JOB` + attempt (u32 LE) +
/// coordinator incarnation (u64 LE) + header.
const REPLY_WAIT: &[u8] = b"WAIT";
const REPLY_END: &[u8] = b"END";
const REPLY_JOB: &[u8] = b"JOB";

/// The most jobs one query leases.
const MAX_JOBS_PER_QUERY: usize = 64;

/// A job's lease as a worker holds it: the lease's attempt and the coordinator's incarnation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Lease {
    pub attempt: u32,
    pub incarnation: u64,
}

thread_local! {
    /// The job (and its lease) the current thread's operator is handling (set around
    /// `on_message`).
    static CURRENT_JOB: Cell<(u64, Lease)> = const { Cell::new((NO_JOB, Lease { attempt: 0, incarnation: 0 })) };
}

pub(super) fn set_current_job(job: u64, lease: Lease) {
    CURRENT_JOB.with(|c| c.set((job, lease)));
}

fn current_job() -> (u64, Lease) {
    CURRENT_JOB.with(|c| c.get())
}

/// A result's tag after its kind byte: job, attempt, incarnation.
fn tag(job: u64, lease: Lease) -> [u8; 20] {
    let mut t = [0u8; 20];
    t[..8].copy_from_slice(&job.to_le_bytes());
    t[8..12].copy_from_slice(&lease.attempt.to_le_bytes());
    t[12..].copy_from_slice(&lease.incarnation.to_le_bytes());
    t
}

/// A worker id as the coordinator accepts it: zenoh's session id, in hex (1 to 64 ASCII
/// alphanumerics). Anything else is a stray client's, never a worker's.
pub(super) fn valid_worker_id(id: &str) -> bool {
    (1..=64).contains(&id.len()) && id.bytes().all(|b| b.is_ascii_alphanumeric())
}

/// A result's attachment after its kind byte: the job and its lease, and what follows.
fn job_and_lease(rest: &[u8]) -> Option<(u64, Lease, &[u8])> {
    let job = u64::from_le_bytes(rest.get(..8)?.try_into().ok()?);
    let attempt = u32::from_le_bytes(rest.get(8..12)?.try_into().ok()?);
    let incarnation = u64::from_le_bytes(rest.get(12..20)?.try_into().ok()?);
    Some((
        job,
        Lease {
            attempt,
            incarnation,
        },
        &rest[20..],
    ))
}

/// Keys of one pool.
#[derive(Clone, Debug)]
pub(super) struct PoolKeys {
    pub jobs: String,
    pub results: String,
    pub workers: String,
}

impl PoolKeys {
    pub fn new(base: &str, pool: &str) -> PoolKeys {
        PoolKeys {
            jobs: format!("{base}/_psi/jobs/{pool}"),
            results: format!("{base}/_psi/results/{pool}"),
            workers: format!("{base}/_psi/worker/{pool}"),
        }
    }
}

struct Job {
    msg: Message,
    /// The worker holding the job, and until when.
    lease: Option<(String, Instant)>,
    /// The current (or last) lease's number: 1 for the first.
    attempt: u32,
}

#[derive(Default)]
struct WorkerState {
    finished: bool,
    jobs_done: u64,
}

#[derive(Default)]
struct State {
    pending: VecDeque<u64>,
    jobs: BTreeMap<u64, Job>,
    /// Outputs received for (job, worker) before that job's `done`.
    partial: HashMap<(u64, String), Vec<(String, Header, Bytes)>>,
    /// Completed jobs' outputs waiting for their turn (ordered pools).
    completed: BTreeMap<u64, Vec<(String, Header, Bytes)>>,
    /// The next job to emit, for ordered pools.
    next_emit: u64,
    upstream_ended: bool,
    workers: HashMap<String, WorkerState>,
    /// Worker processes seen at some point, with their job counts (kept after they leave).
    history: BTreeMap<String, u64>,
    ended: bool,
    /// Job queries from clients that are no live worker (answered "wait").
    stray_queries: u64,
    /// Results from unknown workers, for jobs not leased to them, or for a stale lease.
    stray_results: u64,
    /// When the last job was done with the upstream ended (the shutdown's start).
    drained_at: Option<Instant>,
    /// When the first job was leased (the pool's throughput is measured from here).
    first_lease_at: Option<Instant>,
    /// Jobs done.
    done: u64,
    /// Jobs a journal says were finished before this coordinator started: never leased.
    resumed: HashSet<u64>,
    /// Those jobs, to publish again once the consumers are there.
    replay: Vec<FinishedJob>,
    journal: Option<Box<dyn JournalWriter>>,
}

/// The coordinator of one pool, in its upstream producer's process.
pub(super) struct Coordinator {
    pool: String,
    ordered: bool,
    /// Who publishes the outputs, in their headers and ends.
    producer: Producer,
    lease: Duration,
    max_outstanding: usize,
    state: Mutex<State>,
    room: Condvar,
    /// The pool's outputs, published here: (output name, publisher, sequence).
    outputs: Vec<(String, zenoh::pubsub::Publisher<'static>, AtomicU64)>,
    handles: Mutex<Vec<Box<dyn std::any::Any + Send + Sync>>>,
    failure: Arc<Mutex<Option<TransportError>>>,
}

impl Coordinator {
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        session: &zenoh::Session,
        keys: PoolKeys,
        pool: &str,
        outputs: Vec<(String, String)>,
        ordered: bool,
        lease: Duration,
        max_outstanding: usize,
        failure: Arc<Mutex<Option<TransportError>>>,
        incarnation: u64,
        journal: Option<(Vec<FinishedJob>, Box<dyn JournalWriter>)>,
    ) -> Result<Arc<Coordinator>, TransportError> {
        let mut pubs = Vec::new();
        for (name, key) in outputs {
            let p = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(|e| err(format!("cannot publish `{key}`: {e}")))?;
            pubs.push((name, p, AtomicU64::new(0)));
        }
        let mut state = State::default();
        // Outputs in completion order can be sent again the same way only from a journal.
        let replayable = ordered || journal.is_some();
        if let Some((finished, writer)) = journal {
            state.resumed = finished.iter().map(|j| j.job).collect();
            if !finished.is_empty() {
                tracing::info!(pool, jobs = finished.len(), journal = %writer.describe(), "resuming: these jobs were finished before the restart and are not run again");
            }
            state.replay = finished;
            state.journal = Some(writer);
        }
        let c = Arc::new(Coordinator {
            pool: pool.to_string(),
            ordered,
            producer: Producer {
                incarnation,
                replayable,
            },
            lease,
            max_outstanding: max_outstanding.max(1),
            state: Mutex::new(state),
            room: Condvar::new(),
            outputs: pubs,
            handles: Mutex::new(Vec::new()),
            failure,
        });

        let me = c.clone();
        let jobs_key = keys.jobs.clone();
        let q = session
            .declare_queryable(keys.jobs.clone())
            .callback(move |query| {
                let worker = query
                    .attachment()
                    .map(|a| String::from_utf8_lossy(&a.to_bytes()).into_owned())
                    .unwrap_or_default();
                // How many jobs the worker has room for (u32 LE in the query's payload; at
                // most MAX_JOBS_PER_QUERY): one query leases that many, so a link's round trip
                // is paid once for them all.
                let want = query
                    .payload()
                    .and_then(|p| <[u8; 4]>::try_from(p.to_bytes().as_ref()).ok())
                    .map(|b| (u32::from_le_bytes(b) as usize).clamp(1, MAX_JOBS_PER_QUERY))
                    .unwrap_or(1);
                for (payload, attachment) in me.lease_next(&worker, want) {
                    if let Err(e) = query
                        .reply(jobs_key.clone(), payload)
                        .attachment(attachment)
                        .wait()
                    {
                        tracing::warn!("cannot answer a job request: {e}");
                    }
                }
            })
            .wait()
            .map_err(|e| err(format!("cannot serve jobs on `{}`: {e}", keys.jobs)))?;

        let me = c.clone();
        let results = session
            .declare_subscriber(format!("{}/*", keys.results))
            .callback(move |sample| {
                if sample.kind() != SampleKind::Put {
                    return;
                }
                let worker = sample
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .unwrap_or("")
                    .to_string();
                let Some(att) = sample.attachment().map(|a| a.to_bytes().into_owned()) else {
                    return;
                };
                me.on_result(
                    &worker,
                    &att,
                    Bytes::from(sample.payload().to_bytes().into_owned()),
                );
            })
            .wait()
            .map_err(|e| err(format!("cannot read results on `{}`: {e}", keys.results)))?;

        let me = c.clone();
        let members = session
            .liveliness()
            .declare_subscriber(format!("{}/*", keys.workers))
            .history(true)
            .callback(move |s| {
                let worker = s
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .unwrap_or("")
                    .to_string();
                me.on_member(&worker, s.kind() == SampleKind::Put);
            })
            .wait()
            .map_err(|e| err(format!("cannot watch workers on `{}`: {e}", keys.workers)))?;
        {
            let mut h = c.handles.lock().unwrap_or_else(|p| p.into_inner());
            h.push(Box::new(q));
            h.push(Box::new(results));
            h.push(Box::new(members));
        }
        Ok(c)
    }

    /// Publish the jobs a journal holds again (once, when the pool's consumers are there).
    pub fn replay_journal(&self) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let replay = std::mem::take(&mut st.replay);
        for job in replay {
            let outputs = job
                .outputs
                .into_iter()
                .map(|(o, m)| (o, m.header, m.body))
                .collect();
            if self.ordered {
                st.completed.insert(job.job, outputs);
                self.emit_in_order(&mut st);
            } else {
                self.emit(outputs);
            }
        }
        self.check_end(&mut st);
    }

    /// A new job from the upstream stream; waits while too many are outstanding.
    pub fn push(&self, msg: &Message, give_up: &AtomicBool) -> Result<(), SendError> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if st.resumed.contains(&msg.header.seq) {
            return Ok(()); // finished before a restart: its outputs are in the journal
        }
        while st.jobs.len() >= self.max_outstanding {
            if give_up.load(Ordering::Relaxed) {
                return Err(SendError::Stopped);
            }
            st = self
                .room
                .wait_timeout(st, Duration::from_millis(20))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        let id = msg.header.seq;
        st.jobs.insert(
            id,
            Job {
                msg: msg.clone(),
                lease: None,
                attempt: 0,
            },
        );
        st.pending.push_back(id);
        Ok(())
    }

    /// The upstream stream has ended.
    pub fn upstream_finished(&self) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.upstream_ended = true;
        self.check_end(&mut st);
    }

    /// Whether any worker process is connected now.
    pub fn has_workers(&self) -> bool {
        !self
            .state
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .workers
            .is_empty()
    }

    pub fn is_ended(&self) -> bool {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).ended
    }

    /// Jobs done per worker process.
    pub fn job_counts(&self) -> BTreeMap<String, u64> {
        self.state
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .history
            .clone()
    }

    /// End the pool if its last job was done more than `deadline` ago and only workers that
    /// never said `finished` hold it open (hung processes): they are named in a warning.
    pub fn end_after(&self, deadline: Duration) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let Some(at) = st.drained_at else { return };
        if st.ended || at.elapsed() < deadline {
            return;
        }
        let hung: Vec<String> = st
            .workers
            .iter()
            .filter(|(_, w)| !w.finished)
            .map(|(id, _)| id.clone())
            .collect();
        tracing::warn!(pool = %self.pool, workers = ?hung, "every job is done, but these worker processes did not finish within {:.0} s; ending the pool without them", deadline.as_secs_f64());
        for id in hung {
            st.workers.remove(&id);
        }
        self.check_end(&mut st);
    }

    /// Lease up to `want` jobs to `worker`: one reply per job, or a single "wait" / "end".
    fn lease_next(&self, worker: &str, want: usize) -> Vec<(Bytes, Vec<u8>)> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let st = &mut *st;
        // Only a live worker process gets a job: a stray `get` (no id, a malformed one, or one
        // whose liveliness token is not there) is told to wait, and counted.
        if !valid_worker_id(worker) || !st.workers.contains_key(worker) {
            st.stray_queries += 1;
            return vec![(Bytes::new(), REPLY_WAIT.to_vec())];
        }
        // Expired leases go back to the front of the queue.
        let now = Instant::now();
        let expired: Vec<u64> = st
            .jobs
            .iter()
            .filter(|(_, j)| j.lease.as_ref().is_some_and(|(_, d)| *d < now))
            .map(|(id, _)| *id)
            .collect();
        for id in expired.into_iter().rev() {
            if let Some(j) = st.jobs.get_mut(&id) {
                tracing::warn!(pool = %self.pool, job = id, "lease expired; handing the job to another worker");
                j.lease = None;
            }
            st.pending.push_front(id);
        }
        let mut leased = Vec::new();
        while leased.len() < want {
            let Some(id) = st.pending.pop_front() else {
                break;
            };
            if let Some(job) = st.jobs.get_mut(&id)
                && job.lease.is_none()
            {
                // The upstream's publisher wrote this header already: it fits the format.
                let Ok(header) = (Message {
                    header: job.msg.header.clone(),
                    body: Bytes::new(),
                })
                .to_wire() else {
                    continue;
                };
                job.lease = Some((worker.to_string(), now + self.lease));
                job.attempt += 1;
                let mut att = REPLY_JOB.to_vec();
                att.extend_from_slice(&job.attempt.to_le_bytes());
                att.extend_from_slice(&self.producer.incarnation.to_le_bytes());
                att.extend_from_slice(&header);
                leased.push((job.msg.body.clone(), att));
            }
        }
        if !leased.is_empty() {
            st.first_lease_at.get_or_insert(now);
            return leased;
        }
        if st.upstream_ended && st.jobs.is_empty() {
            vec![(Bytes::new(), REPLY_END.to_vec())]
        } else {
            vec![(Bytes::new(), REPLY_WAIT.to_vec())]
        }
    }

    /// Whether `worker` holds `job`'s current lease of this coordinator.
    fn holds(&self, st: &State, job: u64, worker: &str, lease: Lease) -> bool {
        lease.incarnation == self.producer.incarnation
            && st.jobs.get(&job).is_some_and(|j| {
                j.attempt == lease.attempt && j.lease.as_ref().is_some_and(|(w, _)| w == worker)
            })
    }

    fn on_result(&self, worker: &str, att: &[u8], body: Bytes) {
        let Some((&kind, rest)) = att.split_first() else {
            return;
        };
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if !valid_worker_id(worker) || !st.workers.contains_key(worker) {
            st.stray_results += 1;
            return;
        }
        match kind {
            KIND_OUTPUT => {
                let Some((job, lease, wire)) = job_and_lease(rest) else {
                    st.stray_results += 1;
                    return;
                };
                if job != NO_JOB && !self.holds(&st, job, worker, lease) {
                    st.stray_results += 1;
                    return;
                }
                match Message::from_wire(Bytes::copy_from_slice(wire)) {
                    Ok(m) => {
                        let output = m.header.stream.rsplit('/').next().unwrap_or("").to_string();
                        st.partial
                            .entry((job, worker.to_string()))
                            .or_default()
                            .push((output, m.header, body));
                    }
                    Err(e) => {
                        let mut f = self.failure.lock().unwrap_or_else(|p| p.into_inner());
                        f.get_or_insert_with(|| {
                            err(format!(
                                "pool `{}`: corrupt result from worker {worker}: {e}",
                                self.pool
                            ))
                        });
                    }
                }
            }
            KIND_DONE => {
                let Some((job, lease, _)) = job_and_lease(rest) else {
                    st.stray_results += 1;
                    return;
                };
                if !self.holds(&st, job, worker, lease) {
                    // Done by another worker already, re-issued since, or no lease of this
                    // coordinator at all (a forged `done` must not take the real worker's
                    // outputs with it): dropped; the current lease's will count.
                    st.stray_results += 1;
                    return;
                }
                let outputs = st
                    .partial
                    .remove(&(job, worker.to_string()))
                    .unwrap_or_default();
                st.jobs.remove(&job);
                st.done += 1;
                st.partial.retain(|(j, _), _| *j != job);
                if let Some(w) = st.workers.get_mut(worker) {
                    w.jobs_done += 1;
                }
                *st.history.entry(worker.to_string()).or_default() += 1;
                // Journaled before it is published: whatever a consumer has, a restarted
                // coordinator has too.
                if let Some(journal) = st.journal.as_mut() {
                    let finished = FinishedJob {
                        job,
                        outputs: outputs
                            .iter()
                            .map(|(o, h, b)| {
                                (
                                    o.clone(),
                                    Message {
                                        header: h.clone(),
                                        body: b.clone(),
                                    },
                                )
                            })
                            .collect(),
                    };
                    if let Err(e) = journal.append(&finished) {
                        let mut f = self.failure.lock().unwrap_or_else(|p| p.into_inner());
                        f.get_or_insert_with(|| {
                            err(format!(
                                "pool `{}`: cannot journal job {job} to {}: {e}",
                                self.pool,
                                journal.describe()
                            ))
                        });
                    }
                }
                if self.ordered {
                    st.completed.insert(job, outputs);
                    self.emit_in_order(&mut st);
                } else {
                    self.emit(outputs);
                }
                self.room.notify_all();
                self.check_end(&mut st);
            }
            KIND_FINISHED => {
                let outputs = st
                    .partial
                    .remove(&(NO_JOB, worker.to_string()))
                    .unwrap_or_default();
                self.emit(outputs);
                if let Some(w) = st.workers.get_mut(worker) {
                    w.finished = true;
                }
                self.check_end(&mut st);
            }
            _ => st.stray_results += 1,
        }
    }

    fn on_member(&self, worker: &str, alive: bool) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if !valid_worker_id(worker) {
            st.stray_results += 1;
            return;
        }
        if alive {
            st.workers.entry(worker.to_string()).or_default();
            st.history.entry(worker.to_string()).or_default();
            return;
        }
        // A worker process left or died: its leases go back to the queue at once.
        if let Some(w) = st.workers.remove(worker)
            && !w.finished
        {
            tracing::warn!(pool = %self.pool, %worker, "a worker process left; re-issuing its jobs");
        }
        let orphaned: Vec<u64> = st
            .jobs
            .iter()
            .filter(|(_, j)| j.lease.as_ref().is_some_and(|(w, _)| w == worker))
            .map(|(id, _)| *id)
            .collect();
        for id in orphaned.into_iter().rev() {
            if let Some(j) = st.jobs.get_mut(&id) {
                j.lease = None;
            }
            st.pending.push_front(id);
        }
        st.partial.retain(|(_, w), _| w != worker);
        self.check_end(&mut st);
    }

    /// Completed ordered jobs, emitted while the next one in sequence is there. Job ids are
    /// the upstream's sequence numbers: gap-free from 0.
    fn emit_in_order(&self, st: &mut State) {
        while let Some(outputs) = st.completed.remove(&st.next_emit) {
            self.emit(outputs);
            st.next_emit += 1;
        }
    }

    fn emit(&self, outputs: Vec<(String, Header, Bytes)>) {
        for (output, header, body) in outputs {
            let Some((_, publisher, seq)) = self.outputs.iter().find(|(n, _, _)| *n == output)
            else {
                continue;
            };
            // Numbered and stamped as they leave the pool (under the state lock): gap-free and
            // in order, with log times that never go backwards.
            let header = Header {
                seq: seq.fetch_add(1, Ordering::Relaxed),
                timestamp_ns: crate::message::now_ns().max(header.timestamp_ns),
                ..header
            };
            let att = Message {
                header,
                body: Bytes::new(),
            }
            .to_wire_with_extension(&self.producer.encode());
            let sent = match att {
                Ok(att) => publisher
                    .put(body)
                    .attachment(att)
                    .wait()
                    .map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            };
            if let Err(e) = sent {
                let mut f = self.failure.lock().unwrap_or_else(|p| p.into_inner());
                f.get_or_insert_with(|| {
                    err(format!(
                        "pool `{}`: cannot publish `{output}`: {e}",
                        self.pool
                    ))
                });
            }
        }
    }

    fn check_end(&self, st: &mut State) {
        if st.ended || !st.upstream_ended || !st.jobs.is_empty() {
            return;
        }
        if st.drained_at.is_none() {
            st.drained_at = Some(Instant::now());
            if let Some(t) = st.first_lease_at {
                let s = t.elapsed().as_secs_f64();
                tracing::info!(pool = %self.pool, jobs = st.done, seconds = s, "the last job is done: {} jobs in {s:.3} s from the first lease, {:.1} jobs/s", st.done, st.done as f64 / s.max(1e-9));
            }
        }
        if st.workers.values().any(|w| !w.finished) {
            return;
        }
        st.ended = true;
        for (output, publisher, seq) in &self.outputs {
            // The pool's outputs are numbered 0.. as they leave it: `seq` of them were sent.
            let sent = seq.load(Ordering::Relaxed);
            let end = crate::eos::End {
                sent,
                last_seq: sent.checked_sub(1),
                incarnation: Some(self.producer.incarnation),
            };
            if let Err(e) = publisher.delete().attachment(end.encode()).wait() {
                tracing::warn!("pool `{}`: cannot end `{output}`: {e}", self.pool);
            }
        }
        let counts: Vec<String> = st
            .history
            .iter()
            .map(|(w, n)| format!("{}…: {n}", w.get(..8).unwrap_or(w)))
            .collect();
        tracing::info!(pool = %self.pool, "all jobs done; jobs per worker process: {}", counts.join(", "));
        if st.stray_queries + st.stray_results > 0 {
            tracing::info!(pool = %self.pool, "ignored {} job queries from clients that are no live worker and {} results from unknown workers or stale leases", st.stray_queries, st.stray_results);
        }
    }
}

/// The upstream's publisher when a remote pool reads the stream: jobs go to the coordinator,
/// everything else as usual.
pub(super) struct CoordinatedPublisher {
    pub inner: Arc<dyn Publisher>,
    pub coordinators: Vec<Arc<Coordinator>>,
}

impl Publisher for CoordinatedPublisher {
    fn publish(&self, msg: &Message, give_up: &AtomicBool) -> Result<(), SendError> {
        self.inner.publish(msg, give_up)?;
        for c in &self.coordinators {
            c.push(msg, give_up)?;
        }
        Ok(())
    }

    fn finish(&self) {
        self.inner.finish();
        for c in &self.coordinators {
            c.upstream_finished();
        }
    }
}

/// Pull jobs for a local pool input until the coordinator says the stream has ended.
#[allow(clippy::too_many_arguments)]
pub(super) fn spawn_puller(
    session: zenoh::Session,
    keys: PoolKeys,
    zid: String,
    attempts: Attempts,
    sink: RemoteSink,
    on_end: Box<dyn FnOnce() + Send>,
    patience: Duration,
    on_fail: Box<dyn FnOnce(String) + Send>,
    coordinator: String,
) -> Result<(), TransportError> {
    let pool = keys.jobs.rsplit('/').next().unwrap_or("").to_string();
    std::thread::Builder::new()
        .name(format!("psi-jobs:{pool}"))
        .spawn(move || {
            let never = AtomicBool::new(false);
            let mut idle = Duration::from_millis(1);
            // When a coordinator last answered: a pool whose coordinator never appears (or is
            // gone without ending the pool) fails after `patience` instead of asking forever.
            let mut last_answer = std::time::Instant::now();
            loop {
                if last_answer.elapsed() > patience {
                    on_fail(format!(
                        "work pool `{pool}`: its coordinator ({coordinator}) has not answered for {:.0} s (it runs in the process of the pool's upstream: is that machine started with the same graph?)",
                        patience.as_secs_f64()
                    ));
                    break;
                }
                // The sink is taken away if the coordinator's process vanished.
                if sink.lock().unwrap_or_else(|p| p.into_inner()).is_none() {
                    break;
                }
                // Ask for as many jobs as the pool's queue has room for (jobs are pulled only
                // when a worker will soon be free; a full queue waits here, not on the link).
                let room = match sink.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
                    Some(s) => s.room(),
                    None => break,
                };
                if room == 0 {
                    last_answer = std::time::Instant::now();
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
                let want = room.min(MAX_JOBS_PER_QUERY) as u32;
                let replies = match session
                    .get(keys.jobs.clone())
                    .attachment(zid.clone())
                    .payload(want.to_le_bytes().to_vec())
                    // Every reply is a different job under the same key: zenoh's default
                    // consolidation would keep only the last.
                    .consolidation(zenoh::query::ConsolidationMode::None)
                    .timeout(Duration::from_secs(2))
                    .wait()
                {
                    Ok(r) => r,
                    Err(_) => {
                        std::thread::sleep(Duration::from_millis(100));
                        continue;
                    }
                };
                let mut got = Vec::new();
                while let Ok(r) = replies.recv() {
                    if let Ok(s) = r.result() {
                        last_answer = std::time::Instant::now();
                        let att = s.attachment().map(|a| a.to_bytes().into_owned()).unwrap_or_default();
                        got.push((att, Bytes::from(s.payload().to_bytes().into_owned())));
                    }
                }
                if got.iter().any(|(att, _)| att == REPLY_END) {
                    break;
                }
                let mut jobs = 0;
                for (att, body) in got {
                    let at = REPLY_JOB.len();
                    if !(att.starts_with(REPLY_JOB) && att.len() >= at + 12) {
                        continue;
                    }
                    let lease = Lease {
                        attempt: u32::from_le_bytes([att[at], att[at + 1], att[at + 2], att[at + 3]]),
                        incarnation: u64::from_le_bytes(att[at + 4..at + 12].try_into().unwrap_or_default()),
                    };
                    match Message::from_wire(Bytes::copy_from_slice(&att[at + 12..])) {
                        Ok(mut msg) => {
                            msg.body = body;
                            attempts.lock().unwrap_or_else(|p| p.into_inner()).insert(msg.header.seq, lease);
                            jobs += 1;
                            let guard = sink.lock().unwrap_or_else(|p| p.into_inner());
                            match guard.as_ref() {
                                Some(s) => {
                                    let _ = s.push(msg, &never);
                                }
                                None => break,
                            }
                        }
                        Err(e) => tracing::warn!("ignoring a malformed job: {e}"),
                    }
                }
                if jobs > 0 {
                    idle = Duration::from_millis(1);
                } else {
                    // Nothing to do yet (or no coordinator answered): back off, bounded.
                    std::thread::sleep(idle);
                    idle = (idle * 2).min(Duration::from_millis(10));
                }
            }
            sink.lock().unwrap_or_else(|p| p.into_inner()).take();
            on_end();
        })
        .map(|_| ())
        .map_err(|e| err(format!("cannot start a job puller: {e}")))
}

/// A pool's output in a worker process: results go to the coordinator, tagged with their job.
pub(super) struct ResultPublisher {
    pub publisher: Arc<zenoh::pubsub::Publisher<'static>>,
    pub finished_sent: Arc<AtomicBool>,
    pub key: String,
}

impl Publisher for ResultPublisher {
    fn publish(&self, msg: &Message, _give_up: &AtomicBool) -> Result<(), SendError> {
        let (job, lease) = current_job();
        let mut att = vec![KIND_OUTPUT];
        att.extend_from_slice(&tag(job, lease));
        let header = Message {
            header: msg.header.clone(),
            body: Bytes::new(),
        }
        .to_wire()
        .map_err(|e| SendError::Transport {
            stream: self.key.clone(),
            reason: e.to_string(),
        })?;
        att.extend_from_slice(&header);
        self.publisher
            .put(msg.body.clone())
            .attachment(att)
            .wait()
            .map_err(|e| SendError::Transport {
                stream: self.key.clone(),
                reason: e.to_string(),
            })
    }

    fn finish(&self) {
        send_finished(&self.publisher, &self.finished_sent);
    }
}

/// The worker-process end of a distributed pool, as the runtime sees it: ties the sends of
/// the thread handling a leased job to that job, and reports the job done.
pub(super) struct LeasedJobs {
    results: Arc<zenoh::pubsub::Publisher<'static>>,
    attempts: Attempts,
}

/// The lease of each job a worker process pulled, by job id: the puller writes it, the first
/// instance to begin the job takes it and tags its results with it (a second copy of the job
/// in the queue, from an expired lease or a dead coordinator, finds none: its results are
/// tagged with no lease and dropped).
pub(super) type Attempts = Arc<Mutex<HashMap<u64, Lease>>>;

impl LeasedJobs {
    pub fn new(results: Arc<zenoh::pubsub::Publisher<'static>>, attempts: Attempts) -> LeasedJobs {
        LeasedJobs { results, attempts }
    }
}

impl DistributedPool for LeasedJobs {
    fn job_begin(&self, header: &Header) {
        let lease = self
            .attempts
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&header.seq)
            .unwrap_or_default();
        set_current_job(header.seq, lease);
    }

    fn job_done(&self, header: &Header) {
        let (job, lease) = current_job();
        if job == header.seq {
            send_done(&self.results, job, lease);
        }
        set_current_job(NO_JOB, Lease::default());
    }
}

pub(super) fn send_done(publisher: &zenoh::pubsub::Publisher<'static>, job: u64, lease: Lease) {
    let mut att = vec![KIND_DONE];
    att.extend_from_slice(&tag(job, lease));
    if let Err(e) = publisher.put(Vec::<u8>::new()).attachment(att).wait() {
        tracing::warn!("cannot report job {job} done: {e}");
    }
}

pub(super) fn send_finished(publisher: &zenoh::pubsub::Publisher<'static>, sent: &AtomicBool) {
    if !sent.swap(true, Ordering::SeqCst)
        && let Err(e) = publisher
            .put(Vec::<u8>::new())
            .attachment(vec![KIND_FINISHED])
            .wait()
    {
        tracing::warn!("cannot report the pool finished: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_session_id_is_a_worker_id() {
        assert!(valid_worker_id("b97a567f35aa008b30bb8c56221242bd"));
        for stray in ["", "é", "a/b", "a b", &"f".repeat(65), "émoji-😀-id"] {
            assert!(!valid_worker_id(stray), "{stray:?}");
        }
    }

    #[test]
    fn a_result_tag_is_read_without_panicking_on_short_input() {
        let lease = Lease {
            attempt: 3,
            incarnation: 99,
        };
        let mut t = tag(7, lease).to_vec();
        t.extend_from_slice(b"rest");
        assert_eq!(job_and_lease(&t), Some((7, lease, &b"rest"[..])));
        for n in 0..20 {
            assert_eq!(job_and_lease(&t[..n]), None);
        }
    }
}
