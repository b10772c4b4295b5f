//! Graph validation, from the outside: each problem is found, located, and reported together.

mod common;

use common::registry;
use psi_dataflow::{Graph, Overflow};

fn problems(yaml: &str) -> Vec<(u32, u32, String)> {
    match Graph::parse(yaml, "g.yaml", &registry()) {
        Ok(_) => Vec::new(),
        Err(e) => e
            .problems
            .iter()
            .map(|p| {
                (
                    p.loc.map_or(0, |l| l.line),
                    p.loc.map_or(0, |l| l.column),
                    p.message.clone(),
                )
            })
            .collect(),
    }
}

fn has(ps: &[(u32, u32, String)], line: u32, text: &str) -> bool {
    ps.iter().any(|(l, _, m)| *l == line && m.contains(text))
}

#[test]
fn a_good_graph_resolves_defaults_and_long_forms() {
    let g = Graph::parse(
        "name: g\nnodes:\n  - {id: src, operator: test.count, config: {count: 3}}\n  - id: s\n    operator: test.collect\n    config: {slot: x}\n    inputs:\n      in: {from: [src/out], queue: 3, overflow: drop-oldest}\n",
        "g.yaml",
        &registry(),
    )
    .unwrap();
    let input = &g.node("s").unwrap().inputs[0];
    assert_eq!((input.queue, input.overflow), (3, Overflow::DropOldest));
    assert_eq!(g.node("src").unwrap().outputs[0].schema, "psi.RawBytes");
    assert_eq!(g.file, "g.yaml");
}

#[test]
fn structural_problems_are_each_located() {
    let ps = problems(
        r#"name: g
nodes:
  - {id: src, operator: test.count, config: {count: 3}, workers: 2}
  - id: bad/id
    operator: test.pass
    inputs: {in: src/out}
  - id: q
    operator: test.collect
    config: {slot: q}
    inputs: {in: {from: src/out, queue: 0, overflow: sideways}}
  - id: self
    operator: test.pass
    inputs: {in: self/out}
  - id: t
    operator: test.collect
    config: {slot: t}
    inputs: {in: "src"}
  - id: source-with-input
    operator: test.count
    config: {count: 1}
    inputs: {in: src/out}
"#,
    );
    assert!(has(&ps, 3, "a source cannot be a work pool"), "{ps:#?}");
    assert!(
        has(&ps, 4, "node id `bad/id` is not a valid name"),
        "{ps:#?}"
    );
    assert!(has(&ps, 10, "unknown variant `sideways`"), "{ps:#?}");
    assert!(has(&ps, 13, "reads its own output"), "{ps:#?}");
    assert!(has(&ps, 17, "`src` is not a stream reference"), "{ps:#?}");
    assert!(has(&ps, 21, "is a source and takes no inputs"), "{ps:#?}");
}

#[test]
fn zenoh_settings_are_validated() {
    let ps = problems(
        "name: g\ntransport: zenoh\nzenoh:\n  namespace: psi/*\n  listen: [tcp/127.0.0.1:7447, udp/224.0.0.224:7446]\n  connect: [tcp/localhost]\nnodes:\n  - {id: src, operator: test.count, config: {count: 1}}\n",
    );
    assert!(has(&ps, 4, "not a valid key prefix"), "{ps:#?}");
    assert!(
        has(&ps, 5, "multicast addresses are not allowed"),
        "{ps:#?}"
    );
    assert!(has(&ps, 6, "missing `:<port>`"), "{ps:#?}");
    assert_eq!(ps.len(), 3);
}

#[test]
fn header_and_empty_graphs() {
    assert!(has(
        &problems("name: g\nnodez: []\n"),
        2,
        "unknown field `nodez`"
    ));
    assert!(has(
        &problems("name: g\nnodes: []\n"),
        2,
        "`nodes` is empty"
    ));
    assert!(has(
        &problems("nodes:\n  - {id: a, operator: test.count, config: {count: 1}}\n"),
        1,
        "missing field `name`"
    ));
    assert!(has(
        &problems("- just a list\n"),
        1,
        "a graph file is a mapping"
    ));
    assert!(has(
        &problems("name: g\ntransport: carrier-pigeon\nnodes: []\n"),
        2,
        "unknown variant `carrier-pigeon`"
    ));
}

#[test]
fn operator_config_is_checked_against_its_type() {
    let ps = problems(
        "name: g\nnodes:\n  - id: src\n    operator: test.count\n    config:\n      count: -3\n      sise: 2\n",
    );
    assert!(
        has(&ps, 6, "invalid config for node `src` (`test.count`)"),
        "{ps:#?}"
    );
    let ps = problems("name: g\nnodes:\n  - {id: src, operator: test.count}\n");
    assert!(has(&ps, 3, "missing field `count`"), "{ps:#?}");
    let ps = problems("name: g\nnodes:\n  - {id: src, operator: test.forever, config: {x: 1}}\n");
    assert!(has(&ps, 3, "unknown field `x`"), "{ps:#?}");
}

#[test]
fn type_mismatch_names_both_types() {
    let ps = problems(
        "name: g\nnodes:\n  - {id: t, operator: test.text}\n  - {id: p, operator: test.pass, inputs: {in: t/out}}\n",
    );
    assert!(
        has(
            &ps,
            4,
            "`t/out` carries `test.Text`, input `in` of `p` expects `psi.RawBytes`"
        ),
        "{ps:#?}"
    );
}

#[test]
fn yaml_bombs_are_refused() {
    let bomb = "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\ng: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\ni: [*h, *h, *h, *h, *h, *h, *h, *h, *h]\nname: g\nnodes: []\n";
    let ps = problems(bomb);
    assert!(!ps.is_empty());
}

#[test]
fn ordered_needs_one_lossless_upstream() {
    let ps = problems(
        "name: g\nnodes:\n  - {id: a, operator: test.count, config: {count: 1}}\n  - {id: p, operator: test.pass, workers: 2, ordered: true, inputs: {in: {from: a/out, overflow: drop-oldest}}}\n",
    );
    assert!(has(&ps, 4, "`ordered` needs exactly one input"), "{ps:#?}");
}
