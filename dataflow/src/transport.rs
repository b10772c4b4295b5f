//! The transport interface, and the in-process transport.
//!
//! The runtime asks a transport for two things: deliver a stream into a local input queue
//! ([`Transport::subscribe`], once per upstream edge), and carry a local output
//! ([`Transport::publish`]). Operators never see the transport, so a graph runs unchanged over
//! [`InProc`] (channels inside one process) or over a network transport: those encode each
//! message with [`Message::to_wire`](crate::Message::to_wire) and push what they receive into
//! the same [`QueueSender`]s, which apply the input's overflow policy.
//!
//! Order of calls: every local `subscribe` happens before any `publish`, so a transport can
//! wire publishers to their subscribers when they are opened.

use std::collections::HashMap;
use std::fmt;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use crate::message::{Header, Message};
use crate::operator::{Publisher, SendError};
use crate::queue::QueueSender;

/// Names one output stream of a graph.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StreamKey {
    pub graph: String,
    pub node: String,
    pub output: String,
}

impl StreamKey {
    /// The zenoh key expression of this stream: `<namespace>/<graph>/<node>/<output>`.
    pub fn key_expr(&self, namespace: &str) -> String {
        format!("{namespace}/{}/{}/{}", self.graph, self.node, self.output)
    }
}

impl fmt::Display for StreamKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.node, self.output)
    }
}

/// A transport failure while setting up.
#[derive(Debug, thiserror::Error)]
#[error("transport `{transport}`: {reason}")]
pub struct TransportError {
    pub transport: String,
    pub reason: String,
}

/// Carries streams between nodes. See the module docs for the calling order.
pub trait Transport: Send + Sync {
    fn name(&self) -> &str;
    /// Deliver every message of `stream` into `sink` (the queue of input `consumer`); drop
    /// `sink` when the stream ends.
    fn subscribe(
        &self,
        stream: &StreamKey,
        consumer: &InputKey,
        sink: QueueSender,
    ) -> Result<(), TransportError>;
    /// Carry the local output `stream`.
    fn publish(&self, stream: &StreamKey) -> Result<Arc<dyn Publisher>, TransportError>;
    /// Called after every `subscribe` and `publish`, before any node runs: a network
    /// transport announces itself and waits for the other processes of the graph here.
    fn start(&self) -> Result<(), TransportError> {
        Ok(())
    }
    /// A failure noticed while running (a peer vanished, a corrupt sample); checked at the end.
    fn take_error(&self) -> Option<TransportError> {
        None
    }
    /// Called once every local node has finished: a network transport makes sure what it
    /// sent has reached the other processes before this one exits.
    fn finish(&self) {}
    /// The distributed work pool `node`'s input is spread over, if this transport spreads it
    /// over several processes; ordering its results is then the pool's job, not the local
    /// runtime's. Asked once per node when the run starts.
    fn distributed_pool(&self, _node: &str) -> Option<Arc<dyn DistributedPool>> {
        None
    }
    /// Whether this transport delivers with [`QueueSender::deliver`] from its own receive
    /// threads, so the runtime may let those run cheap consumers (see `runtime`'s docs). The
    /// in-process transport does not: its deliveries run on the producer's thread, which has
    /// its own work to do.
    fn runs_consumers_inline(&self) -> bool {
        false
    }
    /// How long an idle consumer spins before it sleeps on its queue, unless the run says
    /// (see [`crate::RunOptions::spin`]).
    fn idle_spin(&self) -> Duration {
        DEFAULT_SPIN
    }
}

/// The local end of a distributed work pool, as the runtime sees it: the transport leases
/// jobs (input messages) to this process and must know which job the outputs sent from an
/// `on_message` belong to, and when a job is done.
pub trait DistributedPool: Send + Sync {
    /// An instance is about to handle the job `header` (on the thread that will call
    /// `on_message`, so the pool may tie that thread's sends to the job).
    fn job_begin(&self, header: &Header);
    /// That job has been handled without error.
    fn job_done(&self, header: &Header);
}

/// An idle consumer's spin in process: a message that comes within it is taken in about a
/// microsecond instead of a thread wake-up (tens of µs on a VM).
pub const DEFAULT_SPIN: Duration = Duration::from_micros(50);

/// Names one input of a node: the consumer end of an edge.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct InputKey {
    pub node: String,
    pub input: String,
}

/// Channels inside one process. A message's body is shared by all subscribers, never copied.
#[derive(Default)]
pub struct InProc {
    subscriptions: Mutex<HashMap<StreamKey, Vec<QueueSender>>>,
}

impl InProc {
    pub fn new() -> InProc {
        InProc::default()
    }
}

impl Transport for InProc {
    fn name(&self) -> &str {
        "inproc"
    }

    fn subscribe(
        &self,
        stream: &StreamKey,
        _consumer: &InputKey,
        sink: QueueSender,
    ) -> Result<(), TransportError> {
        self.subscriptions
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry(stream.clone())
            .or_default()
            .push(sink);
        Ok(())
    }

    fn publish(&self, stream: &StreamKey) -> Result<Arc<dyn Publisher>, TransportError> {
        let sinks = self
            .subscriptions
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(stream)
            .unwrap_or_default();
        Ok(Arc::new(InProcPublisher {
            sinks: RwLock::new(sinks),
        }))
    }
}

struct InProcPublisher {
    sinks: RwLock<Vec<QueueSender>>,
}

impl Publisher for InProcPublisher {
    fn publish(&self, msg: &Message, stop: &AtomicBool) -> Result<(), SendError> {
        let sinks = self.sinks.read().unwrap_or_else(|e| e.into_inner());
        if let [only] = sinks.as_slice() {
            return only.push(msg.clone(), stop);
        }
        for sink in sinks.iter() {
            sink.push(msg.clone(), stop)?;
        }
        Ok(())
    }

    fn finish(&self) {
        self.sinks
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
    }
}
