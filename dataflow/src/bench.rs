//! The dataflow benchmark (`psi bench dataflow`): throughput and latency between two
//! operators, through the real graph parser, runtime, queues and transport.
//!
//! `bench.source` sends `count` messages of `size` bytes, all sharing one pre-encoded body
//! (the producer encodes once; what is measured is the cost of moving a message, not of
//! making it). `bench.sink` records, for each message, now − the header's timestamp, and
//! leaves the samples in a process-wide slot named by its config, where the benchmark reads them.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::Graph;
use crate::message::{Bytes, Message, RawBytes, now_ns};
use crate::operator::{
    BoxError, BuildInfo, Context, Instance, Operator, OperatorDef, PortSpec, Shape, Source,
};
use crate::registry::Registry;
use crate::runtime::{RunOptions, start};
use crate::transport::{InProc, Transport};

fn slots() -> &'static Mutex<HashMap<String, Vec<u64>>> {
    static SLOTS: OnceLock<Mutex<HashMap<String, Vec<u64>>>> = OnceLock::new();
    SLOTS.get_or_init(Default::default)
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// Body size in bytes.
    pub size: usize,
    /// Messages to send.
    pub count: u64,
    /// Pause between sends in µs (0: back to back).
    #[serde(default)]
    pub interval_us: u64,
    /// Write each message's sequence number into its first 8 bytes (then every body differs;
    /// costs a copy per message).
    #[serde(default)]
    pub numbered: bool,
}

/// `bench.source`: `count` messages of `size` bytes.
pub struct BenchSource;

impl OperatorDef for BenchSource {
    const NAME: &'static str = "bench.source";
    const SUMMARY: &'static str =
        "benchmark source: `count` messages of `size` bytes sharing one body";
    const SHAPE: Shape = Shape::Source;
    type Config = SourceConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "opaque bytes")]
    }
    fn build(c: &SourceConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Source(Box::new(SourceImpl {
            body: Bytes::from(vec![0xA5u8; c.size]),
            count: c.count,
            interval: Duration::from_micros(c.interval_us),
            numbered: c.numbered,
        })))
    }
}

struct SourceImpl {
    body: Bytes,
    count: u64,
    interval: Duration,
    numbered: bool,
}

impl Source for SourceImpl {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let start = Instant::now();
        for i in 0..self.count {
            if !self.interval.is_zero() {
                let due = start + self.interval * i as u32;
                while Instant::now() < due {
                    std::hint::spin_loop();
                }
            }
            if self.numbered {
                let mut b = self.body.to_vec();
                b.resize(b.len().max(8), 0);
                b[..8].copy_from_slice(&i.to_le_bytes());
                ctx.send_encoded("out", Bytes::from(b))?;
            } else {
                ctx.send_encoded("out", self.body.clone())?;
            }
            if i % 1024 == 0 {
                ctx.progress(i, self.count);
            }
        }
        ctx.progress(self.count, self.count);
        Ok(())
    }
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SinkConfig {
    /// Where the latency samples go (read back with [`take_samples`]).
    pub slot: String,
    /// Expected message count (preallocates the samples).
    #[serde(default)]
    pub expect: usize,
    /// Also write what arrived to this JSON file: the count, the headers' sequence numbers in
    /// arrival order, how often a timestamp went backwards and, for numbered bodies, the
    /// source's numbers in arrival order (to check exactly-once delivery from outside).
    #[serde(default)]
    pub out: Option<std::path::PathBuf>,
}

/// `bench.sink`: records per-message latency.
pub struct BenchSink;

impl OperatorDef for BenchSink {
    const NAME: &'static str = "bench.sink";
    const SUMMARY: &'static str =
        "benchmark sink: records each message's latency since it was sent";
    const SHAPE: Shape = Shape::Operator;
    type Config = SinkConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::any("in", "any stream")]
    }
    fn build(c: &SinkConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(SinkImpl {
            slot: c.slot.clone(),
            samples: Vec::with_capacity(c.expect),
            out: c.out.clone(),
            numbers: Vec::new(),
            seqs: Vec::new(),
            stamps_backwards: 0,
            last_stamp_ns: 0,
            first_sent_ns: 0,
            last_received_ns: 0,
        })))
    }
}

