//! Running a graph: one thread per operator instance, streams over a [`Transport`].
//!
//! [`start`] builds every instance first (a bad config or a missing file fails before any
//! thread runs), wires each local input to its upstreams, opens the local outputs, then starts
//! the threads. The run ends when every node has finished — a source by returning, an operator
//! after `on_finish`. When a node fails (or on Ctrl-C) the stop flag is raised: sources stop
//! producing, the failed node's outputs end, and every other operator drains what was already
//! produced and finishes normally, so nothing produced is lost (a sink still writes what it
//! got). [`Running::wait`] then returns the error naming the node and the message it was
//! handling, with the statistics of everything that did happen.
//!
//! # Running a node on the transport's receive thread
//!
//! A message from a network transport normally goes into the input's queue and wakes the
//! node's thread; on a VM that wake-up is tens of µs (an idle vCPU halts, and is woken
//! through the hypervisor), more than many operators spend on a message. So where the
//! transport allows it ([`Transport::runs_consumers_inline`]) a node may run on the receive
//! thread instead, when all of these hold:
//! - it has one instance and one `block` input, and is no work pool (its messages then have
//!   one order, and no sibling waits for them);
//! - no output of it is consumed on another machine (the receive thread then never waits on
//!   the network for it, and nothing it sends can wait on this receive thread);
//! - its thread is idle and nothing is queued for it (so it never runs a message ahead of an
//!   earlier one);
//! - its last messages were cheap: after [`INLINE_WARMUP`] messages on its own thread, a mean
//!   of at most [`INLINE_BUDGET`] each (a slow operator would hold up every stream of the link).
//!
//! The operator sees no difference: one message at a time, in order, the same `Context`.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::graph::Graph;
use crate::message::Message;
use crate::message::SchemaDef;
use crate::operator::Publisher;
use crate::operator::{
    BoxError, BuildInfo, Context, Instance, Operator, OutputPort, Progress, SendError, StreamInfo,
};
use crate::queue::{InlineConsumer, InputQueue};
use crate::registry::Registry;
use crate::report::{NodeReport, RunReport, StreamReport};
use crate::transport::{DistributedPool, InputKey, StreamKey, Transport, TransportError};

/// How long an idle consumer waits between looks at the stop flag.
const IDLE_POLL: Duration = Duration::from_millis(20);

/// Messages a node handles on its own thread before it may run on a receive thread.
pub const INLINE_WARMUP: u64 = 16;
/// The most a node's recent messages may take, on average (wall time, blocked sends
/// included), for it to run on a receive thread: about what waking its thread costs.
pub const INLINE_BUDGET: Duration = Duration::from_micros(50);

/// Options of one run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Run only the nodes placed on this machine (`None`: every node).
    pub machine: Option<String>,
    /// How long an idle consumer spins before it sleeps on its queue. Spinning trades CPU for
    /// wake-up latency (a sleeping thread takes tens of µs to wake on a VM). `None`: the
    /// transport's [`Transport::idle_spin`].
    pub spin: Option<Duration>,
    /// Nodes whose instances come from here instead of their operator (replay puts recorded
    /// streams in place of the nodes that produced them). The node keeps its declared ports.
    pub replace: BTreeMap<String, Replacement>,
}

/// Builds an instance from the facts of its node.
pub type BuildFn = dyn Fn(&BuildInfo) -> Result<Instance, BoxError> + Send + Sync;

/// Builds the instance that stands in for a node (see [`RunOptions::replace`]).
#[derive(Clone)]
pub struct Replacement(pub Arc<BuildFn>);

impl std::fmt::Debug for Replacement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Replacement")
    }
}

/// What the builder of `node`'s instances is told about the graph around it.
fn build_info(graph: &Graph, node: &crate::graph::NodeDef, worker: usize) -> BuildInfo {
    let stream = |node: &str, output: &str| {
        let def = graph.node(node).and_then(|n| n.output(output));
        StreamInfo {
            stream: format!("{node}/{output}"),
            key: StreamKey {
                graph: graph.name.clone(),
                node: node.into(),
                output: output.into(),
            }
            .key_expr(&graph.zenoh.namespace),
            encoding: def.map(|o| o.encoding).unwrap_or(""),
            schema: def
                .map(|o| (o.schema_def)())
                .unwrap_or_else(SchemaDef::none),
        }
    };
    BuildInfo {
        node: node.id.clone(),
        worker,
        workers: node.workers,
        graph: graph.name.clone(),
        inputs: node
            .inputs
            .iter()
            .map(|i| {
                (
                    i.name.clone(),
                    i.from.iter().map(|r| stream(&r.node, &r.output)).collect(),
                )
            })
            .collect(),
        outputs: node
            .outputs
            .iter()
            .map(|o| stream(&node.id, o.name))
            .collect(),
    }
}

/// What stopped a node.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum During {
    Build,
    Source,
    Message {
        input: String,
        stream: String,
        seq: u64,
    },
    InputEnd {
        input: String,
    },
    Finish,
}

