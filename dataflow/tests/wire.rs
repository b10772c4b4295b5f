//! The transport interface, proven with a transport written outside the crate that forces
//! every message through encode → bytes → decode (what a network transport does).

mod common;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use common::{collected, registry, seq_of};
use psi_dataflow::queue::QueueSender;
use psi_dataflow::transport::{InputKey, TransportError};
use psi_dataflow::{Bytes, Graph, InProc, Message, Publisher, SendError, StreamKey, Transport};

/// Like a network transport: subscribers get a fresh decode of the wire frame, never the
/// producer's buffer.
#[derive(Default)]
struct WireTransport {
    subscriptions: Mutex<HashMap<StreamKey, Vec<QueueSender>>>,
    frames: Arc<AtomicU64>,
}

struct WirePublisher {
    sinks: RwLock<Vec<QueueSender>>,
    frames: Arc<AtomicU64>,
}

impl Transport for WireTransport {
    fn name(&self) -> &str {
        "wire-test"
    }
    fn subscribe(
        &self,
        stream: &StreamKey,
        _consumer: &InputKey,
        sink: QueueSender,
    ) -> Result<(), TransportError> {
        self.subscriptions
            .lock()
            .unwrap()
            .entry(stream.clone())
            .or_default()
            .push(sink);
        Ok(())
    }
    fn publish(&self, stream: &StreamKey) -> Result<Arc<dyn Publisher>, TransportError> {
        let sinks = self
            .subscriptions
            .lock()
            .unwrap()
            .remove(stream)
            .unwrap_or_default();
        Ok(Arc::new(WirePublisher {
            sinks: RwLock::new(sinks),
            frames: self.frames.clone(),
        }))
    }
}

impl Publisher for WirePublisher {
    fn publish(&self, msg: &Message, give_up: &AtomicBool) -> Result<(), SendError> {
        let frame = msg.to_wire().map_err(|e| SendError::Transport {
            stream: msg.header.stream.to_string(),
            reason: e.to_string(),
        })?;
        for sink in self.sinks.read().unwrap().iter() {
            let decoded = Message::from_wire(Bytes::copy_from_slice(&frame)).map_err(|e| {
                SendError::Transport {
                    stream: msg.header.stream.to_string(),
                    reason: e.to_string(),
                }
            })?;
            self.frames.fetch_add(1, Ordering::Relaxed);
            sink.push(decoded, give_up)?;
        }
        Ok(())
    }
    fn finish(&self) {
        self.sinks.write().unwrap().clear();
    }
}

const GRAPH: &str = r#"
name: wire
nodes:
  - {id: src, operator: test.count, config: {count: 300, size: 256, seed: 3}}
  - {id: pass, operator: test.pass, inputs: {in: src/out}}
  - id: join
    operator: test.collect2
    config: {slot: SLOT}
    inputs: {a: pass/out, b: {from: src/out, queue: 4}}
"#;

#[test]
fn a_graph_runs_unchanged_over_a_wire_transport_with_the_same_results() {
    let reg = registry();
    let run = |slot: &str, transport: Arc<dyn Transport>| {
        let g = Graph::parse(&GRAPH.replace("SLOT", slot), "wire.yaml", &reg).unwrap();
        psi_dataflow::run(&g, &reg, transport).unwrap();
        let mut m = collected(slot).messages;
        m.sort_by_key(|(input, _, seq, _)| (input.clone(), *seq));
        m
    };
    let wire = Arc::new(WireTransport::default());
    let over_wire = run("wire", wire.clone());
    let in_proc = run("inproc", Arc::new(InProc::new()));
    assert_eq!(over_wire.len(), 600);
    // src→pass, src→join.b, pass→join.a: 300 deliveries each.
    assert_eq!(
        wire.frames.load(Ordering::Relaxed),
        900,
        "every delivery went through the codec"
    );
    // Same inputs, streams, sequence numbers and bytes.
    assert_eq!(over_wire, in_proc);
    let seqs: Vec<u64> = over_wire
        .iter()
        .filter(|m| m.0 == "a")
        .map(|m| seq_of(&m.3))
        .collect();
    assert_eq!(seqs, (0..300).collect::<Vec<_>>());
}