struct SinkImpl {
    slot: String,
    samples: Vec<u64>,
    out: Option<std::path::PathBuf>,
    numbers: Vec<u64>,
    /// The header's sequence number of each message, in arrival order.
    seqs: Vec<u64>,
    /// Messages whose header timestamp is earlier than the previous message's.
    stamps_backwards: u64,
    last_stamp_ns: u64,
    first_sent_ns: u64,
    last_received_ns: u64,
}

impl Operator for SinkImpl {
    fn on_message(&mut self, _: &str, msg: &Message, _: &mut Context) -> Result<(), BoxError> {
        let now = now_ns();
        self.samples
            .push(now.saturating_sub(msg.header.timestamp_ns));
        if self.first_sent_ns == 0 {
            self.first_sent_ns = msg.header.timestamp_ns;
        }
        self.last_received_ns = now;
        if msg.header.timestamp_ns < self.last_stamp_ns {
            self.stamps_backwards += 1;
        }
        self.last_stamp_ns = msg.header.timestamp_ns;
        if self.out.is_some() {
            self.seqs.push(msg.header.seq);
        }
        if self.out.is_some() && msg.body.len() >= 8 {
            self.numbers.push(u64::from_le_bytes(
                msg.body[..8].try_into().unwrap_or([0; 8]),
            ));
        }
        Ok(())
    }
    fn on_finish(&mut self, _: &mut Context) -> Result<(), BoxError> {
        if let Some(path) = &self.out {
            let mut sorted = self.samples.clone();
            sorted.sort_unstable();
            let json = serde_json::json!({
                "count": self.samples.len(),
                "numbers": self.numbers,
                "seqs": self.seqs,
                "stamps_backwards": self.stamps_backwards,
                "p50_us": percentile(&sorted, 0.5),
                "p99_us": percentile(&sorted, 0.99),
                "first_sent_ns": self.first_sent_ns,
                "last_received_ns": self.last_received_ns,
            });
            std::fs::write(path, json.to_string())
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
        slots()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(self.slot.clone(), std::mem::take(&mut self.samples));
        Ok(())
    }
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkConfig {
    /// Simulated cost of one job, µs.
    pub work_us: u64,
    /// Burn the CPU for that long instead of sleeping (a compute-bound job).
    #[serde(default)]
    pub spin: bool,
}

/// `bench.work`: forwards each message after `work_us` — the job of a work-pool benchmark.
pub struct BenchWork;

impl OperatorDef for BenchWork {
    const NAME: &'static str = "bench.work";
    const SUMMARY: &'static str = "benchmark job: forwards each message after `work_us` µs";
    const SHAPE: Shape = Shape::Operator;
    type Config = WorkConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("in", "opaque bytes")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "the same bytes")]
    }
    fn build(c: &WorkConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        struct Work(Duration, bool);
        impl Operator for Work {
            fn on_message(
                &mut self,
                _: &str,
                msg: &Message,
                ctx: &mut Context,
            ) -> Result<(), BoxError> {
                if self.1 {
                    let t = Instant::now();
                    while t.elapsed() < self.0 {
                        std::hint::spin_loop();
                    }
                } else {
                    std::thread::sleep(self.0);
                }
                ctx.send_encoded("out", msg.body.clone())?;
                Ok(())
            }
        }
        Ok(Instance::Operator(Box::new(Work(
            Duration::from_micros(c.work_us),
            c.spin,
        ))))
    }
}

/// Latency samples (ns) a `bench.sink` left in `slot`.
pub fn take_samples(slot: &str) -> Vec<u64> {
    slots()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .remove(slot)
        .unwrap_or_default()
}

/// Register the benchmark operators.
pub fn register(r: &mut Registry) {
    r.register::<BenchSource>()
        .register::<BenchSink>()
        .register::<BenchWork>();
}

