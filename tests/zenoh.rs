//! The zenoh transport end to end: `psi run --machine` processes on loopback, explicit
//! endpoints, multicast scouting off. Every process is bounded in time and killed by its pid
//! if it overstays.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{finish, free_port, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn spawn(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .current_dir(root())
        .env("NO_COLOR", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("psi starts")
}

/// `configs/tracks-lab.yaml` with its report written to `out`: the graph and its `--set` overrides,
/// to follow `run`.
fn lab_graph(out: &Path) -> Vec<String> {
    vec![
        "configs/tracks-lab.yaml".into(),
        "--set".into(),
        format!("report.config.out={}", out.display()),
        "--set".into(),
        "zenoh.peer_timeout_s=20".into(),
    ]
}

/// `run`, the graph arguments, then `rest`.
fn run_args(graph: &[String], rest: &[&str]) -> Vec<String> {
    let mut a = s(&["run"]);
    a.extend(graph.iter().cloned());
    a.extend(s(rest));
    a
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Run the three machines of configs/tracks-lab.yaml, started in `order` (`gap` apart), and return
/// the report.
fn run_lab(order: &[&str], gap: Duration) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report.json");
    let graph = lab_graph(&out);
    let (p, q) = (free_port(), free_port());
    let (ep, eq) = (format!("tcp/127.0.0.1:{p}"), format!("tcp/127.0.0.1:{q}"));
    let args = |m: &str| -> Vec<String> {
        let mut a = run_args(&graph, &["--quiet", "--machine", m]);
        match m {
            "capture-host" => a.extend(s(&["--listen", &ep])),
            "sim-worker" => a.extend(s(&["--listen", &eq, "--connect", &ep])),
            _ => a.extend(s(&["--connect", &ep, "--connect", &eq])),
        }
        a
    };
    let mut children = Vec::new();
    for m in order {
        children.push((m.to_string(), spawn(&args(m))));
        std::thread::sleep(gap);
    }
    for (m, c) in children {
        let o = finish(c, Duration::from_secs(60));
        assert!(o.status.success(), "{m} failed:\n{}", text(&o.stderr));
    }
    std::fs::read_to_string(out).unwrap()
}

fn in_process_report() -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report.json");
    let set = format!("report.config.out={}", out.display());
    let o = finish(
        spawn(&s(&[
            "run",
            "configs/tracks.yaml",
            "--set",
            &set,
            "--quiet",
        ])),
        Duration::from_secs(60),
    );
    assert!(o.status.success());
    std::fs::read_to_string(out).unwrap()
}

#[test]
fn three_machines_in_any_order_give_the_in_process_result() {
    let _turn = common::one_at_a_time();
    let reference = in_process_report();
    let consumers_first = run_lab(
        &["robot-pc", "sim-worker", "capture-host"],
        Duration::from_millis(300),
    );
    assert_eq!(
        consumers_first, reference,
        "distributed = in-process, byte for byte"
    );
    // Consumers started 5 s after their producer: the producer waits for them.
    let producer_first = run_lab(
        &["capture-host", "sim-worker", "robot-pc"],
        Duration::from_secs(5),
    );
    assert_eq!(producer_first, reference, "a late consumer loses nothing");
}

#[test]
fn a_machine_that_never_appears_is_named_after_the_timeout() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let graph = lab_graph(&dir.path().join("r.json"));
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let t = Instant::now();
    let o = finish(
        spawn(&run_args(
            &graph,
            &[
                "--machine",
                "robot-pc",
                "--connect",
                &ep,
                "--peer-timeout",
                "1.5",
            ],
        )),
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("`demos` (machine `capture-host`)")
            && err.contains("`smooth` (machine `sim-worker`)"),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(20));
}