/// A node that failed or panicked.
#[derive(Clone, Debug, thiserror::Error)]
#[error("node `{node}`{worker} {verb} {during}: {cause}",
    worker = if *workers > 1 { format!(" (worker {worker})") } else { String::new() },
    verb = if *panicked { "panicked" } else { "failed" },
    during = describe(during))]
pub struct NodeError {
    pub node: String,
    pub operator: String,
    pub worker: usize,
    pub workers: usize,
    pub during: During,
    pub cause: String,
    pub panicked: bool,
}

fn describe(d: &During) -> String {
    match d {
        During::Build => "while being built".into(),
        During::Source => "while producing".into(),
        During::Message { input, stream, seq } => {
            format!("on message #{seq} of stream `{stream}` (input `{input}`)")
        }
        During::InputEnd { input } => format!("at the end of input `{input}`"),
        During::Finish => "while finishing".into(),
    }
}

/// Why a run did not complete.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("interrupted")]
    Interrupted,
    #[error("no node of graph `{graph}` is placed on machine `{machine}`")]
    NothingToRun { graph: String, machine: String },
    #[error("cannot start a thread for node `{node}`: {source}")]
    Spawn {
        node: String,
        #[source]
        source: std::io::Error,
    },
}

/// A failed run: the error, and the statistics of what ran until then.
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
pub struct RunFailure {
    pub error: RunError,
    pub report: RunReport,
}

struct Control {
    stop: Arc<AtomicBool>,
    interrupted: AtomicBool,
    first_error: Mutex<Option<NodeError>>,
}

