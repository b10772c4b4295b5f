//! `configs/lab.yaml`, the PSI pipeline placed on a lab's machines, run as a lab runs it: one
//! `psi run --machine` process per machine on loopback (multicast scouting off, explicit
//! endpoints), two simulation workers of which one is killed mid-run, and a stray zenoh client
//! asking everything for everything and deleting everything; and again with each process on a
//! host of its own (network namespaces, when run as root). The labels, the datasets and the
//! report must be those of the in-process main job (`configs/laptop.yaml`) at the same small scale.

mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{free_port, recorded_labels, small_laptop, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn psi(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_psi"));
    c.args(args).current_dir(root()).env("NO_COLOR", "1");
    c
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// A process whose output is read as it comes (a pipe left full would stall it).
struct Running {
    child: Child,
    stdout: std::thread::JoinHandle<Vec<u8>>,
    stderr: std::thread::JoinHandle<Vec<u8>>,
}

fn spawn(mut c: Command) -> Running {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the process starts");
    let read = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut b = Vec::new();
            let _ = r.read_to_end(&mut b);
            b
        })
    };
    let stdout = read(Box::new(child.stdout.take().unwrap()));
    let stderr = read(Box::new(child.stderr.take().unwrap()));
    Running {
        child,
        stdout,
        stderr,
    }
}

