//! The `record.mcap` operator: a sink that records every stream wired to its input.

use std::path::PathBuf;

use psi_dataflow::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, PortSpec, Registry,
    Shape,
};
use serde::Deserialize;

use crate::write::{Compression, RecordOptions, Recorder};

/// `record.mcap` config.
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordConfig {
    /// The MCAP file to write (replaced if it exists; its folder is created).
    #[serde(deserialize_with = "psi_dataflow::paths::resolve")]
    pub path: PathBuf,
    /// Chunk compression: `none` (unset), `lz4` or `zstd`.
    #[serde(default)]
    pub compression: Option<Compression>,
    /// Bytes of messages per chunk before it is compressed and written (unset: 4 MiB).
    #[serde(default)]
    pub chunk_size: Option<u64>,
    /// CRC32 of every chunk and of the data section (unset: off; they guard only against
    /// disk corruption and cost about as much as LZ4).
    #[serde(default)]
    pub crcs: Option<bool>,
    /// Close the current chunk at least this often, in seconds, so a writer killed mid-run
    /// loses at most this much of a slow stream (unset: 1 s).
    #[serde(default)]
    pub flush_s: Option<f64>,
}

impl RecordConfig {
    pub fn options(&self) -> RecordOptions {
        let d = RecordOptions::default();
        RecordOptions {
            compression: self.compression.unwrap_or(d.compression),
            chunk_size: self.chunk_size.unwrap_or(d.chunk_size),
            crcs: self.crcs.unwrap_or(d.crcs),
            flush_s: self.flush_s.unwrap_or(d.flush_s),
        }
    }
}

/// `record.mcap`: writes every message of the streams wired to `in` to one MCAP file.
pub struct RecordMcap;

impl OperatorDef for RecordMcap {
    const NAME: &'static str = "record.mcap";
    const SUMMARY: &'static str =
        "record the streams wired to `in` to an MCAP file (one channel per stream, with schemas)";
    const SHAPE: Shape = Shape::Operator;
    type Config = RecordConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::any(
            "in",
            "the streams to record (a list of upstreams)",
        )]
    }
    fn check(c: &RecordConfig) -> Result<(), String> {
        c.options().check().map_err(|e| e.to_string())
    }
    fn build(c: &RecordConfig, info: &BuildInfo) -> Result<Instance, BoxError> {
        if info.workers > 1 {
            return Err(
                "record.mcap writes one file: it cannot be a work pool (workers: 1)".into(),
            );
        }
        let mut recorder = Recorder::create(&c.path, &info.graph, &c.options())?;
        for (_, streams) in &info.inputs {
            for s in streams {
                recorder.add_stream(s)?;
            }
        }
        Ok(Instance::Operator(Box::new(Recording {
            recorder: Some(recorder),
        })))
    }
}

struct Recording {
    recorder: Option<Recorder>,
}

impl Operator for Recording {
    fn on_message(
        &mut self,
        _input: &str,
        msg: &Message,
        _ctx: &mut Context,
    ) -> Result<(), BoxError> {
        match self.recorder.as_mut() {
            Some(r) => Ok(r.write(msg)?),
            None => Err("recording already finished".into()),
        }
    }

    fn on_finish(&mut self, _ctx: &mut Context) -> Result<(), BoxError> {
        if let Some(r) = self.recorder.take() {
            let path = r.path().display().to_string();
            let (n, bytes) = r.finish()?;
            tracing::info!(
                "recorded {n} messages ({}) to {path}",
                crate::inspect::human_bytes(bytes)
            );
        }
        Ok(())
    }
}

/// Register the recording operators.
pub fn register(registry: &mut Registry) {
    registry.register::<RecordMcap>();
}
