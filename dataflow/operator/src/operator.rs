//! What an operator is: its declared ports and config, and the two shapes it runs in.
//!
//! * A [`Source`] has no inputs; the runtime calls [`Source::run`] once and the source emits
//!   until it is done (its outputs then end) or until [`Context::stopping`] says to stop.
//! * An [`Operator`] receives messages one at a time ([`Operator::on_message`]), is told when an
//!   input has ended (all of that input's upstreams finished) and, once every input has ended,
//!   gets [`Operator::on_finish`] to emit what it kept back. A sink is an operator with no
//!   outputs. Batch stages (train once every label is in) and streaming stages (track frame by
//!   frame) are the same model.
//!
//! Each operator type describes itself statically through [`OperatorDef`], so a graph is
//! validated — ports, message types, config — before anything is built.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use bytes::Bytes;
use serde::de::DeserializeOwned;

use crate::message::{Header, Message, Payload, SchemaDef, now_ns};

/// Errors an operator returns; the runtime attaches the node and the message being handled.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A declared input or output.
#[derive(Clone, Copy, Debug)]
pub struct PortSpec {
    pub name: &'static str,
    /// The schema name carried; `None` on an input accepts any type.
    pub schema: Option<&'static str>,
    /// The body encoding (MCAP message-encoding name); empty on an any-type input.
    pub encoding: &'static str,
    /// The schema's definition (what a recorder writes beside the messages).
    pub schema_def: fn() -> SchemaDef,
    pub doc: &'static str,
    /// An input a graph may leave unwired (the operator then never hears from it).
    pub optional: bool,
}

impl PortSpec {
    /// A port carrying `T`.
    pub fn of<T: Payload>(name: &'static str, doc: &'static str) -> PortSpec {
        PortSpec {
            name,
            schema: Some(T::SCHEMA),
            encoding: T::ENCODING,
            schema_def: T::schema,
            doc,
            optional: false,
        }
    }
    /// An input accepting any message type.
    pub fn any(name: &'static str, doc: &'static str) -> PortSpec {
        PortSpec {
            name,
            schema: None,
            encoding: "",
            schema_def: SchemaDef::none,
            doc,
            optional: false,
        }
    }
    /// This input may be left unwired.
    pub fn optional(self) -> PortSpec {
        PortSpec {
            optional: true,
            ..self
        }
    }
}

/// The config of an operator that takes none: only an empty (or absent) `config` is accepted.
#[derive(Clone, Copy, Debug, Default, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoConfig {}

/// Which of the two shapes the operator has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    Source,
    Operator,
}

/// A built instance, ready to run on its own thread.
pub enum Instance {
    Source(Box<dyn Source>),
    Operator(Box<dyn Operator>),
}

/// Facts the builder of an instance may use.
#[derive(Clone, Debug)]
pub struct BuildInfo {
    pub node: String,
    /// Index of this instance in its work pool (0 when `workers` is 1).
    pub worker: usize,
    pub workers: usize,
    /// The graph's name.
    pub graph: String,
    /// The streams each input reads, in the graph's order (a recorder needs their schemas).
    pub inputs: Vec<(String, Vec<StreamInfo>)>,
    /// The node's outputs with their schemas.
    pub outputs: Vec<StreamInfo>,
}

/// A stream as the graph declares it.
#[derive(Clone, Debug)]
pub struct StreamInfo {
    /// `<node>/<output>`, as in message headers.
    pub stream: String,
    /// The key expression it travels on over zenoh, `<namespace>/<graph>/<node>/<output>`.
    pub key: String,
    /// The body encoding (MCAP message-encoding name).
    pub encoding: &'static str,
    pub schema: SchemaDef,
}

impl BuildInfo {
    /// Build facts for a single instance outside a graph (tests, tools).
    pub fn solo(node: &str) -> BuildInfo {
        BuildInfo {
            node: node.into(),
            worker: 0,
            workers: 1,
            graph: String::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
        }
    }
}

/// The static description of an operator type.
pub trait OperatorDef: 'static {
    /// The name graphs use, `stage.what` (e.g. `capture.synthetic`).
    const NAME: &'static str;
    /// One line for `psi operators` and `--help`.
    const SUMMARY: &'static str;
    const SHAPE: Shape;
    /// The node's `config:` mapping; an absent `config` deserializes from an empty mapping,
    /// so use `#[serde(default)]` for optional settings and `deny_unknown_fields` for strictness.
    /// Its JSON schema (derive `schemars::JsonSchema`; doc comments become the keys'
    /// descriptions) is how `psi operators NAME` lists every key with its type and default.
    type Config: DeserializeOwned + schemars::JsonSchema + Send + Sync + 'static;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        Vec::new()
    }
    /// Checks that need more than the config's type (ranges, files); located at `config:`.
    fn check(_config: &Self::Config) -> Result<(), String> {
        Ok(())
    }
    fn build(config: &Self::Config, info: &BuildInfo) -> Result<Instance, BoxError>;
}