impl Running {
    /// Wait at most `limit` (then kill it: it is ours): success, stdout, stderr.
    fn finish(mut self, limit: Duration) -> (bool, String, String) {
        let t = Instant::now();
        let mut ok = false;
        while t.elapsed() < limit {
            if let Some(st) = self.child.try_wait().unwrap() {
                ok = st.success();
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        if t.elapsed() >= limit {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        let out = text(&self.stdout.join().unwrap_or_default());
        let err = text(&self.stderr.join().unwrap_or_default());
        (ok, out, err)
    }
}

/// Wait for the lab's capture host, GPU box, robot PC, sim worker and train worker (at most
/// 300 s each): their logs (stderr), or the logs of those that failed.
fn finish_lab(processes: [Running; 5]) -> Result<Vec<String>, String> {
    let machines = [
        "capture-host",
        "gpu-box",
        "robot-pc",
        "sim-worker",
        "train-worker",
    ];
    let done: Vec<(bool, String)> = processes
        .into_iter()
        .map(|p| {
            let (ok, _, err) = p.finish(Duration::from_secs(300));
            (ok, err)
        })
        .collect();
    let failed: Vec<String> = done
        .iter()
        .zip(machines)
        .filter(|((ok, _), _)| !ok)
        .map(|((_, err), m)| format!("{m}:\n{err}"))
        .collect();
    if failed.is_empty() {
        Ok(done.into_iter().map(|(_, err)| err).collect())
    } else {
        Err(failed.join("\n\n"))
    }
}

/// The laptop job's small-scale overrides, for `graph`, writing to `out`.
fn small(graph: &str, out: &Path) -> Vec<String> {
    let mut a = s(&["run", graph]);
    a.extend(small_laptop(out, 0));
    a
}

/// What must be the same in two runs: every dataset byte for byte, every labelled pair, and
/// the report's rows and trials (not its timings).
fn outcome(out: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value, serde_json::Value) {
    let mut datasets: Vec<(String, Vec<u8>)> = std::fs::read_dir(out.join("datasets"))
        .unwrap_or_else(|e| panic!("{}: {e}", out.join("datasets").display()))
        .map(|e| e.unwrap().path())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    datasets.sort();
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    (datasets, r["rows"].clone(), r["trials"].clone())
}

/// The coordinator's per-worker job counts (`pool jobs` lines), summed.
fn jobs_counted(log: &str) -> u64 {
    log.lines()
        .filter(|l| l.contains("pool jobs"))
        .filter_map(|l| l.rsplit("jobs=").next()?.trim().parse::<u64>().ok())
        .sum()
}

/// The main job at the small scale in one process (in-process transport), its outputs in `out`.
fn in_process(out: &Path) {
    let mut a = small("configs/laptop.yaml", out);
    a.push("-q".into());
    let o = psi(&a).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// Every dataset of `lab` byte for byte that of `reference`, and the report's rows and trials.
fn assert_same_outcome(reference: &Path, lab: &Path) {
    let (want, got) = (outcome(reference), outcome(lab));
    assert_eq!(
        want.0.iter().map(|d| &d.0).collect::<Vec<_>>(),
        got.0.iter().map(|d| &d.0).collect::<Vec<_>>()
    );
    for (w, g) in want.0.iter().zip(&got.0) {
        assert!(
            w.1 == g.1,
            "dataset {} differs from the in-process run's",
            w.0
        );
    }
    assert_eq!(want.1, got.1, "the report's rows");
    assert_eq!(want.2, got.2, "the report's trials");
}

#[test]
fn the_lab_graph_on_six_processes_gives_the_laptop_result_though_a_worker_dies() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (reference, lab) = (dir.path().join("laptop"), dir.path().join("lab"));
    in_process(&reference);

    // The same graph as a lab runs it: capture host, GPU box and robot PC listen; the
    // workers connect to all three. Two simulation workers, one training worker.
    let ports = [free_port(), free_port(), free_port()];
    let ep = |i: usize| format!("tcp/127.0.0.1:{}", ports[i]);
    let mut graph = small("configs/lab.yaml", &lab);
    graph.extend(s(&["-q", "--set", "zenoh.peer_timeout_s=30"]));
    let start = |machine: &str, listen: Option<usize>, connect: &[usize]| -> Running {
        let mut a = graph.clone();
        a.extend(s(&["--machine", machine]));
        if let Some(i) = listen {
            a.extend(["--listen".to_string(), ep(i)]);
        }
        for &i in connect {
            a.extend(["--connect".to_string(), ep(i)]);
        }
        spawn(psi(&a))
    };
    let capture = start("capture-host", Some(0), &[]);
    let gpu = start("gpu-box", Some(1), &[0]);
    let robot = start("robot-pc", Some(2), &[0, 1]);
    let doomed = start("sim-worker", None, &[0, 1, 2]);
    let worker = start("sim-worker", None, &[0, 1, 2]);
    let trainer = start("train-worker", None, &[0, 1, 2]);

    // A zenoh user exploring the network: `get` on `**` and on the job keys, and `delete` on
    // `**`, all run long.
    std::thread::sleep(Duration::from_secs(1));
    let stray = common::python_zenoh().map(|py| {
        let mut c = Command::new(py);
        c.arg(root().join("tests/interop/zenoh_get_all.py"))
            .args([ep(1), "60".into()]);
        spawn(c)
    });

    // Kill one simulation worker with SIGKILL once the first dataset is written (labelling is
    // under way and the other pools still have jobs): its leases must be re-issued.
    let t = Instant::now();
    while !lab.join("datasets").is_dir() && t.elapsed() < Duration::from_secs(240) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut doomed = doomed;
    doomed.child.kill().unwrap();
    let (_, _, doomed_log) = doomed.finish(Duration::from_secs(10));

    let outputs = finish_lab([capture, gpu, robot, worker, trainer])
        .unwrap_or_else(|e| panic!("{e}\n(the killed worker said: {doomed_log})"));
    let gpu_log = outputs[1].clone();
    assert!(
        gpu_log.contains("a worker process left; re-issuing its jobs"),
        "the worker was not killed mid-run:\n{gpu_log}"
    );
    assert!(jobs_counted(&gpu_log) > 0, "{gpu_log}");
    for l in gpu_log.lines().filter(|l| l.contains("pool")) {
        eprintln!("gpu-box: {l}");
    }
    // Every pair labelled exactly once: the datasets are the in-process run's, byte for byte,
    // and so is every trial of the report.
    assert_same_outcome(&reference, &lab);

    // The stray client reached the run (it got replies) and was never handed a job.
    if let Some(p) = stray {
        let (ok, out, err) = p.finish(Duration::from_secs(60));
        assert!(ok, "the stray client: {err}");
        let v: serde_json::Value =
            serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
        assert!(v["queries"].as_u64().unwrap() > 10, "{v}");
        assert_eq!(v["jobs"], 0, "a stray `get` was handed a job: {v}");
        eprintln!("the stray client: {v}");
        assert!(
            gpu_log.contains("job queries from clients that are no live worker"),
            "{gpu_log}"
        );
        // Its deletes reached the GPU box's inputs and ended none of them.
        assert!(
            gpu_log.contains("ignoring a delete that is no psi end-of-stream"),
            "{gpu_log}"
        );
    }
}

#[test]
fn the_lab_graph_on_six_hosts_of_a_virtual_network_gives_the_laptop_result() {
    if let Some(why) = common::netns_skip_reason() {
        eprintln!("skipping the network-namespace run of the lab graph: {why}");
        return;
    }
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (reference, lab) = (dir.path().join("laptop"), dir.path().join("lab"));
    in_process(&reference);

    // One host per process, each in its own network namespace on a bridge; the three fixed
    // hosts listen on their own address, the workers connect to all three.
    let hosts = ["cap", "gpu", "rpc", "sim1", "sim2", "trn"];
    let net = common::Lan::new("l", &hosts).unwrap();
    let ep = |h: &str| format!("tcp/{}:7447", net.addr(h));
    let mut graph = small("configs/lab.yaml", &lab);
    graph.extend(s(&["-q", "--set", "zenoh.peer_timeout_s=30"]));
    let fixed = ["cap", "gpu", "rpc"];
    let machines = [
        "capture-host",
        "gpu-box",
        "robot-pc",
        "sim-worker",
        "sim-worker",
        "train-worker",
    ];
    let running: Vec<(&str, Running)> = hosts
        .iter()
        .zip(machines)
        .enumerate()
        .map(|(i, (&host, machine))| {
            let mut a = graph.clone();
            a.extend(s(&["--machine", machine]));
            if i < 3 {
                a.extend(["--listen".to_string(), ep(host)]);
            }
            for f in &fixed[..i.min(3)] {
                a.extend(["--connect".to_string(), ep(f)]);
            }
            let mut c = net.command(host, env!("CARGO_BIN_EXE_psi"));
            c.args(&a).current_dir(root()).env("NO_COLOR", "1");
            (machine, spawn(c))
        })
        .collect();
    for (machine, r) in running {
        let (ok, _, err) = r.finish(Duration::from_secs(300));
        assert!(ok, "{machine}: {err}");
    }
    assert_same_outcome(&reference, &lab);
    drop(net);
}

/// `psi check --json`'s view of a graph: each node's id, operator, config and inputs.
fn nodes(graph: &str) -> Vec<(String, String, serde_json::Value, serde_json::Value)> {
    let o = psi(&s(&["check", graph, "--json"])).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["id"].as_str().unwrap().to_string(),
                n["operator"].as_str().unwrap().to_string(),
                n["config"].clone(),
                n["inputs"].clone(),
            )
        })
        .collect()
}

