//! `psi-dataflow`: typed, encoded messages moving between operators of a YAML graph.
//!
//! This crate knows nothing of robots or images. It gives:
//!
//! * [`graph`] — the graph file format, strict parsing and validation that reports every
//!   problem at once with `file:line:column` ([`Graph::load`], [`GraphErrors`]);
//! * [`operator`] — the [`Source`] and [`Operator`] traits, their static description
//!   ([`OperatorDef`]: ports, message types, config) and the [`Context`] they emit through;
//! * [`registry`] — built-in operators by name;
//! * [`message`] — the header + encoded body every stream carries, and its wire format;
//! * [`transport`] — the interface a transport implements ([`Transport`]), and [`InProc`];
//! * [`zenoh`] — the zenoh transport: one graph over many processes and machines;
//! * [`runtime`] — running a graph: bounded queues (`block` / `drop-oldest`), end-of-stream,
//!   work pools, failure propagation, statistics ([`RunReport`]);
//! * [`bench`](mod@bench) — the throughput/latency benchmark behind `psi bench dataflow`.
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
//! Crates chosen: `serde-saphyr` reads YAML with locations and safety limits (serde_yaml is
//! archived), `miette` renders located diagnostics, `flume` gives bounded MPMC channels with
//! timeouts and selection (11 M msg/s measured here), `bytes` shares message bodies without
//! copying.

pub mod bench;
pub mod diag;
pub mod graph;
pub mod message;
pub mod operator;
pub mod queue;
pub mod registry;
pub mod report;
pub mod runtime;
pub mod transport;
pub mod yaml;
pub mod zenoh;

pub use crate::zenoh::{ZenohOverrides, ZenohTransport};
pub use diag::{GraphErrors, Problem};
pub use graph::{Graph, LoadError, NewNode, NodeDef, TransportKind};
pub use message::{Bytes, DecodeError, Header, Message, Payload, RawBytes, SchemaDef, now_ns};
pub use operator::{
    BoxError, BuildInfo, Context, Instance, NoConfig, Operator, OperatorDef, PortSpec, SendError,
    Shape, Source, StreamInfo,
};
pub use queue::Overflow;
pub use registry::Registry;
pub use report::RunReport;
pub use runtime::{
    NodeError, Replacement, RunError, RunFailure, RunOptions, Running, StopHandle, run, start,
};
pub use transport::{InProc, Publisher, StreamKey, Transport};
