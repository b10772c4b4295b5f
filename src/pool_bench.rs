//! `psi sim pool-bench`: the paper-sized Simulate step (4 tasks × 50 demonstrations × K = 8
//! anchor grasps = 1,600 pairs) through a distributed `simulate.label` pool of 1, 2, 4 … worker
//! processes (one worker thread each) on this machine, optionally with added link latency.
//!
//! The trajectories are made once (synthetic demonstrations → ground-truth trajectories,
//! recorded to MCAP) so that every case labels the same inputs; each case then replays them as
//! fast as the pool takes them, from a `psi replay --machine source` process that holds the
//! pool's coordinator, to N `psi run --machine sim-worker` processes. Throughput is pairs /
//! (the last job done − the first job leased), as the coordinator logs it, so process start-up
//! is not counted.
//!
//! Latency: `tc netem` needs the kernel's `sch_netem`, which many VMs lack, so the added latency
//! is a TCP relay in this process between the workers and the coordinator that holds every
//! chunk for the given time in each direction (a link of that one-way delay; bandwidth is not
//! limited).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// A case's longest run before its processes are killed (they are ours).
const LIMIT: Duration = Duration::from_secs(300);

#[derive(Clone, Debug, serde::Serialize)]
pub struct PoolCase {
    pub latency_ms: f64,
    pub worker_processes: usize,
    pub jobs: u64,
    pub pairs: u64,
    /// Seconds from the first job leased to the last job done, one per repeat.
    pub seconds: Vec<f64>,
    /// Pairs per second of the median run.
    pub pairs_per_s: f64,
    /// Against one worker process at the same latency.
    pub speedup: f64,
    /// Against the same number of worker processes without added latency.
    pub vs_no_latency: f64,
}

pub struct Plan {
    pub episodes: u64,
    pub robot: String,
    pub workers: Vec<usize>,
    pub latency_ms: Vec<f64>,
    pub repeat: usize,
}