#[test]
fn a_producer_that_dies_fails_its_consumer_with_what_it_got() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("g.yaml");
    std::fs::write(
        &graph,
        "name: dies\ntransport: zenoh\nzenoh: {namespace: psi/test-dies, peer_timeout_s: 5}\nnodes:\n  - {id: src, operator: bench.source, machine: a, config: {size: 64, count: 200000, interval_us: 100}}\n  - {id: sink, operator: bench.sink, machine: b, config: {slot: s}, inputs: {in: src/out}}\n",
    )
    .unwrap();
    let g = graph.to_str().unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut producer = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "a",
        "--listen",
        &ep,
    ]));
    let consumer = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "b",
        "--connect",
        &ep,
    ]));
    std::thread::sleep(Duration::from_millis(2500));
    producer.kill().unwrap(); // SIGKILL: no end-of-stream is ever sent
    let _ = producer.wait();
    let o = finish(consumer, Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("node `src` on machine `a` went away before ending its streams"),
        "{err}"
    );
}

/// Start `machines` in order over a full mesh on loopback (each listens, and connects to every
/// earlier one), with extra arguments per process.
fn spawn_mesh(graph: &[String], machines: &[&str]) -> Vec<Child> {
    let ports: Vec<u16> = machines.iter().map(|_| free_port()).collect();
    let mut children = Vec::new();
    for (i, m) in machines.iter().enumerate() {
        let mut a = run_args(
            graph,
            &[
                "--quiet",
                "--machine",
                m,
                "--listen",
                &format!("tcp/127.0.0.1:{}", ports[i]),
            ],
        );
        for p in &ports[..i] {
            a.extend(s(&["--connect", &format!("tcp/127.0.0.1:{p}")]));
        }
        children.push(spawn(&a));
        std::thread::sleep(Duration::from_millis(300));
    }
    children
}

#[test]
fn a_pool_spread_over_two_worker_processes_gives_the_in_process_result() {
    let _turn = common::one_at_a_time();
    let reference = in_process_report();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report.json");
    let graph = lab_graph(&out);
    let children = spawn_mesh(
        &graph,
        &["capture-host", "sim-worker", "sim-worker", "robot-pc"],
    );
    let mut coordinator_log = String::new();
    for (i, c) in children.into_iter().enumerate() {
        let o = finish(c, Duration::from_secs(60));
        assert!(o.status.success(), "process {i}: {}", text(&o.stderr));
        if i == 0 {
            coordinator_log = text(&o.stderr);
        }
    }
    assert_eq!(std::fs::read_to_string(out).unwrap(), reference);
    // The coordinator reports the jobs of each worker process; together they are all 16.
    let counts: u64 = coordinator_log
        .lines()
        .filter(|l| l.contains("pool jobs"))
        .filter_map(|l| {
            l.rsplit("jobs=")
                .next()
                .and_then(|n| n.trim().parse::<u64>().ok())
        })
        .sum();
    assert_eq!(counts, 16, "{coordinator_log}");
}

#[test]
fn a_worker_process_that_dies_loses_no_job_and_duplicates_none() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let result = dir.path().join("sink.json");
    let graph = dir.path().join("pool.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: poolkill\ntransport: zenoh\nzenoh: {{namespace: psi/test-pool, peer_timeout_s: 20}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 64, count: 80, numbered: true}}}}\n  - {{id: work, operator: bench.work, machine: w, workers: 2, ordered: true, lease_s: 30, config: {{work_us: 100000}}, inputs: {{in: {{from: src/out, queue: 2}}}}}}\n  - {{id: sink, operator: bench.sink, machine: a, config: {{slot: s, out: {}}}, inputs: {{in: work/out}}}}\n",
            result.display()
        ),
    )
    .unwrap();
    let mut children = spawn_mesh(&[graph.display().to_string()], &["a", "w", "w"]);
    std::thread::sleep(Duration::from_millis(1000));
    let mut doomed = children.pop().unwrap();
    doomed.kill().unwrap(); // SIGKILL mid-run: its leased jobs must be re-issued
    let _ = doomed.wait();
    let worker = children.pop().unwrap();
    let coordinator = children.pop().unwrap();
    let o = finish(coordinator, Duration::from_secs(60));
    let log = text(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert!(finish(worker, Duration::from_secs(30)).status.success());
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
        (0..80).collect::<Vec<_>>(),
        "every job exactly once, in input order (`ordered: true`)"
    );
    assert!(
        log.contains("a worker process left; re-issuing its jobs"),
        "{log}"
    );
}