/// A node with no inputs.
pub trait Source: Send {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError>;
}

/// A node with inputs (and maybe outputs).
///
/// Its callbacks run one at a time, in order, but not always on the same thread: a cheap
/// node fed over the network may handle a message on the transport's receive thread (see
/// `psi_dataflow::runtime`), so keep state in `self`, not in thread-locals.
pub trait Operator: Send {
    fn on_message(&mut self, input: &str, msg: &Message, ctx: &mut Context)
    -> Result<(), BoxError>;
    /// Every upstream of `input` has finished; nothing more will arrive on it.
    fn on_input_end(&mut self, _input: &str, _ctx: &mut Context) -> Result<(), BoxError> {
        Ok(())
    }
    /// Every input has ended; the last chance to emit.
    fn on_finish(&mut self, _ctx: &mut Context) -> Result<(), BoxError> {
        Ok(())
    }
}

/// The sending end of one stream, shared by the instances of a work pool.
pub trait Publisher: Send + Sync {
    /// Send `msg` to every subscriber. Blocks while a `block` subscriber's queue is full,
    /// giving up with [`SendError::Stopped`] once `stop` is set.
    fn publish(&self, msg: &Message, stop: &AtomicBool) -> Result<(), SendError>;
    /// The stream has ended: subscribers see end-of-stream once they have drained it.
    fn finish(&self);
}

/// Progress of a node: items done out of a total (0 when unknown).
#[derive(Debug, Default)]
pub struct Progress {
    pub done: AtomicU64,
    pub total: AtomicU64,
}

/// One output of a node, as its instances see it. Built by a runtime (see
/// [`Context::new`]); clones share the publisher and the counters.
#[derive(Clone)]
pub struct OutputPort {
    pub name: &'static str,
    pub schema: Arc<str>,
    pub encoding: Arc<str>,
    pub stream: Arc<str>,
    pub publisher: Arc<dyn Publisher>,
    /// Shared by the instances of a work pool so sequence numbers have no gaps or repeats.
    pub seq: Arc<AtomicU64>,
    pub bytes: Arc<AtomicU64>,
    /// Held from numbering a message to handing it to the publisher, so the instances of a
    /// work pool publish in sequence order (and with timestamps that never go backwards).
    pub turn: Arc<std::sync::Mutex<()>>,
}

/// What an instance uses to emit and to learn about the run.
pub struct Context {
    node: Arc<str>,
    worker: usize,
    outputs: Vec<OutputPort>,
    stop: Arc<AtomicBool>,
    /// Sources stop producing when the run stops; operators drain what was already produced.
    is_source: bool,
    progress: Arc<Progress>,
    sent: u64,
    /// Time spent blocked in `send` (a full downstream queue), not counted as busy.
    blocked_ns: u64,
    /// While set, sends are kept here (port, body) instead of published: an ordered work
    /// pool releases a job's outputs only when every earlier job's have gone.
    capture: Option<Vec<(usize, Bytes)>>,
}

/// Errors of [`Context::send`] and friends.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    #[error("node `{node}` has no output `{port}`")]
    UnknownOutput { node: String, port: String },
    #[error("output `{port}` of node `{node}` carries `{declared}`, not `{given}`")]
    WrongType {
        node: String,
        port: String,
        declared: String,
        given: &'static str,
    },
    #[error("the run is stopping")]
    Stopped,
    #[error("transport failed on `{stream}`: {reason}")]
    Transport { stream: String, reason: String },
}

impl Context {
    /// A context for one instance of `node`. Runtimes call this; operators only receive one.
    /// `is_source`: sends fail once `stop` is set (operators drain instead).
    pub fn new(
        node: Arc<str>,
        worker: usize,
        outputs: Vec<OutputPort>,
        stop: Arc<AtomicBool>,
        is_source: bool,
        progress: Arc<Progress>,
    ) -> Context {
        Context {
            node,
            worker,
            outputs,
            stop,
            is_source,
            progress,
            sent: 0,
            blocked_ns: 0,
            capture: None,
        }
    }