impl Control {
    fn fail(&self, e: NodeError) {
        let mut first = self.first_error.lock().unwrap_or_else(|p| p.into_inner());
        if first.is_none() {
            *first = Some(e);
        }
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// Stops a running graph from another thread (Ctrl-C).
#[derive(Clone)]
pub struct StopHandle(Arc<Control>);

impl StopHandle {
    pub fn stop(&self) {
        self.0.interrupted.store(true, Ordering::SeqCst);
        self.0.stop.store(true, Ordering::SeqCst);
    }
}

/// A node's progress, as last reported.
#[derive(Clone, Debug)]
pub struct ProgressSnapshot {
    pub node: String,
    pub done: u64,
    pub total: u64,
    pub finished: bool,
}

struct NodeStats {
    id: String,
    operator: &'static str,
    workers: usize,
    progress: Arc<Progress>,
    finished: Arc<AtomicBool>,
    busy_ns: Arc<AtomicU64>,
    received: Arc<Vec<AtomicU64>>,
    sent: Arc<AtomicU64>,
}

struct StreamStats {
    stream: String,
    schema: &'static str,
    seq: Arc<AtomicU64>,
    bytes: Arc<AtomicU64>,
    /// One counter per subscribing edge.
    drops: Vec<Arc<AtomicU64>>,
    subscribers: usize,
    /// Produced by a node of this process (the others are only read here).
    local: bool,
}

/// A graph being run.
pub struct Running {
    graph: String,
    control: Arc<Control>,
    threads: Vec<JoinHandle<()>>,
    nodes: Vec<NodeStats>,
    streams: Vec<StreamStats>,
    transport: Arc<dyn Transport>,
    started: Instant,
}

/// Build and start the nodes of `graph` (those on `options.machine`, or all).
pub fn start(
    graph: &Graph,
    registry: &Registry,
    transport: Arc<dyn Transport>,
    options: &RunOptions,
) -> Result<Running, RunError> {
    let local: Vec<_> = graph
        .nodes
        .iter()
        .filter(|n| placed_on(n, options.machine.as_deref()))
        .collect();
    if local.is_empty() {
        return Err(RunError::NothingToRun {
            graph: graph.name.clone(),
            machine: options.machine.clone().unwrap_or_default(),
        });
    }
    let key = |node: &str, output: &str| StreamKey {
        graph: graph.name.clone(),
        node: node.into(),
        output: output.into(),
    };

    // Build every instance before anything runs.
    let mut instances: Vec<Vec<Instance>> = Vec::new();
    for n in &local {
        let mut pool = Vec::new();
        for w in 0..n.workers {
            let built = catch_unwind(AssertUnwindSafe(|| {
                let facts = build_info(graph, n, w);
                match (options.replace.get(&n.id), registry.get(n.operator)) {
                    (Some(r), _) => (r.0)(&facts),
                    (None, Some(info)) => info.build(&n.config, &facts),
                    (None, None) => {
                        Err(format!("operator `{}` is not registered", n.operator).into())
                    }
                }
            }));
            let err = |cause: String, panicked: bool| NodeError {
                node: n.id.clone(),
                operator: n.operator.into(),
                worker: w,
                workers: n.workers,
                during: During::Build,
                cause,
                panicked,
            };
            match built {
                Ok(Ok(i)) => pool.push(i),
                Ok(Err(e)) => return Err(err(e.to_string(), false).into()),
                Err(p) => return Err(err(panic_text(&p), true).into()),
            }
        }
        instances.push(pool);
    }

    // Inputs first (so transports can wire publishers to them), then outputs.
    let mut streams: Vec<StreamStats> = Vec::new();
    let mut receivers: Vec<Vec<(String, flume::Receiver<Message>)>> = Vec::new();
    let mut inline_cells: Vec<Option<Arc<InlineCell>>> = Vec::new();
    for n in &local {
        let mut rx = Vec::new();
        let cell =
            runs_inline(graph, n, transport.as_ref()).then(|| Arc::new(InlineCell::default()));
        for input in &n.inputs {
            let mut q = InputQueue::new(input.queue, input.overflow);
            if let Some(c) = &cell {
                q = q.with_inline(c.clone());
            }
            for r in &input.from {
                let drops = Arc::new(AtomicU64::new(0));
                let consumer = InputKey {
                    node: n.id.clone(),
                    input: input.name.clone(),
                };
                transport.subscribe(
                    &key(&r.node, &r.output),
                    &consumer,
                    q.sender(drops.clone()),
                )?;
                stream_entry(&mut streams, &r.node, &r.output)
                    .drops
                    .push(drops);
            }
            rx.push((input.name.clone(), q.into_receiver()));
        }
        receivers.push(rx);
        inline_cells.push(cell);
    }
    let mut outputs: Vec<Vec<OutputPort>> = Vec::new();
    for n in &local {
        let mut outs = Vec::new();
        for o in &n.outputs {
            let publisher = transport.publish(&key(&n.id, o.name))?;
            let st = stream_entry(&mut streams, &n.id, o.name);
            st.subscribers = graph.consumers(&n.id, o.name).count();
            st.local = true;
            st.schema = o.schema;
            outs.push(OutputPort {
                name: o.name,
                schema: o.schema.into(),
                encoding: o.encoding.into(),
                stream: format!("{}/{}", n.id, o.name).into(),
                publisher,
                seq: st.seq.clone(),
                bytes: st.bytes.clone(),
                turn: Default::default(),
            });
        }
        outputs.push(outs);
    }

    transport.start()?;

    let control = Arc::new(Control {
        stop: Arc::new(AtomicBool::new(false)),
        interrupted: AtomicBool::new(false),
        first_error: Mutex::new(None),
    });
    let mut threads = Vec::new();
    let mut nodes = Vec::new();
    for ((((n, pool), rx), outs), cell) in local
        .iter()
        .zip(instances)
        .zip(receivers)
        .zip(outputs)
        .zip(inline_cells)
    {
        let stats = NodeStats {
            id: n.id.clone(),
            operator: n.operator,
            workers: n.workers,
            progress: Arc::new(Progress::default()),
            finished: Arc::new(AtomicBool::new(false)),
            busy_ns: Arc::new(AtomicU64::new(0)),
            received: Arc::new((0..n.workers).map(|_| AtomicU64::new(0)).collect()),
            sent: Arc::new(AtomicU64::new(0)),
        };
        let remaining = Arc::new(AtomicUsize::new(n.workers));
        // Local reordering only when this process sees the whole input (a distributed pool's
        // coordinator orders its results instead).
        let distributed = transport.distributed_pool(&n.id);
        let reorder = (n.ordered && n.workers > 1 && distributed.is_none())
            .then(|| Arc::new(Reorder::default()));
        let publishers: Arc<Vec<Arc<dyn Publisher>>> =
            Arc::new(outs.iter().map(|o| o.publisher.clone()).collect());
        for (w, instance) in pool.into_iter().enumerate() {
            let ctx = Context::new(
                n.id.as_str().into(),
                w,
                outs.clone(),
                control.stop.clone(),
                n.shape == crate::operator::Shape::Source,
                stats.progress.clone(),
            );
            let worker = Worker {
                operator: n.operator,
                workers: n.workers,
                inputs: rx.clone(),
                bulk: n
                    .inputs
                    .iter()
                    .map(|i| {
                        n.workers == 1
                            && distributed.is_none()
                            && i.overflow == crate::queue::Overflow::Block
                    })
                    .collect(),
                control: control.clone(),
                busy_ns: stats.busy_ns.clone(),
                received: stats.received.clone(),
                sent: stats.sent.clone(),
                spin: options.spin.unwrap_or_else(|| transport.idle_spin()),
                distributed: distributed.clone(),
                reorder: reorder.clone(),
                inline: cell.clone(),
            };
            let end = EndGuard {
                remaining: remaining.clone(),
                publishers: publishers.clone(),
                finished: stats.finished.clone(),
            };
            let name = if n.workers > 1 {
                format!("{}#{w}", n.id)
            } else {
                n.id.clone()
            };
            let handle = std::thread::Builder::new()
                .name(name)
                .spawn(move || {
                    // Ends the outputs after the worker is done, however it ends.
                    let _end = end;
                    Arc::new(worker).run(instance, ctx)
                })
                .map_err(|source| RunError::Spawn {
                    node: n.id.clone(),
                    source,
                })?;
            threads.push(handle);
        }
        nodes.push(stats);
    }
    Ok(Running {
        graph: graph.name.clone(),
        control,
        threads,
        nodes,
        streams,
        transport,
        started: Instant::now(),
    })
}

/// Whether `node` may run on the transport's receive thread (see the module docs).
fn runs_inline(graph: &Graph, n: &crate::graph::NodeDef, transport: &dyn Transport) -> bool {
    let machine = |m: &Option<String>| m.as_deref().unwrap_or("default").to_string();
    let outputs_stay_here = n.outputs.iter().all(|o| {
        graph
            .consumers(&n.id, o.name)
            .all(|(c, _)| machine(&c.machine) == machine(&n.machine))
    });
    transport.runs_consumers_inline()
        && n.shape != crate::operator::Shape::Source
        && n.workers == 1
        && !n.pool
        && transport.distributed_pool(&n.id).is_none()
        && matches!(n.inputs.as_slice(), [i] if i.overflow == crate::queue::Overflow::Block)
        && outputs_stay_here
}

/// Whether `node` runs in a process started for `machine` (`None`: the whole graph runs
/// here). Nodes without `machine:` are placed on the machine called `default`.
pub fn placed_on(node: &crate::graph::NodeDef, machine: Option<&str>) -> bool {
    match machine {
        None => true,
        Some(m) => node.machine.as_deref().unwrap_or("default") == m,
    }
}

fn stream_entry<'a>(
    streams: &'a mut Vec<StreamStats>,
    node: &str,
    output: &str,
) -> &'a mut StreamStats {
    let name = format!("{node}/{output}");
    if let Some(i) = streams.iter().position(|s| s.stream == name) {
        return &mut streams[i];
    }
    streams.push(StreamStats {
        stream: name,
        schema: "",
        seq: Arc::new(AtomicU64::new(0)),
        bytes: Arc::new(AtomicU64::new(0)),
        drops: Vec::new(),
        subscribers: 0,
        local: false,
    });
    streams.last_mut().expect("just pushed")
}