#[test]
fn the_lab_graph_is_the_laptop_graph_node_for_node() {
    assert_eq!(nodes("configs/lab.yaml"), nodes("configs/laptop.yaml"));
}

/// Jobs a journal holds as finished.
fn journaled(path: &Path) -> usize {
    let Ok(mut r) = psi_record::Reader::open(path) else {
        return 0;
    };
    let mut n = 0;
    while let Ok(Some(m)) = r.next_message() {
        n += usize::from(m.channel.topic == "_psi/journal/done");
    }
    n
}

#[test]
fn a_coordinator_killed_and_restarted_resumes_and_no_finished_job_runs_twice() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("resume.yaml");
    // Simulate split over three machines: the demonstrations and the pool's coordinator on
    // `source`, one labelling worker, the recorder of the labels on `store`.
    std::fs::write(
        &graph,
        "name: resume\ntransport: zenoh\nzenoh: {namespace: psi/test-resume, peer_timeout_s: 30}\nnodes:\n  - {id: capture, operator: capture.synthetic, machine: source, config: {tasks: [pick-place, pour, stir, draw], episodes: 30, seed: 0, width: 96, height: 72}}\n  - {id: track, operator: perceive.oracle, machine: source, inputs: {episode: capture/episode, ground_truth: capture/ground_truth}}\n  - {id: simulate, operator: simulate.label, machine: sim-worker, pool: true, config: {robot: xarm7}, inputs: {trajectories: track/trajectories}}\n  - {id: record, operator: record.mcap, machine: store, config: {path: labels.mcap}, inputs: {in: simulate/labels}}\n",
    )
    .unwrap();
    let g = graph.to_str().unwrap().to_string();
    let record = |p: &Path| format!("record.config.path={}", p.display());

    // The reference: the whole graph in one process.
    let reference = dir.path().join("reference.mcap");
    let o = psi(&s(&["run", &g, "-q", "--set", &record(&reference)]))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let want = recorded_labels(&reference);
    assert!(want.len() > 100, "{} labels", want.len());

    // The lab: the store and the worker listen, the source connects to both (so that the
    // restarted source only has to connect again).
    let (p, q) = (free_port(), free_port());
    let (ep, eq) = (format!("tcp/127.0.0.1:{p}"), format!("tcp/127.0.0.1:{q}"));
    let labels = dir.path().join("labels.mcap");
    let journal = dir.path().join("journal");
    let base = s(&["run", &g, "--set", &record(&labels), "--machine"]);
    let with = |m: &str, rest: &[&str]| {
        let mut a = base.clone();
        a.push(m.into());
        a.extend(s(rest));
        spawn(psi(&a))
    };
    let store = with("store", &["--listen", &ep]);
    let worker = with("sim-worker", &["--listen", &eq, "--connect", &ep]);
    let source_args = [
        "--connect",
        &ep,
        "--connect",
        &eq,
        "--journal",
        journal.to_str().unwrap(),
    ];
    let first = with("source", &source_args);
    // Kill the coordinator's process (SIGKILL: nothing is flushed or ended) once it has
    // journaled some jobs, while most are still to do.
    let file = journal.join("resume.simulate.journal.mcap");
    let t = Instant::now();
    while journaled(&file) < 8 && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut first = first;
    first.child.kill().unwrap();
    let (_, _, first_log) = first.finish(Duration::from_secs(10));
    let before = journaled(&file);
    assert!(
        before >= 8,
        "the first coordinator journaled {before} jobs:\n{first_log}"
    );

    // The same command again.
    let second = with("source", &source_args);
    let limit = Duration::from_secs(180);
    let (ok2, _, second_log) = second.finish(limit);
    let (okw, _, worker_log) = worker.finish(limit);
    let (oks, _, store_log) = store.finish(limit);
    assert!(ok2, "the restarted source:\n{second_log}");
    assert!(okw, "the worker:\n{worker_log}");
    assert!(oks, "the store:\n{store_log}");

    // Every pair labelled exactly once: the recorder has the reference's labels, no more.
    let got = recorded_labels(&labels);
    assert_eq!(got.len(), want.len(), "labels recorded");
    assert!(got == want, "the labels differ from the in-process run's");
    // The restarted coordinator resumed from the journal and ran only the other jobs.
    let resumed: usize = second_log
        .lines()
        .find(|l| l.contains("resuming:"))
        .and_then(|l| {
            l.split("jobs=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no resume line:\n{second_log}"));
    assert!(resumed >= before, "{resumed} resumed, {before} journaled");
    let jobs = journaled(&file);
    assert_eq!(
        resumed as u64 + jobs_counted(&second_log),
        jobs as u64,
        "jobs run after the restart:\n{second_log}"
    );
    eprintln!("{before} jobs journaled at the kill, {resumed} resumed, {jobs} in all");
    for l in second_log
        .lines()
        .chain(store_log.lines())
        .chain(worker_log.lines())
    {
        if l.contains("resum")
            || l.contains("restart")
            || l.contains("pool")
            || l.contains("back")
            || l.contains("went away")
        {
            eprintln!("  {l}");
        }
    }
    assert!(
        store_log.contains("its producer restarted"),
        "the store did not see the restart:\n{store_log}"
    );
}

