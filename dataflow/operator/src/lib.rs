//! `psi-operator`: what an operator of a `psi` graph is, and nothing more.
//!
//! An operator crate depends on this crate alone. It gives:
//!
//! * [`message`] — the [`Header`] + encoded body every stream carries, the [`Payload`] trait a
//!   message type implements (schema name, encoding, codec), and the PSI1 wire format;
//! * [`operator`] — the [`Source`] and [`Operator`] traits, their static description
//!   ([`OperatorDef`]: ports, message types, config) and the [`Context`] they emit through;
//! * [`registry`] — operators by name, with their config parsed and checked before any is
//!   built;
//! * [`yaml`] — the located YAML values configs are read from (errors carry `line:column`).
//!
//! The graph format, the runtime and the transports live above it (`psi-dataflow`,
//! `psi-zenoh`): an operator never sees them, so one operator runs unchanged in a test, in one
//! process or spread over machines.
//!
//! ```
//! use psi_operator::{
//!     BoxError, BuildInfo, Context, Instance, Message, NoConfig, Operator, OperatorDef,
//!     PortSpec, RawBytes, Registry, Shape,
//! };
//!
//! /// Passes every message on unchanged.
//! struct Pass;
//!
//! impl Operator for Pass {
//!     fn on_message(&mut self, _input: &str, msg: &Message, ctx: &mut Context) -> Result<(), BoxError> {
//!         ctx.send_encoded("out", msg.body.clone())?;
//!         Ok(())
//!     }
//! }
//!
//! impl OperatorDef for Pass {
//!     const NAME: &'static str = "example.pass";
//!     const SUMMARY: &'static str = "passes every message on";
//!     const SHAPE: Shape = Shape::Operator;
//!     type Config = NoConfig;
//!     fn inputs() -> Vec<PortSpec> {
//!         vec![PortSpec::of::<RawBytes>("in", "anything")]
//!     }
//!     fn outputs() -> Vec<PortSpec> {
//!         vec![PortSpec::of::<RawBytes>("out", "the same")]
//!     }
//!     fn build(_: &NoConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
//!         Ok(Instance::Operator(Box::new(Pass)))
//!     }
//! }
//!
//! let mut registry = Registry::new();
//! registry.register::<Pass>();
//! assert!(registry.get("example.pass").is_some());
//! ```
//!
//! Crates chosen: `serde-saphyr` reads YAML with locations and safety limits (serde_yaml is
//! archived), `bytes` shares message bodies between subscribers without copying, `strsim`
//! ranks "did you mean" suggestions.

pub mod limits;
pub mod message;
pub mod operator;
pub mod paths;
pub mod registry;
pub mod yaml;

pub use message::{
    Bytes, DecodeError, EncodeError, Header, Message, Payload, RawBytes, SchemaDef, now_ns,
};
pub use operator::{
    BoxError, BuildInfo, Context, Instance, NoConfig, Operator, OperatorDef, OutputPort, PortSpec,
    Progress, Publisher, SendError, Shape, Source, StreamInfo,
};
pub use registry::Registry;