/// One line of the benchmark table.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub size: usize,
    pub messages: u64,
    pub msgs_per_s: f64,
    pub mib_per_s: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchPlan {
    pub sizes: Vec<usize>,
    /// Messages for the throughput run of each size.
    pub throughput_count: u64,
    /// Messages for the latency run (paced at `latency_interval_us`).
    pub latency_count: u64,
    pub latency_interval_us: u64,
    pub spin: Duration,
}

impl Default for BenchPlan {
    fn default() -> Self {
        BenchPlan {
            sizes: vec![64, 64 * 1024, 1200 * 1024],
            throughput_count: 200_000,
            latency_count: 20_000,
            latency_interval_us: 50,
            spin: crate::transport::DEFAULT_SPIN,
        }
    }
}

fn run_case(
    size: usize,
    count: u64,
    interval_us: u64,
    spin: Duration,
    make_transport: &dyn Fn() -> Arc<dyn Transport>,
) -> Result<(Duration, Vec<u64>), BoxError> {
    let slot = format!("bench-{size}-{count}-{interval_us}");
    let yaml = format!(
        "name: bench\nnodes:\n  - id: src\n    operator: bench.source\n    config: {{size: {size}, count: {count}, interval_us: {interval_us}}}\n  - id: sink\n    operator: bench.sink\n    config: {{slot: {slot}, expect: {count}}}\n    inputs: {{in: {{from: src/out, queue: 64}}}}\n"
    );
    let mut registry = Registry::new();
    register(&mut registry);
    let graph = Graph::parse(&yaml, "bench.yaml", &registry).map_err(|e| e.to_string())?;
    let t = Instant::now();
    let running = start(
        &graph,
        &registry,
        make_transport(),
        &RunOptions {
            machine: None,
            spin: Some(spin),
            ..RunOptions::default()
        },
    )?;
    running.wait()?;
    Ok((t.elapsed(), take_samples(&slot)))
}

/// The `p` quantile of sorted nanosecond samples, in µs (NaN when empty).
pub fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// Run the plan over the in-process transport.
pub fn run(plan: &BenchPlan) -> Result<Vec<BenchRow>, BoxError> {
    run_with(plan, &|| Arc::new(InProc::new()))
}

/// Run the plan over any transport.
pub fn run_with(
    plan: &BenchPlan,
    make_transport: &dyn Fn() -> Arc<dyn Transport>,
) -> Result<Vec<BenchRow>, BoxError> {
    let mut rows = Vec::new();
    for &size in &plan.sizes {
        let (elapsed, _) = run_case(size, plan.throughput_count, 0, plan.spin, make_transport)?;
        let (_, mut lat) = run_case(
            size,
            plan.latency_count,
            plan.latency_interval_us,
            plan.spin,
            make_transport,
        )?;
        lat.sort_unstable();
        let secs = elapsed.as_secs_f64();
        rows.push(BenchRow {
            size,
            messages: plan.throughput_count,
            msgs_per_s: plan.throughput_count as f64 / secs,
            mib_per_s: plan.throughput_count as f64 * size as f64 / secs / (1024.0 * 1024.0),
            p50_us: percentile(&lat, 0.50),
            p99_us: percentile(&lat, 0.99),
            max_us: lat.last().map(|&m| m as f64 / 1000.0).unwrap_or(f64::NAN),
        });
    }
    Ok(rows)
}

/// The table `psi bench dataflow` prints.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:>10}  {:>10}  {:>12}  {:>12}  {:>9}  {:>9}  {:>9}\n",
        "size", "messages", "msg/s", "MiB/s", "p50 µs", "p99 µs", "max µs"
    );
    for r in rows {
        s.push_str(&format!(
            "{:>10}  {:>10}  {:>12.0}  {:>12.1}  {:>9.1}  {:>9.1}  {:>9.1}\n",
            crate::report::human_bytes(r.size as u64),
            r.messages,
            r.msgs_per_s,
            r.mib_per_s,
            r.p50_us,
            r.p99_us,
            r.max_us
        ));
    }
    s
}
