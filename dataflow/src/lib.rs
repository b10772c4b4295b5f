//! `psi-dataflow`: YAML graphs of typed operators, validated and run.
//!
//! This crate knows nothing of robots or images, nor of networks. It gives:
//!
//! * [`graph`] — the graph file format, strict parsing and validation that reports every
//!   problem at once with `file:line:column` ([`Graph::load`], [`GraphErrors`]), and
//!   overrides (`--set node.config.key=value`) checked like the file;
//! * [`runtime`] — running a graph: bounded queues (`block` / `drop-oldest`), end-of-stream,
//!   work pools, failure propagation, statistics ([`RunReport`]);
//! * [`transport`] — the interface a transport implements ([`Transport`], and
//!   [`DistributedPool`] for work pools spread over processes), and the in-process one,
//!   [`InProc`];
//! * [`bench`](mod@bench) — the throughput/latency benchmark behind `psi bench dataflow`.
//!
//! What an operator is (messages, the `Source`/`Operator` traits, the registry) lives below,
//! in `psi-operator`, re-exported here; the zenoh transport lives above, in `psi-zenoh`.
//!
//! ```no_run
//! use std::sync::Arc;
//! use psi_dataflow::{Graph, InProc, Registry};
//!
//! let registry = Registry::new(); // register your operators here
//! let graph = Graph::load("configs/tracks.yaml".as_ref(), &registry)?;
//! let report = psi_dataflow::run(&graph, &registry, Arc::new(InProc::new()))?;
//! println!("{}", report.table());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Crates chosen: `miette` renders located diagnostics, `flume` gives bounded MPMC channels
//! with timeouts and selection (11 M msg/s measured here).

pub mod bench;
pub mod diag;
pub mod graph;
pub mod overrides;
pub mod queue;
pub mod report;
pub mod runtime;
pub mod transport;

pub use psi_operator::{limits, message, operator, paths, registry, yaml};

pub use diag::{GraphErrors, Problem};
pub use graph::{AddNodeError, EndpointError, Graph, LoadError, NewNode, NodeDef, TransportKind};
pub use overrides::{Override, OverrideError};
pub use psi_operator::{
    BoxError, BuildInfo, Bytes, Context, DecodeError, Header, Instance, Message, NoConfig,
    Operator, OperatorDef, Payload, PortSpec, Publisher, RawBytes, Registry, SchemaDef, SendError,
    Shape, Source, StreamInfo, now_ns,
};
pub use queue::Overflow;
pub use report::RunReport;
pub use runtime::{
    NodeError, Replacement, RunError, RunFailure, RunOptions, Running, StopHandle, run, start,
};
pub use transport::{DistributedPool, InProc, StreamKey, Transport};