/// Ends a node's outputs when its last instance exits, however it exits.
struct EndGuard {
    remaining: Arc<AtomicUsize>,
    publishers: Arc<Vec<Arc<dyn Publisher>>>,
    finished: Arc<AtomicBool>,
}

impl Drop for EndGuard {
    fn drop(&mut self) {
        if self.remaining.fetch_sub(1, Ordering::AcqRel) == 1 {
            for p in self.publishers.iter() {
                p.finish();
            }
            self.finished.store(true, Ordering::Release);
        }
    }
}

struct Worker {
    operator: &'static str,
    workers: usize,
    inputs: Vec<(String, flume::Receiver<Message>)>,
    /// Inputs taken a queueful at a time (one lock for all that is queued, instead of one per
    /// message): `block` inputs of a node with one instance. Not drop-oldest inputs (a taken
    /// message can no longer be dropped for a newer one), a local pool's shared queue (one
    /// worker would take its siblings' jobs) nor a distributed pool's (a process would hold
    /// more leased jobs than its queue).
    bulk: Vec<bool>,
    control: Arc<Control>,
    busy_ns: Arc<AtomicU64>,
    received: Arc<Vec<AtomicU64>>,
    sent: Arc<AtomicU64>,
    spin: Duration,
    /// The distributed pool this node's input comes from (its jobs' bookkeeping).
    distributed: Option<Arc<dyn DistributedPool>>,
    /// Set for an ordered pool with several local workers.
    reorder: Option<Arc<Reorder>>,
    /// Set where the node may run on the transport's receive thread.
    inline: Option<Arc<InlineCell>>,
}

/// A node's operator, shared between its thread and the receive thread that may run it.
struct InlineState {
    op: Box<dyn Operator>,
    ctx: Context,
    worker: Arc<Worker>,
}

/// What lets a transport's receive thread run a node (see the module docs).
#[derive(Default)]
struct InlineCell {
    /// Whoever holds this runs the operator; `None` before the node starts and after its
    /// input ended.
    state: Mutex<Option<InlineState>>,
    /// Messages queued, and queued messages handled: equal when nothing waits in the queue
    /// or in the node thread's hands.
    queued: AtomicU64,
    handled: AtomicU64,
    /// Mean wall time per message (ns, moving average over about 8) and messages measured;
    /// written under `state`'s lock. `u64::MAX` once the node failed.
    cost_ns: AtomicU64,
    measured: AtomicU64,
    /// A failure on a receive thread, for the node's thread to report.
    failed: Mutex<Option<NodeError>>,
}

impl InlineCell {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<InlineState>> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn cheap(&self) -> bool {
        self.measured.load(Ordering::Relaxed) >= INLINE_WARMUP
            && self.cost_ns.load(Ordering::Relaxed) <= INLINE_BUDGET.as_nanos() as u64
    }

    /// Handle `msg` on this thread, holding the lock, and measure it.
    fn handle(&self, st: &mut InlineState, i: usize, msg: Message) -> Result<(), NodeError> {
        let t = Instant::now();
        let r = st.worker.handle(&mut st.op, &mut st.ctx, i, msg);
        let took = t.elapsed().as_nanos().min(u64::MAX as u128 / 2) as u64;
        let n = self.measured.fetch_add(1, Ordering::Relaxed);
        let mean = if n == 0 {
            took
        } else {
            let m = self.cost_ns.load(Ordering::Relaxed);
            m - m / 8 + took / 8
        };
        self.cost_ns
            .store(if r.is_err() { u64::MAX } else { mean }, Ordering::Relaxed);
        r
    }
}

