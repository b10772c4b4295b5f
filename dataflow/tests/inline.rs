//! A node running on a network transport's receive thread (see `runtime`'s module docs),
//! tested with a transport whose receive thread is the test's own.

mod common;

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{collected, registry, seq_of};
use psi_dataflow::queue::QueueSender;
use psi_dataflow::runtime::INLINE_WARMUP;
use psi_dataflow::transport::InputKey;
use psi_dataflow::{
    Bytes, Graph, Header, InProc, Message, Publisher, RunOptions, StreamKey, Transport,
};

/// Delivers stream `feed/out` from the test's thread, as a network transport's receive
/// thread would; everything else in process.
#[derive(Default)]
struct Receiving {
    inproc: InProc,
    feeds: Mutex<Vec<QueueSender>>,
}

impl Transport for Receiving {
    fn name(&self) -> &str {
        "receiving"
    }
    fn subscribe(
        &self,
        stream: &StreamKey,
        consumer: &InputKey,
        sink: QueueSender,
    ) -> Result<(), psi_dataflow::transport::TransportError> {
        if stream.node == "feed" {
            self.feeds.lock().unwrap().push(sink);
            return Ok(());
        }
        self.inproc.subscribe(stream, consumer, sink)
    }
    fn publish(
        &self,
        stream: &StreamKey,
    ) -> Result<Arc<dyn Publisher>, psi_dataflow::transport::TransportError> {
        self.inproc.publish(stream)
    }
    fn runs_consumers_inline(&self) -> bool {
        true
    }
}

fn message(seq: u64) -> Message {
    let header = Header {
        stream: "feed/out".into(),
        seq,
        timestamp_ns: 0,
        schema: "psi.RawBytes".into(),
        encoding: "x-psi-raw".into(),
    };
    Message {
        header,
        body: Bytes::from(seq.to_le_bytes().to_vec()),
    }
}

/// Start `yaml` on machine `here`, deliver `count` messages of `feed/out` from a thread named
/// `receive` (1 ms apart, so a cheap consumer is idle when each comes), then end the stream.
fn run_fed(yaml: &str, count: u64) -> Result<psi_dataflow::RunReport, psi_dataflow::RunFailure> {
    let graph =
        Graph::parse(yaml, "test.yaml", &registry()).unwrap_or_else(|e| panic!("{}", e.render()));
    let transport = Arc::new(Receiving::default());
    let options = RunOptions {
        machine: Some("here".into()),
        ..Default::default()
    };
    let running = psi_dataflow::start(&graph, &registry(), transport.clone(), &options)
        .unwrap_or_else(|e| panic!("{e}"));
    let feeds = std::mem::take(&mut *transport.feeds.lock().unwrap());
    std::thread::Builder::new()
        .name("receive".into())
        .spawn(move || {
            let never = AtomicBool::new(false);
            for seq in 0..count {
                for f in &feeds {
                    f.deliver(message(seq), &never).unwrap();
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        })
        .unwrap()
        .join()
        .unwrap();
    running.wait()
}

#[test]
fn a_cheap_idle_consumer_runs_on_the_receive_thread_in_order_and_a_slow_one_never_does() {
    let report = run_fed(
        r#"
name: t
nodes:
  - {id: feed, operator: test.count, machine: remote, config: {count: 1}}
  - {id: fast, operator: test.collect, machine: here, config: {slot: inline-fast}, inputs: {in: feed/out}}
  - {id: slow, operator: test.collect, machine: here, config: {slot: inline-slow, delay_us: 2000}, inputs: {in: feed/out}}
"#,
        120,
    )
    .unwrap();
    for slot in ["inline-fast", "inline-slow"] {
        let c = collected(slot);
        let seqs: Vec<u64> = c.messages.iter().map(|m| seq_of(&m.3)).collect();
        assert_eq!(
            seqs,
            (0..120).collect::<Vec<_>>(),
            "{slot}: every message, in order"
        );
        assert!(
            c.finished && c.ended == ["in"],
            "{slot}: the input ended and the node finished"
        );
    }
    let fast = collected("inline-fast").threads;
    let warmup = INLINE_WARMUP as usize;
    assert!(
        fast[..warmup].iter().all(|t| t == "fast"),
        "the first {warmup} on the node's own thread: {fast:?}"
    );
    assert!(
        fast[warmup..].iter().any(|t| t == "receive"),
        "later ones on the receive thread: {fast:?}"
    );
    let slow = collected("inline-slow").threads;
    assert!(
        slow.iter().all(|t| t == "slow"),
        "a node slower than the budget stays on its thread: {slow:?}"
    );
    assert_eq!(report.node("fast").unwrap().received, 120);
}

#[test]
fn a_failure_on_the_receive_thread_fails_the_run_naming_node_and_message() {
    let failure = run_fed(
        r#"
name: t
nodes:
  - {id: feed, operator: test.count, machine: remote, config: {count: 1}}
  - {id: brittle, operator: test.fail, machine: here, config: {at: 60}, inputs: {in: feed/out}}
"#,
        100,
    )
    .unwrap_err();
    let text = failure.error.to_string();
    assert!(
        text.contains("node `brittle` failed on message #60 of stream `feed/out`"),
        "{text}"
    );
}