pub fn run(plan: Plan, json: bool) -> ExitCode {
    match bench(&plan) {
        Ok(cases) if json => {
            println!(
                "{}",
                serde_json::to_string_pretty(&cases).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Ok(cases) => {
            println!(
                "simulate.label as a distributed pool on 127.0.0.1: {} demonstrations × 8 anchors on {}, one worker thread per process, median of {}",
                4 * plan.episodes,
                plan.robot,
                plan.repeat.max(1)
            );
            println!(
                "{:>10}  {:>16}  {:>6}  {:>9}  {:>8}  {:>8}  {:>13}",
                "latency",
                "worker processes",
                "pairs",
                "seconds",
                "pairs/s",
                "speedup",
                "vs no latency"
            );
            // A ratio against a case that was not run (no one-process run, no zero-latency
            // run) is NaN: shown as a dash.
            let ratio = |x: f64| {
                if x.is_finite() {
                    format!("{x:.2}×")
                } else {
                    "—".to_string()
                }
            };
            for c in &cases {
                println!(
                    "{:>7.0} ms  {:>16}  {:>6}  {:>9.3}  {:>8.0}  {:>9}  {:>13}",
                    c.latency_ms,
                    c.worker_processes,
                    c.pairs,
                    median(&c.seconds),
                    c.pairs_per_s,
                    ratio(c.speedup),
                    ratio(c.vs_no_latency)
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: pool benchmark failed: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(plan: &Plan) -> Result<Vec<PoolCase>, BoxError> {
    let exe = std::env::current_exe()?;
    let dir = std::env::temp_dir().join(format!("psi-pool-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = bench_in(plan, &exe, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn bench_in(plan: &Plan, exe: &Path, dir: &Path) -> Result<Vec<PoolCase>, BoxError> {
    let trajectories = dir.join("trajectories.mcap");
    eprintln!(
        "making {} demonstrations' trajectories once…",
        4 * plan.episodes
    );
    let make = dir.join("make.yaml");
    std::fs::write(
        &make,
        format!(
            "name: psi-pool-bench\ntransport: inproc\nnodes:\n  - {{id: capture, operator: capture.synthetic, config: {{tasks: [pick-place, pour, stir, draw], episodes: {}, seed: 0, width: 160, height: 120}}}}\n  - {{id: track, operator: perceive.oracle, inputs: {{episode: capture/episode, ground_truth: capture/ground_truth}}}}\n  - {{id: record, operator: record.mcap, config: {{path: {}}}, inputs: {{in: [track/trajectories]}}}}\n",
            plan.episodes,
            trajectories.display()
        ),
    )?;
    let o = Command::new(exe)
        .args(["run", &make.display().to_string(), "-q"])
        .stdout(Stdio::null())
        .output()?;
    if !o.status.success() {
        return Err(format!(
            "making the trajectories failed: {}",
            String::from_utf8_lossy(&o.stderr)
        )
        .into());
    }
    // The same graph with the pool placed on its own machine: the replay stands in for
    // `track` (and the capture before it) on `source`.
    let graph = dir.join("pool.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: psi-pool-bench\ntransport: zenoh\nzenoh: {{namespace: psi-pool-bench, peer_timeout_s: 30}}\nnodes:\n  - {{id: capture, operator: capture.synthetic, machine: source, config: {{tasks: [pick-place, pour, stir, draw], episodes: {}, seed: 0, width: 160, height: 120}}}}\n  - {{id: track, operator: perceive.oracle, machine: source, inputs: {{episode: capture/episode, ground_truth: capture/ground_truth}}}}\n  - {{id: simulate, operator: simulate.label, machine: sim-worker, pool: true, config: {{robot: {}}}, inputs: {{trajectories: track/trajectories}}}}\n  - {{id: labels, operator: bench.sink, machine: source, config: {{slot: labels}}, inputs: {{in: simulate/labels}}}}\n",
            plan.episodes, plan.robot
        ),
    )?;
    let mut cases: Vec<PoolCase> = Vec::new();
    for &latency_ms in &plan.latency_ms {
        for &n in &plan.workers {
            cases.push(PoolCase {
                latency_ms,
                worker_processes: n,
                jobs: 0,
                pairs: 0,
                seconds: Vec::new(),
                pairs_per_s: f64::NAN,
                speedup: f64::NAN,
                vs_no_latency: f64::NAN,
            });
        }
    }
    // Repeats interleave every case, so a slow phase of the machine touches them all.
    for r in 0..plan.repeat.max(1) {
        for c in cases.iter_mut() {
            eprintln!(
                "run {}: {} worker process(es), {} ms added latency…",
                r + 1,
                c.worker_processes,
                c.latency_ms
            );
            let (jobs, seconds) = one_case(
                exe,
                dir,
                &trajectories,
                &graph,
                c.worker_processes,
                c.latency_ms,
            )?;
            c.jobs = jobs;
            c.pairs = jobs * 8;
            c.seconds.push(seconds);
        }
    }
    for i in 0..cases.len() {
        let c = &cases[i];
        let rate = c.pairs as f64 / median(&c.seconds);
        let one = cases
            .iter()
            .find(|o| o.latency_ms == c.latency_ms && o.worker_processes == 1)
            .map(|o| o.pairs as f64 / median(&o.seconds));
        let flat = cases
            .iter()
            .find(|o| o.latency_ms == 0.0 && o.worker_processes == c.worker_processes)
            .map(|o| o.pairs as f64 / median(&o.seconds));
        let c = &mut cases[i];
        c.pairs_per_s = rate;
        c.speedup = one.map(|o| rate / o).unwrap_or(f64::NAN);
        c.vs_no_latency = flat.map(|o| rate / o).unwrap_or(f64::NAN);
    }
    Ok(cases)
}

fn free_port() -> Result<u16, BoxError> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// One run: the replaying coordinator, `n` workers (through the relay when `latency_ms` > 0);
/// the jobs and seconds the coordinator logs.
fn one_case(
    exe: &Path,
    dir: &Path,
    trajectories: &Path,
    graph: &Path,
    n: usize,
    latency_ms: f64,
) -> Result<(u64, f64), BoxError> {
    let port = free_port()?;
    let log = dir.join("coordinator.log");
    let source = Command::new(exe)
        .args([
            "replay",
            &trajectories.display().to_string(),
            "--graph",
            &graph.display().to_string(),
            "--machine",
            "source",
            "--rate",
            "max",
            "--quiet",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .env("PSI_LOG", "info,zenoh=error")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log)?)
        .spawn()?;
    let stop = Arc::new(AtomicBool::new(false));
    let worker_port = if latency_ms > 0.0 {
        let relay = TcpListener::bind("127.0.0.1:0")?;
        let p = relay.local_addr()?.port();
        let target: SocketAddr = format!("127.0.0.1:{port}").parse()?;
        let delay = Duration::from_secs_f64(latency_ms / 1e3);
        let stop = stop.clone();
        std::thread::spawn(move || delay_relay(relay, target, delay, stop));
        p
    } else {
        port
    };
    let mut children = vec![("the coordinator (psi replay)", source)];
    for _ in 0..n {
        let w = Command::new(exe)
            .args([
                "run",
                &graph.display().to_string(),
                "--machine",
                "sim-worker",
                "--quiet",
                "--connect",
                &format!("tcp/127.0.0.1:{worker_port}"),
            ])
            .env("PSI_LOG", "error")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?;
        children.push(("a worker", w));
    }
    let mut failed = None;
    for (what, c) in children {
        if let Err(e) = wait(c, what) {
            failed.get_or_insert(e);
        }
    }
    stop.store(true, Ordering::SeqCst);
    let text = std::fs::read_to_string(&log)?;
    if let Some(e) = failed {
        return Err(format!("{e}; the coordinator said:\n{text}").into());
    }
    let line = text
        .lines()
        .find(|l| l.contains("the last job is done"))
        .ok_or_else(|| format!("the coordinator did not report its pool's time:\n{text}"))?;
    let field = |name: &str| -> Option<f64> {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(name))
            .and_then(|v| v.parse().ok())
    };
    match (field("jobs="), field("seconds=")) {
        (Some(j), Some(s)) => Ok((j as u64, s)),
        _ => Err(format!("cannot read the pool's time from: {line}").into()),
    }
}

fn wait(mut child: Child, what: &str) -> Result<(), BoxError> {
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait()? {
            return if st.success() {
                Ok(())
            } else {
                Err(format!("{what} failed ({st})").into())
            };
        }
        if t.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("{what} ran over {LIMIT:?}").into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Accept connections on `listen` until `stop`, relaying each to `target` with `delay` each
/// way.
fn delay_relay(listen: TcpListener, target: SocketAddr, delay: Duration, stop: Arc<AtomicBool>) {
    if listen.set_nonblocking(true).is_err() {
        return;
    }
    while !stop.load(Ordering::SeqCst) {
        match listen.accept() {
            Ok((a, _)) => {
                let _ = a.set_nonblocking(false);
                let Ok(b) = TcpStream::connect(target) else {
                    continue;
                };
                let _ = (a.set_nodelay(true), b.set_nodelay(true));
                if let (Ok(a2), Ok(b2)) = (a.try_clone(), b.try_clone()) {
                    std::thread::spawn(move || delayed_pipe(a, b2, delay));
                    std::thread::spawn(move || delayed_pipe(b, a2, delay));
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

/// Copy `from` to `to`, each chunk `delay` after it was read, in order.
fn delayed_pipe(mut from: TcpStream, mut to: TcpStream, delay: Duration) {
    let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
    let writer = std::thread::spawn(move || {
        for (due, chunk) in rx {
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            if to.write_all(&chunk).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                if tx
                    .send((Instant::now() + delay, buf[..n].to_vec()))
                    .is_err()
                {
                    break;
                }
            }
        }
    }
    drop(tx);
    let _ = writer.join();
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}