impl InlineConsumer for InlineCell {
    fn try_run(&self, msg: Message) -> Result<(), Message> {
        if !self.cheap() {
            return Err(msg);
        }
        let Ok(mut guard) = self.state.try_lock() else {
            return Err(msg);
        };
        // Checked under the lock: the node's thread takes the lock before it handles what it
        // took from the queue, so equal counts mean nothing is waiting anywhere.
        if self.queued.load(Ordering::SeqCst) != self.handled.load(Ordering::SeqCst) {
            return Err(msg);
        }
        let Some(st) = guard.as_mut() else {
            return Err(msg);
        };
        if let Err(e) = self.handle(st, 0, msg) {
            self.failed
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get_or_insert(e);
        }
        Ok(())
    }

    fn will_queue(&self) {
        self.queued.fetch_add(1, Ordering::SeqCst);
    }
}

/// Releases an ordered pool's outputs in the order of its input: job `k`'s outputs go out
/// only after those of jobs `0..k`. Job ids are the input's sequence numbers, gap-free since
/// an ordered pool's single input is a `block` input with one upstream (validated).
#[derive(Default)]
struct Reorder {
    state: Mutex<(
        u64,
        std::collections::BTreeMap<u64, Vec<(usize, crate::message::Bytes)>>,
    )>,
}

impl Reorder {
    fn complete(
        &self,
        job: u64,
        outputs: Vec<(usize, crate::message::Bytes)>,
        ctx: &mut Context,
    ) -> Result<(), SendError> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.1.insert(job, outputs);
        loop {
            let next = st.0;
            let Some(ready) = st.1.remove(&next) else {
                return Ok(());
            };
            for (i, body) in ready {
                ctx.publish_now(i, body)?;
            }
            st.0 += 1;
        }
    }
}

enum Event {
    Message(usize, Message),
    Ended(usize),
    Idle,
}

impl Worker {
    fn run(self: Arc<Self>, instance: Instance, mut ctx: Context) {
        let (result, ctx) = match (instance, self.inline.clone()) {
            (Instance::Source(mut s), _) => (
                self.timed(&mut ctx, || During::Source, |ctx| s.run(ctx)),
                ctx,
            ),
            (Instance::Operator(op), Some(cell)) => self.run_shared(&cell, op, ctx),
            (Instance::Operator(op), None) => (self.run_operator(op, &mut ctx), ctx),
        };
        self.sent.fetch_add(ctx.sent(), Ordering::Relaxed);
        if let Err(e) = result {
            self.control.fail(e);
        }
    }

    /// Handle one message of input `i`.
    fn handle(
        &self,
        op: &mut Box<dyn Operator>,
        ctx: &mut Context,
        i: usize,
        msg: Message,
    ) -> Result<(), NodeError> {
        self.received[ctx.worker()].fetch_add(1, Ordering::Relaxed);
        let (input, _) = &self.inputs[i];
        let during = || During::Message {
            input: input.clone(),
            stream: msg.header.stream.to_string(),
            seq: msg.header.seq,
        };
        if let Some(pool) = &self.distributed {
            pool.job_begin(&msg.header);
        }
        if self.reorder.is_some() {
            ctx.hold_sends();
        }
        let r = self.timed(ctx, during, |ctx| op.on_message(input, &msg, ctx));
        if let Some(reorder) = &self.reorder {
            let kept = ctx.take_held();
            r?;
            let seq = msg.header.seq;
            self.timed(
                ctx,
                || During::Message {
                    input: input.clone(),
                    stream: msg.header.stream.to_string(),
                    seq,
                },
                |ctx| reorder.complete(seq, kept, ctx).map_err(Into::into),
            )?;
        } else {
            r?;
        }
        if let Some(pool) = &self.distributed {
            pool.job_done(&msg.header);
        }
        Ok(())
    }

    /// [`Worker::run_operator`] for a node whose one input a receive thread may also run
    /// (see the module docs): the operator lives in `cell`, and whoever holds its lock runs it.
    fn run_shared(
        self: &Arc<Self>,
        cell: &InlineCell,
        op: Box<dyn Operator>,
        ctx: Context,
    ) -> (Result<(), NodeError>, Context) {
        *cell.lock() = Some(InlineState {
            op,
            ctx,
            worker: self.clone(),
        });
        let open = [0usize];
        let (mut next, mut taken) = (0usize, vec![std::collections::VecDeque::new()]);
        let result = loop {
            if let Some(e) = cell.failed.lock().unwrap_or_else(|p| p.into_inner()).take() {
                break Err(e);
            }
            match self.poll(&open, &mut next, &mut taken) {
                Event::Message(i, msg) => {
                    let mut guard = cell.lock();
                    // Nothing more after a failure on a receive thread, as after one here.
                    if let Some(e) = cell.failed.lock().unwrap_or_else(|p| p.into_inner()).take() {
                        break Err(e);
                    }
                    let Some(st) = guard.as_mut() else {
                        break Ok(());
                    };
                    let r = cell.handle(st, i, msg);
                    cell.handled.fetch_add(1, Ordering::SeqCst);
                    drop(guard);
                    if let Err(e) = r {
                        break Err(e);
                    }
                }
                // Every sender is gone, so no receive thread runs the node any more.
                Event::Ended(_) => break Ok(()),
                Event::Idle => {}
            }
        };
        let Some(InlineState {
            mut op, mut ctx, ..
        }) = cell.lock().take()
        else {
            unreachable!("only the node's own thread takes its state out of the cell")
        };
        let result = result.and_then(|()| {
            let input = self.inputs[0].0.clone();
            self.timed(
                &mut ctx,
                || During::InputEnd {
                    input: input.clone(),
                },
                |ctx| op.on_input_end(&input, ctx),
            )?;
            self.timed(&mut ctx, || During::Finish, |ctx| op.on_finish(ctx))
        });
        (result, ctx)
    }