/// Finished jobs in every journal of `dir`.
fn journaled_in(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| journaled(&e.path())).sum())
        .unwrap_or(0)
}

#[test]
fn the_lab_graph_survives_its_gpu_box_and_capture_host_dying_and_coming_back() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (reference, lab) = (dir.path().join("laptop"), dir.path().join("lab"));
    in_process(&reference);

    let ports = [free_port(), free_port(), free_port()];
    let ep = |i: usize| format!("tcp/127.0.0.1:{}", ports[i]);
    let journal = dir.path().join("journal");
    let mut graph = small("configs/lab.yaml", &lab);
    graph.extend(s(&["--set", "zenoh.peer_timeout_s=30"]));
    let args = |machine: &str, listen: Option<usize>, connect: &[usize]| -> Vec<String> {
        let mut a = graph.clone();
        a.extend(s(&["--machine", machine]));
        if let Some(i) = listen {
            a.extend(["--listen".to_string(), ep(i)]);
        }
        for &i in connect {
            a.extend(["--connect".to_string(), ep(i)]);
        }
        if machine == "gpu-box" {
            a.extend(["--journal".to_string(), journal.display().to_string()]);
        }
        a
    };
    let start = |machine: &str, listen: Option<usize>, connect: &[usize]| {
        spawn(psi(&args(machine, listen, connect)))
    };
    let mut capture = start("capture-host", Some(0), &[]);
    let mut gpu = start("gpu-box", Some(1), &[0]);
    let robot = start("robot-pc", Some(2), &[0, 1]);
    let worker = start("sim-worker", None, &[0, 1, 2]);
    let trainer = start("train-worker", None, &[0, 1, 2]);

    // The GPU box (which coordinates the labelling pools) and the capture host die together
    // once labelling is under way, and come back with the same commands.
    let t = Instant::now();
    while journaled_in(&journal) < 4 && t.elapsed() < Duration::from_secs(240) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let before = journaled_in(&journal);
    gpu.child.kill().unwrap();
    let _ = capture.child.kill(); // it may have finished already
    let (_, _, gpu_log) = gpu.finish(Duration::from_secs(10));
    let _ = capture.finish(Duration::from_secs(10));
    assert!(before >= 4, "{before} jobs journaled:\n{gpu_log}");
    let capture = start("capture-host", Some(0), &[]);
    let gpu = start("gpu-box", Some(1), &[0]);

    let outputs =
        finish_lab([capture, gpu, robot, worker, trainer]).unwrap_or_else(|e| panic!("{e}"));
    let gpu_log = &outputs[1];
    assert!(gpu_log.contains("resuming:"), "{gpu_log}");
    for l in gpu_log
        .lines()
        .filter(|l| l.contains("resuming") || l.contains("all jobs done"))
    {
        eprintln!("gpu-box: {l}");
    }
    // Every pair labelled once, every dataset and trial the in-process run's.
    assert_same_outcome(&reference, &lab);
}
