//! Hosts on a virtual network: network namespaces on a veth bridge, made and removed by this
//! test (it needs root and `ip netns`; otherwise it says why it skipped). Cutting a pool
//! worker's link mid-run gets its leases re-issued: no job lost, none duplicated.

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::finish;

#[test]
fn cutting_a_workers_link_gets_its_leases_reissued() {
    if let Some(why) = common::netns_skip_reason() {
        eprintln!("skipping the network-namespace test: {why}");
        return;
    }
    let lan = common::Lan::new("n", &["c", "w1", "w2"]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let result = dir.path().join("sink.json");
    let graph = dir.path().join("g.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: netns\ntransport: zenoh\nzenoh: {{namespace: psi/test-netns, peer_timeout_s: 30}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 64, count: 60, numbered: true}}}}\n  - {{id: work, operator: bench.work, machine: w, workers: 2, ordered: true, lease_s: 3, config: {{work_us: 100000}}, inputs: {{in: {{from: src/out, queue: 2}}}}}}\n  - {{id: sink, operator: bench.sink, machine: a, config: {{slot: s, out: {}}}, inputs: {{in: work/out}}}}\n",
            result.display()
        ),
    )
    .unwrap();
    let g = graph.to_str().unwrap();
    let ep = |i: usize| format!("tcp/{}:7447", lan.addr(["c", "w1", "w2"][i - 1]));
    let psi = |host: &str, args: &[String]| {
        let mut c = lan.command(host, env!("CARGO_BIN_EXE_psi"));
        c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
        c.spawn().unwrap()
    };
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let coordinator = psi(
        "c",
        &s(&["run", g, "--quiet", "--machine", "a", "--listen", &ep(1)]),
    );
    std::thread::sleep(Duration::from_millis(300));
    let w1 = psi(
        "w1",
        &s(&[
            "run",
            g,
            "--quiet",
            "--machine",
            "w",
            "--listen",
            &ep(2),
            "--connect",
            &ep(1),
        ]),
    );
    std::thread::sleep(Duration::from_millis(300));
    let w2 = psi(
        "w2",
        &s(&[
            "run",
            g,
            "--quiet",
            "--machine",
            "w",
            "--listen",
            &ep(3),
            "--connect",
            &ep(1),
            "--connect",
            &ep(2),
        ]),
    );
    std::thread::sleep(Duration::from_millis(1200));
    // Unplug worker 2's cable at the switch, mid-run.
    lan.unplug("w2").unwrap();

    let out = finish(coordinator, Duration::from_secs(90));
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{log}");
    assert!(finish(w1, Duration::from_secs(30)).status.success());
    let cut = finish(w2, Duration::from_secs(30)); // it lost its coordinator: it fails or is stopped
    assert!(!cut.status.success());
    assert!(
        log.contains("lease expired") || log.contains("a worker process left"),
        "{log}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(result).unwrap()).unwrap();
    let numbers: Vec<u64> = v["numbers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .collect();
    assert_eq!(
        numbers,
        (0..60).collect::<Vec<_>>(),
        "every job exactly once, in order\n{log}"
    );
    drop(lan);
}