    /// Run one callback: time it, catch its panic, and name what it was doing if it failed
    /// (`during` is only evaluated then, keeping the per-message path allocation-free).
    fn timed(
        &self,
        ctx: &mut Context,
        during: impl FnOnce() -> During,
        f: impl FnOnce(&mut Context) -> Result<(), BoxError>,
    ) -> Result<(), NodeError> {
        let t = Instant::now();
        let blocked0 = ctx.blocked_ns();
        let r = catch_unwind(AssertUnwindSafe(|| f(ctx)));
        let busy = (t.elapsed().as_nanos() as u64).saturating_sub(ctx.blocked_ns() - blocked0);
        self.busy_ns.fetch_add(busy, Ordering::Relaxed);
        let (cause, panicked) = match r {
            Ok(Ok(())) => return Ok(()),
            Ok(Err(e)) => {
                // A send refused because the run is stopping is a consequence, not a cause.
                if matches!(e.downcast_ref::<SendError>(), Some(SendError::Stopped)) {
                    return Ok(());
                }
                (e.to_string(), false)
            }
            Err(p) => (panic_text(&p), true),
        };
        Err(NodeError {
            node: ctx.node().to_string(),
            operator: self.operator.into(),
            worker: ctx.worker(),
            workers: self.workers,
            during: during(),
            cause,
            panicked,
        })
    }

    fn run_operator(&self, mut op: Box<dyn Operator>, ctx: &mut Context) -> Result<(), NodeError> {
        let mut open: Vec<usize> = (0..self.inputs.len()).collect();
        let mut next = 0usize;
        let mut taken: Vec<std::collections::VecDeque<Message>> =
            self.inputs.iter().map(|_| Default::default()).collect();
        loop {
            if open.is_empty() {
                return self.timed(ctx, || During::Finish, |ctx| op.on_finish(ctx));
            }
            match self.poll(&open, &mut next, &mut taken) {
                Event::Message(i, msg) => self.handle(&mut op, ctx, i, msg)?,
                Event::Ended(i) => {
                    open.retain(|&j| j != i);
                    let input = self.inputs[i].0.clone();
                    self.timed(
                        ctx,
                        || During::InputEnd {
                            input: input.clone(),
                        },
                        |ctx| op.on_input_end(&input, ctx),
                    )?;
                }
                Event::Idle => {}
            }
        }
    }

    /// The next event on the open inputs: try each (round robin), spin briefly, then sleep on
    /// them until something arrives or it is time to look at the stop flag.
    fn poll(
        &self,
        open: &[usize],
        next: &mut usize,
        taken: &mut [std::collections::VecDeque<Message>],
    ) -> Event {
        // The deadline is read from the clock only once a pass finds nothing: a clock read per
        // message shows at a million messages a second.
        let mut spin_until: Option<Instant> = None;
        let mut spins = 0u32;
        loop {
            for k in 0..open.len() {
                let j = (*next + k) % open.len();
                let i = open[j];
                if self.bulk[i] && taken[i].is_empty() {
                    taken[i].extend(self.inputs[i].1.drain());
                }
                if let Some(m) = taken[i].pop_front() {
                    *next = j + 1;
                    return Event::Message(i, m);
                }
                match self.inputs[i].1.try_recv() {
                    Ok(m) => {
                        *next = j + 1;
                        return Event::Message(i, m);
                    }
                    Err(flume::TryRecvError::Disconnected) => return Event::Ended(i),
                    Err(flume::TryRecvError::Empty) => {}
                }
            }
            if self.spin.is_zero() {
                break;
            }
            let until = *spin_until.get_or_insert_with(|| Instant::now() + self.spin);
            // Pause between polls: polling a channel in a tight loop contends its lock with
            // the producer pushing into it.
            for _ in 0..64 {
                std::hint::spin_loop();
            }
            spins += 1;
            if !spins.is_multiple_of(16) || Instant::now() < until {
                continue;
            }
            break;
        }
        if open.len() == 1 {
            let i = open[0];
            return match self.inputs[i].1.recv_timeout(IDLE_POLL) {
                Ok(m) => Event::Message(i, m),
                Err(flume::RecvTimeoutError::Disconnected) => Event::Ended(i),
                Err(flume::RecvTimeoutError::Timeout) => Event::Idle,
            };
        }
        match wait_any(open.iter().map(|&i| (i, &self.inputs[i].1)), IDLE_POLL) {
            Some((i, Some(m))) => Event::Message(i, m),
            Some((i, None)) => Event::Ended(i),
            None => Event::Idle,
        }
    }
}

