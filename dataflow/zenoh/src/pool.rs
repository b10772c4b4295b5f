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
//! * A lease that expires, or whose worker's liveliness token (`<base>/_psi/worker/<pool>/<zid>`)
//!   disappears, goes back to the queue. The first `done` for a job wins; later results for it
//!   are dropped: every job's outputs are delivered exactly once however many workers die.
//! * The coordinator publishes the pool's outputs itself, under the pool's keys, with one
//!   gap-free sequence, in job order if the node says `ordered: true` (else completion order).
//!   When the upstream has ended, every job is done and every live worker process has
//!   finished, it ends the pool's outputs.

use std::cell::Cell;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use super::{RemoteSink, err};
use crate::message::{Bytes, Header, Message};
use crate::operator::Publisher;
use crate::operator::SendError;
use crate::transport::{DistributedPool, TransportError};

const KIND_OUTPUT: u8 = 0;
const KIND_DONE: u8 = 1;
const KIND_FINISHED: u8 = 2;
/// The job id of outputs sent from `on_finish` (no job).
const NO_JOB: u64 = u64::MAX;

/// Reply attachments of the job queryable besides a job's header.
const REPLY_WAIT: &[u8] = b"WAIT";
const REPLY_END: &[u8] = b"END";

thread_local! {
    /// The job the current thread's operator is handling (set around `on_message`).
    static CURRENT_JOB: Cell<u64> = const { Cell::new(NO_JOB) };
}

pub(super) fn set_current_job(job: u64) {
    CURRENT_JOB.with(|c| c.set(job));
}

fn current_job() -> u64 {
    CURRENT_JOB.with(|c| c.get())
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
    lease: Option<(String, Instant)>,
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
}