    /// Messages sent so far through this context.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Nanoseconds spent blocked in sends (a full downstream queue) so far.
    pub fn blocked_ns(&self) -> u64 {
        self.blocked_ns
    }

    /// Keep sends back instead of publishing them, until [`Context::take_held`]: an ordered
    /// work pool releases a job's outputs only once every earlier job's have gone.
    pub fn hold_sends(&mut self) {
        self.capture = Some(Vec::new());
    }

    /// The sends kept back since [`Context::hold_sends`] (output index, body); publishing
    /// resumes.
    pub fn take_held(&mut self) -> Vec<(usize, Bytes)> {
        self.capture.take().unwrap_or_default()
    }

    pub fn node(&self) -> &str {
        &self.node
    }

    /// Index of this instance in its work pool.
    pub fn worker(&self) -> usize {
        self.worker
    }

    /// True once the run is being stopped (an error elsewhere, Ctrl-C). Sources should return
    /// (their sends fail from now on); operators keep receiving what was already produced
    /// until their inputs end, so nothing produced is lost — a long computation may check
    /// this to bail out early.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Report progress: `done` items out of `total` (0 = unknown).
    pub fn progress(&self, done: u64, total: u64) {
        self.progress.done.store(done, Ordering::Relaxed);
        self.progress.total.store(total, Ordering::Relaxed);
    }

    /// Add to the items done (for work pools, where instances share one counter).
    pub fn progress_add(&self, done: u64, total: u64) {
        self.progress.done.fetch_add(done, Ordering::Relaxed);
        if total > 0 {
            self.progress.total.store(total, Ordering::Relaxed);
        }
    }

    fn port(&self, port: &str) -> Result<usize, SendError> {
        self.outputs
            .iter()
            .position(|o| o.name == port)
            .ok_or_else(|| SendError::UnknownOutput {
                node: self.node.to_string(),
                port: port.to_string(),
            })
    }

    /// Encode `value` once and send it on output `port`.
    pub fn send<T: Payload>(&mut self, port: &str, value: &T) -> Result<(), SendError> {
        let i = self.port(port)?;
        if &*self.outputs[i].schema != T::SCHEMA {
            let o = &self.outputs[i];
            return Err(SendError::WrongType {
                node: self.node.to_string(),
                port: port.to_string(),
                declared: o.schema.to_string(),
                given: T::SCHEMA,
            });
        }
        let mut body = Vec::new();
        value.encode(&mut body);
        self.send_index(i, Bytes::from(body))
    }

    /// Send an already-encoded body (of the output's declared type) on `port`, without copying.
    pub fn send_encoded(&mut self, port: &str, body: Bytes) -> Result<(), SendError> {
        let i = self.port(port)?;
        self.send_index(i, body)
    }

    fn send_index(&mut self, i: usize, body: Bytes) -> Result<(), SendError> {
        if let Some(kept) = &mut self.capture {
            kept.push((i, body));
            return Ok(());
        }
        self.publish_now(i, body)
    }

    /// Publish on output `i` now (numbering, timestamp, statistics), bypassing
    /// [`Context::hold_sends`]: how a runtime releases held sends in order.
    pub fn publish_now(&mut self, i: usize, body: Bytes) -> Result<(), SendError> {
        if self.is_source && self.stopping() {
            return Err(SendError::Stopped);
        }
        let o = &self.outputs[i];
        let _turn = o.turn.lock().unwrap_or_else(|p| p.into_inner());
        let msg = Message {
            header: Header {
                stream: o.stream.clone(),
                seq: o.seq.fetch_add(1, Ordering::Relaxed),
                timestamp_ns: now_ns(),
                schema: o.schema.clone(),
                encoding: o.encoding.clone(),
            },
            body,
        };
        o.bytes.fetch_add(msg.body.len() as u64, Ordering::Relaxed);
        self.sent += 1;
        // A blocked source gives up when the run stops; a blocked operator waits for its
        // consumer to drain (it will, or its input ends when the consumer exits).
        static NEVER: AtomicBool = AtomicBool::new(false);
        let give_up = if self.is_source { &*self.stop } else { &NEVER };
        let sent_at = msg.header.timestamp_ns;
        let r = o.publisher.publish(&msg, give_up);
        // The header's timestamp doubles as the start of the wait: one clock read saved.
        self.blocked_ns += now_ns().saturating_sub(sent_at);
        r
    }
}