/// Wait up to `timeout` for any of `inputs` (index, receiver): `Some((i, Some(m)))` a message
/// of input `i`, `Some((i, None))` input `i` has ended (disconnected and empty), `None`
/// nothing yet.
///
/// flume's `Selector` may report a receiver disconnected while messages are still queued in
/// it: its poll looks for a message, finds none, and then reads the disconnect flag without
/// the channel's lock, so a sender that pushes its last messages and drops in between is
/// taken for an ended input and those messages would be lost (it happened to a tracker's last
/// 7 frames under load). An end the selector reports is checked with the channel's own
/// `try_recv`, which decides under the lock.
fn wait_any<'a, T>(
    inputs: impl Iterator<Item = (usize, &'a flume::Receiver<T>)>,
    timeout: Duration,
) -> Option<(usize, Option<T>)>
where
    T: 'a,
{
    let inputs: Vec<_> = inputs.collect();
    let mut sel = flume::Selector::new();
    for &(i, rx) in &inputs {
        sel = sel.recv(rx, move |r| (i, r.ok()));
    }
    match sel.wait_timeout(timeout) {
        Ok((i, Some(m))) => Some((i, Some(m))),
        Ok((i, None)) => {
            let rx = inputs.iter().find(|(j, _)| *j == i).map(|(_, rx)| *rx)?;
            confirm_end(i, rx)
        }
        Err(_) => None,
    }
}

/// Input `i`, reported ended: its next message if one is queued after all, `None` for the
/// message if it has truly ended, `None` altogether if it is open and empty.
fn confirm_end<T>(i: usize, rx: &flume::Receiver<T>) -> Option<(usize, Option<T>)> {
    match rx.try_recv() {
        Ok(m) => Some((i, Some(m))),
        Err(flume::TryRecvError::Disconnected) => Some((i, None)),
        Err(flume::TryRecvError::Empty) => None,
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-text payload".into()
    }
}

impl Running {
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.control.clone())
    }

    /// Progress of every local node.
    pub fn progress(&self) -> Vec<ProgressSnapshot> {
        self.nodes
            .iter()
            .map(|n| ProgressSnapshot {
                node: n.id.clone(),
                done: n.progress.done.load(Ordering::Relaxed),
                total: n.progress.total.load(Ordering::Relaxed),
                finished: n.finished.load(Ordering::Acquire),
            })
            .collect()
    }

    /// True once every local node has finished.
    pub fn is_finished(&self) -> bool {
        self.threads.iter().all(|t| t.is_finished())
    }

    /// Wait for the end of the run.
    pub fn wait(self) -> Result<RunReport, RunFailure> {
        for t in self.threads {
            // Workers catch their operators' panics; a panic here is the runtime's own bug.
            let _ = t.join();
        }
        self.transport.finish();
        let report = RunReport {
            graph: self.graph,
            elapsed: self.started.elapsed(),
            // Streams produced elsewhere are counted by their producer's process; here they
            // appear only if this process's inputs dropped some of their messages.
            streams: self
                .streams
                .iter()
                .filter(|s| s.local || s.drops.iter().any(|d| d.load(Ordering::Relaxed) > 0))
                .map(|s| StreamReport {
                    stream: s.stream.clone(),
                    schema: s.schema.to_string(),
                    messages: s.seq.load(Ordering::Relaxed),
                    bytes: s.bytes.load(Ordering::Relaxed),
                    drops: s.drops.iter().map(|d| d.load(Ordering::Relaxed)).sum(),
                    subscribers: s.subscribers,
                })
                .collect(),
            nodes: self
                .nodes
                .iter()
                .map(|n| NodeReport {
                    node: n.id.clone(),
                    operator: n.operator.to_string(),
                    workers: n.workers,
                    busy: Duration::from_nanos(n.busy_ns.load(Ordering::Relaxed)),
                    received: n.received.iter().map(|r| r.load(Ordering::Relaxed)).sum(),
                    received_per_worker: n
                        .received
                        .iter()
                        .map(|r| r.load(Ordering::Relaxed))
                        .collect(),
                    sent: n.sent.load(Ordering::Relaxed),
                })
                .collect(),
        };
        let first = self
            .control
            .first_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        let transport_error = self.transport.take_error();
        match first {
            Some(e) => Err(RunFailure {
                error: e.into(),
                report,
            }),
            None if transport_error.is_some() => Err(RunFailure {
                error: RunError::Transport(transport_error.expect("checked")),
                report,
            }),
            None if self.control.interrupted.load(Ordering::SeqCst) => Err(RunFailure {
                error: RunError::Interrupted,
                report,
            }),
            None => Ok(report),
        }
    }
}