/// The sink's view of an unordered pool `work` (`workers` per process, over `processes`
/// worker processes when `zenoh`, else in one process): headers' seq in arrival order, how
/// often a timestamp went back, and the source's numbers.
fn unordered_pool(zenoh: bool, workers: usize, processes: usize) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let result = dir.path().join("sink.json");
    let graph = dir.path().join("unordered.yaml");
    let (transport, w) = if zenoh {
        (
            "zenoh\nzenoh: {namespace: psi/test-unordered, peer_timeout_s: 20}",
            "w",
        )
    } else {
        ("inproc", "a")
    };
    std::fs::write(
        &graph,
        format!(
            "name: unordered\ntransport: {transport}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 64, count: 120, numbered: true}}}}\n  - {{id: work, operator: bench.work, machine: {w}, workers: {workers}, config: {{work_us: 50000}}, inputs: {{in: {{from: src/out, queue: 4}}}}}}\n  - {{id: sink, operator: bench.sink, machine: a, config: {{slot: s, out: {}}}, inputs: {{in: work/out}}}}\n",
            result.display()
        ),
    )
    .unwrap();
    let g = [graph.display().to_string()];
    let children = if zenoh {
        let mut m = vec!["a"];
        m.extend(std::iter::repeat_n("w", processes));
        spawn_mesh(&g, &m)
    } else {
        vec![spawn(&run_args(&g, &["--quiet"]))]
    };
    for c in children {
        let o = finish(c, Duration::from_secs(60));
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    serde_json::from_str(&std::fs::read_to_string(result).unwrap()).unwrap()
}

#[test]
fn an_unordered_pool_numbers_and_stamps_its_outputs_in_the_order_they_leave_it() {
    let _turn = common::one_at_a_time();
    for (zenoh, workers, processes) in [(false, 3, 0), (true, 2, 2)] {
        let v = unordered_pool(zenoh, workers, processes);
        let seqs: Vec<u64> = serde_json::from_value(v["seqs"].clone()).unwrap();
        assert_eq!(seqs, (0..120).collect::<Vec<_>>(), "zenoh: {zenoh}");
        assert_eq!(v["stamps_backwards"], 0, "zenoh: {zenoh}: {v}");
        // Every job once; the pool is unordered, so in any order.
        let mut numbers: Vec<u64> = serde_json::from_value(v["numbers"].clone()).unwrap();
        numbers.sort_unstable();
        assert_eq!(numbers, (0..120).collect::<Vec<_>>(), "zenoh: {zenoh}");
    }
}

#[test]
fn two_runs_in_different_namespaces_never_mix() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let write = |ns: &str| {
        let g = dir.path().join(format!("{}.yaml", ns.replace('/', "-")));
        std::fs::write(&g, format!("name: same-name\ntransport: zenoh\nzenoh: {{namespace: {ns}, peer_timeout_s: 20}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 8, count: 100}}}}\n  - {{id: sink, operator: bench.sink, machine: b, config: {{slot: s}}, inputs: {{in: src/out}}}}\n")).unwrap();
        g.to_str().unwrap().to_string()
    };
    let (one, two) = (write("psi/run-one"), write("psi/run-two"));
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    // Same network, same graph name and node names; only the namespace differs.
    let producer = spawn(&s(&[
        "run",
        &one,
        "--quiet",
        "--machine",
        "a",
        "--listen",
        &ep,
        "--peer-timeout",
        "3",
    ]));
    let consumer = spawn(&s(&[
        "run",
        &two,
        "--quiet",
        "--machine",
        "b",
        "--connect",
        &ep,
        "--peer-timeout",
        "3",
    ]));
    let (p, c) = (
        finish(producer, Duration::from_secs(30)),
        finish(consumer, Duration::from_secs(30)),
    );
    assert_eq!(c.status.code(), Some(1));
    assert!(
        text(&c.stderr).contains("`src` (machine `a`)"),
        "{}",
        text(&c.stderr)
    );
    assert_eq!(p.status.code(), Some(1));
    assert!(
        text(&p.stderr).contains("`sink` (machine `b`)"),
        "{}",
        text(&p.stderr)
    );
}

