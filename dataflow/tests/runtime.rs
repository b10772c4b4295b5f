//! The in-process runtime, tested from the outside.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{collected, registry, seq_of};
use psi_dataflow::runtime::During;
use psi_dataflow::{Graph, InProc, RunError, RunOptions};

fn graph(yaml: &str) -> Graph {
    Graph::parse(yaml, "test.yaml", &registry()).unwrap_or_else(|e| panic!("{}", e.render()))
}

fn run(yaml: &str) -> Result<psi_dataflow::RunReport, psi_dataflow::RunFailure> {
    psi_dataflow::run(&graph(yaml), &registry(), Arc::new(InProc::new()))
}

#[test]
fn block_is_lossless_under_a_slow_consumer() {
    let report = run(r#"
name: t
nodes:
  - {id: src, operator: test.count, config: {count: 400, size: 32}}
  - id: slow
    operator: test.pass
    config: {delay_us: 200}
    inputs: {in: {from: src/out, queue: 2, overflow: block}}
  - {id: sink, operator: test.collect, config: {slot: block}, inputs: {in: slow/out}}
"#)
    .unwrap();
    let c = collected("block");
    let seqs: Vec<u64> = c.messages.iter().map(|m| seq_of(&m.3)).collect();
    assert_eq!(
        seqs,
        (0..400).collect::<Vec<_>>(),
        "every message, in order"
    );
    assert_eq!(report.stream("src/out").unwrap().messages, 400);
    assert_eq!(report.stream("src/out").unwrap().drops, 0);
    assert_eq!(report.node("slow").unwrap().received, 400);
    assert!(c.finished);
}

#[test]
fn drop_oldest_counts_what_it_drops() {
    let report = run(r#"
name: t
nodes:
  - {id: src, operator: test.count, config: {count: 3000}}
  - id: sink
    operator: test.collect
    config: {slot: drops, delay_us: 300}
    inputs: {in: {from: src/out, queue: 4, overflow: drop-oldest}}
"#)
    .unwrap();
    let c = collected("drops");
    let drops = report.stream("src/out").unwrap().drops;
    assert!(
        drops > 0,
        "a 300 µs consumer behind a 4-slot queue must drop"
    );
    assert_eq!(
        c.messages.len() as u64 + drops,
        3000,
        "received + dropped = sent"
    );
    // What arrives is in order, and the newest message always survives.
    let seqs: Vec<u64> = c.messages.iter().map(|m| m.2).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(*seqs.last().unwrap(), 2999);
}

#[test]
fn end_of_stream_crosses_fan_out_and_fan_in() {
    let report = run(r#"
name: t
nodes:
  - {id: a, operator: test.count, config: {count: 100}}
  - {id: b, operator: test.count, config: {count: 30}}
  - {id: left, operator: test.pass, inputs: {in: a/out}}
  - {id: right, operator: test.pass, config: {delay_us: 50}, inputs: {in: a/out}}
  - id: join
    operator: test.collect2
    config: {slot: fan}
    inputs:
      a: [left/out, right/out]
      b: b/out
"#)
    .unwrap();
    let c = collected("fan");
    let on_a = c.messages.iter().filter(|m| m.0 == "a").count();
    let on_b = c.messages.iter().filter(|m| m.0 == "b").count();
    assert_eq!((on_a, on_b), (200, 30));
    let mut ended = c.ended.clone();
    ended.sort();
    assert_eq!(
        ended,
        vec!["a", "b"],
        "each input ends once, after all its upstreams"
    );
    assert!(c.finished);
    assert_eq!(report.stream("a/out").unwrap().subscribers, 2);
}

#[test]
fn a_failing_node_stops_the_run_and_is_named() {
    let t = Instant::now();
    let failure = run(r#"
name: t
nodes:
  - {id: src, operator: test.forever}
  - {id: breaker, operator: test.fail, config: {at: 5}, inputs: {in: src/out}}
  - {id: sink, operator: test.collect, config: {slot: fail}, inputs: {in: breaker/out}}
"#)
    .unwrap_err();
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "the other nodes shut down"
    );
    let RunError::Node(e) = &failure.error else {
        panic!("{:?}", failure.error)
    };
    assert_eq!(e.node, "breaker");
    assert!(!e.panicked);
    assert_eq!(
        e.during,
        During::Message {
            input: "in".into(),
            stream: "src/out".into(),
            seq: 5
        }
    );
    let text = failure.error.to_string();
    assert!(
        text.contains("`breaker`") && text.contains("#5") && text.contains("deliberate failure"),
        "{text}"
    );
    // What was produced before the failure is kept and reported.
    assert_eq!(collected("fail").messages.len(), 5);
    assert!(
        collected("fail").finished,
        "downstream drained and finished normally"
    );
    assert!(failure.report.stream("src/out").unwrap().messages >= 6);
}

#[test]
fn a_panicking_node_is_reported_as_such() {
    let failure = run(r#"
name: t
nodes:
  - {id: src, operator: test.count, config: {count: 50}}
  - {id: boom, operator: test.fail, config: {at: 7, panic: true}, inputs: {in: src/out}}
"#)
    .unwrap_err();
    let RunError::Node(e) = &failure.error else {
        panic!("{:?}", failure.error)
    };
    assert!(
        e.panicked && e.node == "boom" && e.cause.contains("deliberate panic at 7"),
        "{e}"
    );
}

#[test]
fn a_node_that_cannot_be_built_fails_before_anything_runs() {
    let err = psi_dataflow::start(
        &graph("name: t\nnodes:\n  - {id: model, operator: test.badbuild}\n  - {id: s, operator: test.collect, config: {slot: bb}, inputs: {in: model/out}}\n"),
        &registry(),
        Arc::new(InProc::new()),
        &RunOptions::default(),
    )
    .err()
    .expect("build fails");
    let text = err.to_string();
    assert!(
        text.contains("`model`") && text.contains("weights.safetensors"),
        "{text}"
    );
}

#[test]
fn stop_handle_interrupts_cleanly() {
    let g = graph(
        "name: t\nnodes:\n  - {id: src, operator: test.forever}\n  - {id: s, operator: test.collect, config: {slot: stop}, inputs: {in: src/out}}\n",
    );
    let running = psi_dataflow::start(
        &g,
        &registry(),
        Arc::new(InProc::new()),
        &RunOptions::default(),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(50));
    running.stop_handle().stop();
    let failure = running.wait().unwrap_err();
    assert!(matches!(failure.error, RunError::Interrupted));
    assert!(failure.report.stream("src/out").unwrap().messages > 0);
}

#[test]
fn work_pool_shares_the_messages_and_reports_per_worker_counts() {
    let report = run(r#"
name: t
nodes:
  - {id: src, operator: test.count, config: {count: 300}}
  - {id: pool, operator: test.pass, workers: 3, config: {delay_us: 100}, inputs: {in: src/out}}
  - {id: sink, operator: test.collect, config: {slot: pool}, inputs: {in: pool/out}}
"#)
    .unwrap();
    let mut seqs: Vec<u64> = collected("pool")
        .messages
        .iter()
        .map(|m| seq_of(&m.3))
        .collect();
    seqs.sort();
    assert_eq!(
        seqs,
        (0..300).collect::<Vec<_>>(),
        "each message handled exactly once"
    );
    let n = report.node("pool").unwrap();
    assert_eq!(n.received_per_worker.len(), 3);
    assert_eq!(n.received_per_worker.iter().sum::<u64>(), 300);
    // The pool's output stream numbers its messages without gaps.
    let mut out: Vec<u64> = collected("pool").messages.iter().map(|m| m.2).collect();
    out.sort();
    assert_eq!(out, (0..300).collect::<Vec<_>>());
}

#[test]
fn same_graph_and_seed_give_the_same_outputs() {
    let yaml = |slot: &str, seed: u64| {
        format!(
            "name: t\nnodes:\n  - {{id: src, operator: test.count, config: {{count: 200, size: 64, seed: {seed}}}}}\n  - {{id: p, operator: test.pass, inputs: {{in: src/out}}}}\n  - {{id: s, operator: test.collect, config: {{slot: {slot}}}, inputs: {{in: p/out}}}}\n"
        )
    };
    run(&yaml("det1", 9)).unwrap();
    run(&yaml("det2", 9)).unwrap();
    run(&yaml("det3", 10)).unwrap();
    let bodies = |s: &str| {
        collected(s)
            .messages
            .into_iter()
            .map(|m| m.3)
            .collect::<Vec<_>>()
    };
    assert_eq!(bodies("det1"), bodies("det2"));
    assert_ne!(bodies("det1"), bodies("det3"));
}

#[test]
fn subscribers_share_one_body_without_copying() {
    // Two subscribers of one stream receive the same buffer (same address), not copies.
    run(r#"
name: t
nodes:
  - {id: src, operator: test.count, config: {count: 10, size: 100000}}
  - {id: x, operator: test.collect, config: {slot: zc1}, inputs: {in: src/out}}
  - {id: y, operator: test.collect, config: {slot: zc2}, inputs: {in: src/out}}
"#)
    .unwrap();
    let (a, b) = (collected("zc1"), collected("zc2"));
    for (m, n) in a.messages.iter().zip(&b.messages) {
        assert_eq!(m.3.as_ptr(), n.3.as_ptr());
    }
    assert_eq!(a.messages.len(), 10);
}

#[test]
fn an_ordered_pool_emits_in_input_order() {
    let yaml = |slot: &str, ordered: bool| {
        format!(
            "name: t\nnodes:\n  - {{id: src, operator: test.count, config: {{count: 120}}}}\n  - {{id: pool, operator: test.pass, workers: 3, ordered: {ordered}, config: {{jitter_us: 2000}}, inputs: {{in: src/out}}}}\n  - {{id: sink, operator: test.collect, config: {{slot: {slot}}}, inputs: {{in: pool/out}}}}\n"
        )
    };
    run(&yaml("ordered", true)).unwrap();
    let seqs: Vec<u64> = collected("ordered")
        .messages
        .iter()
        .map(|m| seq_of(&m.3))
        .collect();
    assert_eq!(seqs, (0..120).collect::<Vec<_>>(), "results in input order");
    // Without `ordered`, the same jitter reorders them (which is why the option exists).
    run(&yaml("unordered", false)).unwrap();
    let seqs: Vec<u64> = collected("unordered")
        .messages
        .iter()
        .map(|m| seq_of(&m.3))
        .collect();
    assert_eq!(seqs.len(), 120);
    assert_ne!(seqs, (0..120).collect::<Vec<_>>());
}