/// The coordinator of one pool, in its upstream producer's process.
pub(super) struct Coordinator {
    pool: String,
    ordered: bool,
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
        let c = Arc::new(Coordinator {
            pool: pool.to_string(),
            ordered,
            lease,
            max_outstanding: max_outstanding.max(1),
            state: Mutex::new(State::default()),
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
                let (payload, attachment) = me.lease_next(&worker);
                if let Err(e) = query
                    .reply(jobs_key.clone(), payload)
                    .attachment(attachment)
                    .wait()
                {
                    tracing::warn!("cannot answer a job request: {e}");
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

    /// A new job from the upstream stream; waits while too many are outstanding.
    pub fn push(&self, msg: &Message, give_up: &AtomicBool) -> Result<(), SendError> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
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

    fn lease_next(&self, worker: &str) -> (Bytes, Vec<u8>) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.workers.entry(worker.to_string()).or_default();
        st.history.entry(worker.to_string()).or_default();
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
        while let Some(id) = st.pending.pop_front() {
            if let Some(job) = st.jobs.get_mut(&id)
                && job.lease.is_none()
            {
                job.lease = Some((worker.to_string(), now + self.lease));
                let header = Message {
                    header: job.msg.header.clone(),
                    body: Bytes::new(),
                }
                .to_wire();
                return (job.msg.body.clone(), header);
            }
        }
        if st.upstream_ended && st.jobs.is_empty() {
            (Bytes::new(), REPLY_END.to_vec())
        } else {
            (Bytes::new(), REPLY_WAIT.to_vec())
        }
    }

    fn on_result(&self, worker: &str, att: &[u8], body: Bytes) {
        let Some((&kind, rest)) = att.split_first() else {
            return;
        };
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        match kind {
            KIND_OUTPUT if rest.len() >= 8 => {
                let job = u64::from_le_bytes(rest[..8].try_into().unwrap_or([0; 8]));
                match Message::from_wire(Bytes::copy_from_slice(&rest[8..])) {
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
            KIND_DONE if rest.len() >= 8 => {
                let job = u64::from_le_bytes(rest[..8].try_into().unwrap_or([0; 8]));
                let outputs = st
                    .partial
                    .remove(&(job, worker.to_string()))
                    .unwrap_or_default();
                if st.jobs.remove(&job).is_none() {
                    return; // already done by another worker: this duplicate is dropped
                }
                st.partial.retain(|(j, _), _| *j != job);
                if let Some(w) = st.workers.get_mut(worker) {
                    w.jobs_done += 1;
                }
                *st.history.entry(worker.to_string()).or_default() += 1;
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
                st.workers.entry(worker.to_string()).or_default().finished = true;
                self.check_end(&mut st);
            }
            _ => {}
        }
    }

    fn on_member(&self, worker: &str, alive: bool) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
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
            let header = Header {
                seq: seq.fetch_add(1, Ordering::Relaxed),
                ..header
            };
            let att = Message {
                header,
                body: Bytes::new(),
            }
            .to_wire();
            if let Err(e) = publisher.put(body).attachment(att).wait() {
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
        if st.workers.values().any(|w| !w.finished) {
            return;
        }
        st.ended = true;
        for (output, publisher, _) in &self.outputs {
            if let Err(e) = publisher.delete().wait() {
                tracing::warn!("pool `{}`: cannot end `{output}`: {e}", self.pool);
            }
        }
        let counts: Vec<String> = st
            .history
            .iter()
            .map(|(w, n)| format!("{}…: {n}", &w[..w.len().min(8)]))
            .collect();
        tracing::info!(pool = %self.pool, "all jobs done; jobs per worker process: {}", counts.join(", "));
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
pub(super) fn spawn_puller(
    session: zenoh::Session,
    keys: PoolKeys,
    zid: String,
    sink: RemoteSink,
    on_end: Box<dyn FnOnce() + Send>,
    patience: Duration,
    on_fail: Box<dyn FnOnce(String) + Send>,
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
                        "work pool `{pool}`: no coordinator answered for {:.0} s (it runs in the process of the pool's upstream: is that machine started with the same graph?)",
                        patience.as_secs_f64()
                    ));
                    break;
                }
                // The sink is taken away if the coordinator's process vanished.
                if sink.lock().unwrap_or_else(|p| p.into_inner()).is_none() {
                    break;
                }
                let replies = match session.get(keys.jobs.clone()).attachment(zid.clone()).timeout(Duration::from_secs(2)).wait() {
                    Ok(r) => r,
                    Err(_) => {
                        std::thread::sleep(Duration::from_millis(100));
                        continue;
                    }
                };
                let mut got = None;
                while let Ok(r) = replies.recv() {
                    if let Ok(s) = r.result() {
                        last_answer = std::time::Instant::now();
                        let att = s.attachment().map(|a| a.to_bytes().into_owned()).unwrap_or_default();
                        got = Some((att, Bytes::from(s.payload().to_bytes().into_owned())));
                    }
                }
                match got {
                    Some((att, _)) if att == REPLY_END => break,
                    Some((att, body)) if att != REPLY_WAIT => match Message::from_wire(Bytes::from(att)) {
                        Ok(mut msg) => {
                            msg.body = body;
                            idle = Duration::from_millis(1);
                            let guard = sink.lock().unwrap_or_else(|p| p.into_inner());
                            match guard.as_ref() {
                                // Blocks while the pool's queue is full: jobs are pulled only
                                // when a worker will soon be free.
                                Some(s) => {
                                    let _ = s.push(msg, &never);
                                }
                                None => break,
                            }
                        }
                        Err(e) => tracing::warn!("ignoring a malformed job: {e}"),
                    },
                    _ => {
                        // Nothing to do yet (or no coordinator answered): back off, bounded.
                        std::thread::sleep(idle);
                        idle = (idle * 2).min(Duration::from_millis(10));
                    }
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
        let mut att = vec![KIND_OUTPUT];
        att.extend_from_slice(&current_job().to_le_bytes());
        att.extend_from_slice(
            &Message {
                header: msg.header.clone(),
                body: Bytes::new(),
            }
            .to_wire(),
        );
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
}

impl LeasedJobs {
    pub fn new(results: Arc<zenoh::pubsub::Publisher<'static>>) -> LeasedJobs {
        LeasedJobs { results }
    }
}

impl DistributedPool for LeasedJobs {
    fn job_begin(&self, header: &Header) {
        set_current_job(header.seq);
    }

    fn job_done(&self, header: &Header) {
        send_done(&self.results, header.seq);
        set_current_job(NO_JOB);
    }
}

pub(super) fn send_done(publisher: &zenoh::pubsub::Publisher<'static>, job: u64) {
    let mut att = vec![KIND_DONE];
    att.extend_from_slice(&job.to_le_bytes());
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
