//! Hosts on a virtual network: network namespaces on a veth bridge, made and removed by this
//! test (it needs root and `ip netns`; otherwise it says why it skipped). Cutting a pool
//! worker's link mid-run gets its leases re-issued: no job lost, none duplicated.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::finish;

fn sh(args: &[&str]) -> Result<(), String> {
    let o = Command::new(args[0])
        .args(&args[1..])
        .output()
        .map_err(|e| format!("{}: {e}", args[0]))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

/// The namespaces of this test; removed on drop (which also removes their links).
struct Net {
    names: Vec<String>,
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = sh(&["ip", "netns", "del", n]);
        }
    }
}

fn skip_reason() -> Option<String> {
    let uid = Command::new("id")
        .arg("-u")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    if uid.as_deref() != Some("0") {
        return Some("not running as root".into());
    }
    let probe = format!("psi{}p", std::process::id() % 100000);
    match sh(&["ip", "netns", "add", &probe]) {
        Ok(()) => {
            let _ = sh(&["ip", "netns", "del", &probe]);
            None
        }
        Err(e) => Some(format!("`ip netns` is not usable here: {e}")),
    }
}

#[test]
fn cutting_a_workers_link_gets_its_leases_reissued() {
    if let Some(why) = skip_reason() {
        eprintln!("skipping the network-namespace test: {why}");
        return;
    }
    let id = std::process::id() % 100000;
    let ns = |h: &str| format!("psi{id}{h}");
    let hosts = ["c", "w1", "w2"];
    let mut net = Net { names: Vec::new() };
    let hub = ns("hub");
    sh(&["ip", "netns", "add", &hub]).unwrap();
    net.names.push(hub.clone());
    sh(&[
        "ip", "netns", "exec", &hub, "ip", "link", "add", "br0", "type", "bridge",
    ])
    .unwrap();
    sh(&[
        "ip", "netns", "exec", &hub, "ip", "link", "set", "br0", "up",
    ])
    .unwrap();
    let subnet = format!("10.{}.{}", 200 + id % 50, id % 250);
    for (i, h) in hosts.iter().enumerate() {
        let name = ns(h);
        sh(&["ip", "netns", "add", &name]).unwrap();
        net.names.push(name.clone());
        let (host_end, hub_end) = (format!("h{id}{h}"), format!("s{id}{h}"));
        sh(&[
            "ip", "link", "add", &host_end, "type", "veth", "peer", "name", &hub_end,
        ])
        .unwrap();
        sh(&["ip", "link", "set", &host_end, "netns", &name]).unwrap();
        sh(&["ip", "link", "set", &hub_end, "netns", &hub]).unwrap();
        sh(&[
            "ip", "netns", "exec", &hub, "ip", "link", "set", &hub_end, "master", "br0",
        ])
        .unwrap();
        sh(&[
            "ip", "netns", "exec", &hub, "ip", "link", "set", &hub_end, "up",
        ])
        .unwrap();
        sh(&[
            "ip",
            "netns",
            "exec",
            &name,
            "ip",
            "addr",
            "add",
            &format!("{subnet}.{}/24", i + 1),
            "dev",
            &host_end,
        ])
        .unwrap();
        sh(&[
            "ip", "netns", "exec", &name, "ip", "link", "set", &host_end, "up",
        ])
        .unwrap();
        sh(&[
            "ip", "netns", "exec", &name, "ip", "link", "set", "lo", "up",
        ])
        .unwrap();
    }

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
    let ep = |i: usize| format!("tcp/{subnet}.{i}:7447");
    let psi = |host: &str, args: &[String]| {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &ns(host), env!("CARGO_BIN_EXE_psi")])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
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
    sh(&[
        "ip",
        "netns",
        "exec",
        &hub,
        "ip",
        "link",
        "set",
        &format!("s{id}w2"),
        "down",
    ])
    .unwrap();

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
    drop(net);
}
