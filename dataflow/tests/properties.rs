//! Property: graph YAML of any shape is a graph or problems located in its file, never a
//! panic; `--set` overrides likewise.

mod common;

use common::registry;
use psi_dataflow::{Graph, Override};
use psi_testkit::{check, mutated_text};

const VALID: &str = "name: g\ntransport: zenoh\nzenoh: {namespace: psi/p, peer_timeout_s: 30, listen: [tcp/127.0.0.1:7447]}\nnodes:\n  - {id: src, operator: test.count, machine: a, config: {count: 3}}\n  - id: s\n    operator: test.collect\n    machine: b\n    workers: 2\n    lease_s: 60\n    config: {slot: x}\n    inputs:\n      in: {from: [src/out], queue: 3, overflow: drop-oldest}\n";

#[test]
fn graph_yaml_mutated_is_a_graph_or_located_problems() {
    let registry = registry();
    assert!(Graph::parse(VALID, "g.yaml", &registry).is_ok());
    check(
        "graph yaml",
        mutated_text(VALID),
        |text| match Graph::parse(&text, "g.yaml", &registry) {
            Ok(_) => Ok(()),
            Err(e) if e.problems.is_empty() => Err("an error with no problem in it".into()),
            Err(e) => {
                let shown = e.to_string();
                if shown.contains("g.yaml") {
                    Ok(())
                } else {
                    Err(format!("the error does not name the file: {shown}"))
                }
            }
        },
    );
}

#[test]
fn overrides_of_any_text_parse_or_are_refused() {
    check("set override", mutated_text("s.config.count=3"), |text| {
        let _ = Override::parse(&text);
        Ok(())
    });
}