/// Start `graph` and wait for it: the simple way to run a graph in one process.
pub fn run(
    graph: &Graph,
    registry: &Registry,
    transport: Arc<dyn Transport>,
) -> Result<RunReport, RunFailure> {
    match start(graph, registry, transport, &RunOptions::default()) {
        Ok(r) => r.wait(),
        Err(error) => Err(RunFailure {
            error,
            report: RunReport::empty(&graph.name),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_reported_ended_with_messages_still_queued_gives_them_first() {
        let (tx, rx) = flume::bounded::<u32>(4);
        tx.send(7).unwrap();
        tx.send(8).unwrap();
        drop(tx);
        assert_eq!(confirm_end(3, &rx), Some((3, Some(7))));
        assert_eq!(confirm_end(3, &rx), Some((3, Some(8))));
        assert_eq!(confirm_end(3, &rx), Some((3, None)));
        // Open and empty: not ended, nothing to give.
        let (_tx, rx) = flume::bounded::<u32>(4);
        assert_eq!(confirm_end(0, &rx), None);
    }

    #[test]
    fn waiting_on_several_inputs_never_takes_an_input_for_ended_before_its_last_message() {
        // Producers that send a burst and drop at once, racing the consumer's look at their
        // channels: every message must come out before the input is reported ended.
        for round in 0..300 {
            let (tx0, rx0) = flume::bounded::<u32>(8);
            let (tx1, rx1) = flume::bounded::<u32>(8);
            let burst = 1 + round % 7;
            let producer = std::thread::spawn(move || {
                for k in 0..burst {
                    tx0.send(k).unwrap();
                    if k % 2 == 0 {
                        std::thread::yield_now();
                    }
                }
                drop(tx0);
                tx1.send(0).unwrap();
            });
            let (mut got, mut open) = (0, vec![0usize, 1]);
            let rxs = [&rx0, &rx1];
            while !open.is_empty() {
                match wait_any(open.iter().map(|&i| (i, rxs[i])), Duration::from_millis(50)) {
                    Some((0, Some(_))) => got += 1,
                    Some((_, Some(_))) | None => {}
                    Some((i, None)) => open.retain(|&j| j != i),
                }
            }
            producer.join().unwrap();
            assert_eq!(
                got, burst,
                "round {round}: input 0 ended before all its messages"
            );
        }
    }

    /// A transport that lets its receive threads run consumers.
    struct Receiving(crate::transport::InProc);
    impl Transport for Receiving {
        fn name(&self) -> &str {
            "receiving"
        }
        fn subscribe(
            &self,
            s: &StreamKey,
            c: &InputKey,
            q: crate::queue::QueueSender,
        ) -> Result<(), TransportError> {
            self.0.subscribe(s, c, q)
        }
        fn publish(&self, s: &StreamKey) -> Result<Arc<dyn Publisher>, TransportError> {
            self.0.publish(s)
        }
        fn runs_consumers_inline(&self) -> bool {
            true
        }
    }

    /// The nodes of `yaml` (run on machine `b`) that may run on a receive thread.
    fn inline_nodes(yaml: &str, transport: &dyn Transport) -> Vec<String> {
        let mut registry = Registry::new();
        crate::bench::register(&mut registry);
        let graph =
            Graph::parse(yaml, "t.yaml", &registry).unwrap_or_else(|e| panic!("{}", e.render()));
        graph
            .nodes
            .iter()
            .filter(|n| placed_on(n, Some("b")) && runs_inline(&graph, n, transport))
            .map(|n| n.id.clone())
            .collect()
    }

    #[test]
    fn only_single_input_block_nodes_whose_outputs_stay_on_the_machine_may_run_on_a_receive_thread()
    {
        let yaml = r#"
name: t
nodes:
  - {id: src, operator: bench.source, machine: a, config: {count: 1, size: 8}}
  - {id: sink, operator: bench.sink, machine: b, config: {slot: s}, inputs: {in: src/out}}
  - {id: relay, operator: bench.work, machine: b, config: {work_us: 0}, inputs: {in: src/out}}
  - {id: far, operator: bench.sink, machine: a, config: {slot: f}, inputs: {in: relay/out}}
  - {id: local, operator: bench.work, machine: b, config: {work_us: 0}, inputs: {in: src/out}}
  - {id: near, operator: bench.sink, machine: b, config: {slot: n}, inputs: {in: local/out}}
  - {id: lossy, operator: bench.sink, machine: b, config: {slot: l}, inputs: {in: {from: src/out, overflow: drop-oldest}}}
  - {id: pool, operator: bench.work, machine: b, workers: 2, config: {work_us: 0}, inputs: {in: src/out}}
  - {id: gen, operator: bench.source, machine: b, config: {count: 1, size: 8}}
"#;
        // `relay` sends to another machine; `lossy` may drop; `pool` has two instances;
        // `gen` is a source.
        assert_eq!(
            inline_nodes(yaml, &Receiving(Default::default())),
            ["sink", "local", "near"]
        );
        assert!(
            inline_nodes(yaml, &crate::transport::InProc::new()).is_empty(),
            "not in process"
        );
    }
}