#[test]
fn a_worker_process_that_joins_mid_run_takes_jobs() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let result = dir.path().join("sink.json");
    let graph = dir.path().join("join.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: join\ntransport: zenoh\nzenoh: {{namespace: psi/test-join, peer_timeout_s: 20}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 64, count: 60, numbered: true}}}}\n  - {{id: work, operator: bench.work, machine: w, workers: 2, config: {{work_us: 100000}}, inputs: {{in: {{from: src/out, queue: 2}}}}}}\n  - {{id: sink, operator: bench.sink, machine: a, config: {{slot: s, out: {}}}, inputs: {{in: work/out}}}}\n",
            result.display()
        ),
    )
    .unwrap();
    let g = graph.to_str().unwrap();
    let (pa, pw) = (free_port(), free_port());
    let (ea, ew) = (format!("tcp/127.0.0.1:{pa}"), format!("tcp/127.0.0.1:{pw}"));
    let coordinator = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "a",
        "--listen",
        &ea,
    ]));
    let first = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "w",
        "--listen",
        &ew,
        "--connect",
        &ea,
    ]));
    // 60 jobs of 100 ms on 2 workers take 3 s: the second process joins a second in.
    std::thread::sleep(Duration::from_millis(1000));
    let late = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "w",
        "--connect",
        &ea,
        "--connect",
        &ew,
    ]));
    let log = text(&finish(coordinator, Duration::from_secs(60)).stderr);
    assert!(finish(first, Duration::from_secs(30)).status.success());
    assert!(finish(late, Duration::from_secs(30)).status.success());
    let counts: Vec<u64> = log
        .lines()
        .filter(|l| l.contains("pool jobs"))
        .filter_map(|l| {
            l.rsplit("jobs=")
                .next()
                .and_then(|n| n.trim().parse::<u64>().ok())
        })
        .collect();
    assert_eq!(counts.len(), 2, "two worker processes took part\n{log}");
    assert!(
        counts.iter().all(|&c| c > 0),
        "the late one took jobs too: {counts:?}"
    );
    assert_eq!(counts.iter().sum::<u64>(), 60);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(result).unwrap()).unwrap();
    let mut numbers: Vec<u64> = v["numbers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .collect();
    numbers.sort();
    assert_eq!(numbers, (0..60).collect::<Vec<_>>());
}

#[test]
fn the_whole_lab_graph_in_one_process_runs_over_zenoh() {
    let _turn = common::one_at_a_time();
    let reference = in_process_report();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report.json");
    let graph = lab_graph(&out);
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let o = finish(
        spawn(&run_args(&graph, &["--quiet", "--listen", &ep])),
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(std::fs::read_to_string(out).unwrap(), reference);
}

#[test]
fn samples_over_the_message_limit_are_ignored_and_the_run_says_so() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("big.yaml");
    std::fs::write(&g, "name: big\ntransport: zenoh\nzenoh: {namespace: psi/test-limit, peer_timeout_s: 10}\nnodes:\n  - {id: src, operator: bench.source, machine: a, config: {size: 4096, count: 20}}\n  - {id: sink, operator: bench.sink, machine: b, config: {slot: s}, inputs: {in: src/out}}\n").unwrap();
    let g = g.to_str().unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let producer = spawn(&s(&[
        "run",
        g,
        "--quiet",
        "--machine",
        "a",
        "--listen",
        &ep,
    ]));
    // The consumer takes messages of at most 1 KiB: every 4 KiB one is refused.
    let consumer = Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(["run", g, "--machine", "b", "--connect", &ep])
        .env("PSI_MAX_MESSAGE_BYTES", "1024")
        .env("NO_COLOR", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let c = finish(consumer, Duration::from_secs(40));
    let _ = finish(producer, Duration::from_secs(40));
    let err = text(&c.stderr);
    assert_eq!(c.status.code(), Some(1), "{err}");
    assert!(err.contains("more than PSI_MAX_MESSAGE_BYTES"), "{err}");
    assert!(
        err.contains("psi/test-limit/big/src/out") && err.contains("ended after 20 message(s)"),
        "{err}"
    );
}
