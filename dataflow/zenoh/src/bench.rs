//! `psi bench transport`: psi's zenoh transport between two processes, side by side with raw
//! zenoh measured in the same run; the job throughput of a distributed pool with one and two
//! worker processes; and a camera's stream (640×480 RGB-D frames at 30 fps) between two
//! processes: frames/s sustained and latency percentiles.
//!
//! Every case runs as separate processes of the `psi` executable on 127.0.0.1 with explicit
//! endpoints (multicast scouting off). Throughput is messages / (last receive − first send);
//! latency is receive time − send time on the same host clock, from a run paced so that
//! queues stay empty.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::err;
use crate::message::{Bytes, now_ns};
use crate::operator::BoxError;

/// What a receiving side writes when it is done.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Received {
    pub count: u64,
    pub p50_us: Option<f64>,
    pub p99_us: Option<f64>,
    pub first_sent_ns: u64,
    pub last_received_ns: u64,
}

impl Received {
    pub fn msgs_per_s(&self) -> f64 {
        let span = self.last_received_ns.saturating_sub(self.first_sent_ns) as f64 / 1e9;
        if span > 0.0 {
            self.count as f64 / span
        } else {
            f64::NAN
        }
    }
}

fn raw_config(listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Config, BoxError> {
    let mut c = zenoh::Config::default();
    let list = |e: Option<&str>| {
        serde_json::to_string(&e.into_iter().collect::<Vec<_>>()).unwrap_or_else(|_| "[]".into())
    };
    c.insert_json5("mode", "\"peer\"")
        .map_err(|e| e.to_string())?;
    c.insert_json5("listen/endpoints", &list(listen))
        .map_err(|e| e.to_string())?;
    c.insert_json5("connect/endpoints", &list(connect))
        .map_err(|e| e.to_string())?;
    c.insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| e.to_string())?;
    c.insert_json5("scouting/gossip/enabled", "false")
        .map_err(|e| e.to_string())?;
    c.insert_json5("open/return_conditions/connect_scouted", "false")
        .map_err(|e| e.to_string())?;
    Ok(c)
}

const RAW_KEY: &str = "psi-bench/raw/stream";
const RAW_READY: &str = "psi-bench/raw/ready";

/// The raw-zenoh subscriber: counts `count` samples, latency from the 8-byte send time in
/// each sample's attachment, then writes [`Received`] to `out`. With `channel`, samples are
/// taken on an application thread from zenoh's FIFO channel handler (how most applications
/// consume, and what psi does by handing them to an operator thread); otherwise they are
/// counted in zenoh's callback itself.
pub fn raw_subscriber(listen: &str, count: u64, out: &Path, channel: bool) -> Result<(), BoxError> {
    let session = zenoh::open(raw_config(Some(listen), None)?)
        .wait()
        .map_err(err)?;
    let samples = Arc::new(Mutex::new(Vec::with_capacity(count as usize)));
    let first = Arc::new(AtomicU64::new(0));
    let last = Arc::new(AtomicU64::new(0));
    let (s2, f2, l2) = (samples.clone(), first.clone(), last.clone());
    let record = move |sample: &zenoh::sample::Sample| {
        let now = now_ns();
        let sent = sample
            .attachment()
            .map(|a| a.to_bytes())
            .and_then(|b| {
                b.get(..8)
                    .map(|x| u64::from_le_bytes(x.try_into().unwrap_or([0; 8])))
            })
            .unwrap_or(now);
        let _ = f2.compare_exchange(0, sent, Ordering::SeqCst, Ordering::SeqCst);
        l2.store(now, Ordering::SeqCst);
        s2.lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(now.saturating_sub(sent));
    };
    let deadline = Instant::now() + Duration::from_secs(300);
    let done = || {
        (samples.lock().unwrap_or_else(|p| p.into_inner()).len() as u64) >= count
            || Instant::now() > deadline
    };
    if channel {
        let sub = session
            .declare_subscriber(RAW_KEY)
            .with(zenoh::handlers::FifoChannel::new(64))
            .wait()
            .map_err(err)?;
        let token = session
            .liveliness()
            .declare_token(RAW_READY)
            .wait()
            .map_err(err)?;
        while !done() {
            if let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(20)) {
                record(&sample);
            }
        }
        drop(token);
    } else {
        let _sub = session
            .declare_subscriber(RAW_KEY)
            .callback(move |s| record(&s))
            .wait()
            .map_err(err)?;
        let token = session
            .liveliness()
            .declare_token(RAW_READY)
            .wait()
            .map_err(err)?;
        while !done() {
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(token);
    }
    let mut lat = samples.lock().unwrap_or_else(|p| p.into_inner()).clone();
    lat.sort_unstable();
    let pct = |p: f64| (!lat.is_empty()).then(|| crate::dataflow_bench::percentile(&lat, p));
    let r = Received {
        count: lat.len() as u64,
        p50_us: pct(0.5),
        p99_us: pct(0.99),
        first_sent_ns: first.load(Ordering::SeqCst),
        last_received_ns: last.load(Ordering::SeqCst),
    };
    std::fs::write(out, serde_json::to_vec(&r)?)?;
    let _ = session.close().wait();
    Ok(())
}

/// The raw-zenoh publisher: waits for the subscriber, sends `count` samples of `size` bytes
/// (one shared body, the send time as attachment; blocking congestion control, as psi), then
/// waits for the subscriber to finish.
pub fn raw_publisher(
    connect: &str,
    size: usize,
    count: u64,
    interval_us: u64,
) -> Result<(), BoxError> {
    let session = zenoh::open(raw_config(None, Some(connect))?)
        .wait()
        .map_err(err)?;
    let publisher = session
        .declare_publisher(RAW_KEY)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(err)?;
    let ready = |s: &zenoh::Session| {
        s.liveliness()
            .get(RAW_READY)
            .timeout(Duration::from_millis(300))
            .wait()
            .map(|r| r.into_iter().any(|x| x.result().is_ok()))
            .unwrap_or(false)
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(ready(&session)
        && publisher
            .matching_status()
            .wait()
            .map(|m| m.matching())
            .unwrap_or(false))
    {
        if Instant::now() > deadline {
            return Err("the raw subscriber never appeared".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let body = Bytes::from(vec![0xA5u8; size]);
    let start = Instant::now();
    for i in 0..count {
        if interval_us > 0 {
            let due = start + Duration::from_micros(interval_us * i);
            while Instant::now() < due {
                std::hint::spin_loop();
            }
        }
        publisher
            .put(body.clone())
            .attachment(now_ns().to_le_bytes().to_vec())
            .wait()
            .map_err(err)?;
    }
    let deadline = Instant::now() + Duration::from_secs(300);
    while ready(&session) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = session.close().wait();
    Ok(())
}

/// One line of the transport table.
#[derive(Clone, Debug, Serialize)]
pub struct TransportRow {
    pub size: usize,
    /// Raw zenoh consumed on an application thread (FIFO channel handler).
    pub raw_channel_msgs_per_s: f64,
    pub raw_msgs_per_s: f64,
    pub psi_msgs_per_s: f64,
    pub throughput_ratio: f64,
    pub raw_p50_us: f64,
    /// Raw zenoh's p50 taken on an application thread (what a hand-off to a thread costs).
    pub raw_channel_p50_us: f64,
    pub psi_p50_us: f64,
    pub latency_ratio: f64,
}

/// Job throughput of a distributed pool by number of worker processes.
#[derive(Clone, Debug, Serialize)]
pub struct PoolRow {
    pub worker_processes: usize,
    pub jobs: u64,
    pub jobs_per_s: f64,
    pub speedup: f64,
}

/// A camera's frames between two processes, paced at the camera's rate.
#[derive(Clone, Debug, Serialize)]
pub struct CameraRow {
    pub width: u32,
    pub height: u32,
    /// Bytes per frame: `rgb8` color (3 B/pixel) and `16UC1` depth (2 B/pixel) in one message.
    pub frame_bytes: usize,
    pub offered_fps: f64,
    pub frames_sent: u64,
    pub frames_received: u64,
    /// Frames received / (last receive − first send).
    pub fps: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
}

/// What `psi bench transport` runs.
#[derive(Clone, Debug)]
pub struct TransportPlan {
    pub sizes: Vec<usize>,
    /// Messages per throughput run, by size (fewer for large frames).
    pub throughput_count: fn(usize) -> u64,
    pub latency_count: u64,
    /// Pause between messages of the latency runs, by size: long enough that no queue forms.
    pub latency_interval_us: fn(usize) -> u64,
    pub pool_jobs: u64,
    pub pool_job_us: u64,
    /// Run the pool case.
    pub pool: bool,
    /// Frames of the camera case (0: skip it), at `camera_fps`, `camera_width` × `camera_height`.
    pub camera_frames: u64,
    pub camera_fps: f64,
    pub camera_width: u32,
    pub camera_height: u32,
    /// Runs of every transport case; the table gives their medians (this VM's neighbours move
    /// single runs by tens of percent).
    pub repeat: usize,
}

impl Default for TransportPlan {
    fn default() -> Self {
        TransportPlan {
            sizes: vec![64, 64 * 1024, 1200 * 1024],
            throughput_count: |size| match size {
                s if s <= 1024 => 200_000,
                s if s <= 128 * 1024 => 20_000,
                _ => 1_000,
            },
            latency_count: 2_000,
            latency_interval_us: |size| if size <= 128 * 1024 { 1_000 } else { 10_000 },
            pool_jobs: 60,
            pool_job_us: 50_000,
            pool: true,
            camera_frames: 300,
            camera_fps: 30.0,
            camera_width: 640,
            camera_height: 480,
            repeat: 1,
        }
    }
}

fn free_endpoint() -> Result<String, BoxError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// Wait until something accepts TCP connections at `endpoint` (a process we started is up),
/// so the next process's first connect succeeds instead of waiting for zenoh's retry.
fn wait_listening(endpoint: &str, limit: Duration) -> Result<(), BoxError> {
    let addr: std::net::SocketAddr = endpoint.trim_start_matches("tcp/").parse()?;
    let t = Instant::now();
    while std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(100)).is_err() {
        if t.elapsed() > limit {
            return Err(format!("nothing listens on {endpoint} after {limit:?}").into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}

fn spawn(exe: &Path, args: &[String]) -> Result<Child, BoxError> {
    Ok(Command::new(exe)
        .args(args)
        .env("PSI_LOG", "error")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?)
}

/// Wait for `child` at most `limit` (then kill it: it is ours).
fn wait(mut child: Child, limit: Duration, what: &str) -> Result<(), BoxError> {
    let t = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            if status.success() {
                return Ok(());
            }
            let out = child.wait_with_output()?;
            return Err(format!("{what} failed: {}", String::from_utf8_lossy(&out.stderr)).into());
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("{what} took longer than {limit:?}").into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn read(path: &Path) -> Result<Received, BoxError> {
    Ok(serde_json::from_slice(&std::fs::read(path)?)?)
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

const LIMIT: Duration = Duration::from_secs(300);

fn raw_case(
    exe: &Path,
    dir: &Path,
    size: usize,
    count: u64,
    interval_us: u64,
    channel: bool,
) -> Result<Received, BoxError> {
    let ep = free_endpoint()?;
    let out = dir.join(format!("raw-{size}-{count}-{channel}.json"));
    let (size_s, count_s, int_s) = (size.to_string(), count.to_string(), interval_us.to_string());
    let mut sub_args = s(&[
        "bench",
        "zenoh-raw",
        "--role",
        "sub",
        "--endpoint",
        &ep,
        "--count",
        &count_s,
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    if channel {
        sub_args.push("--channel".into());
    }
    let sub = spawn(exe, &sub_args)?;
    let publ = spawn(
        exe,
        &s(&[
            "bench",
            "zenoh-raw",
            "--role",
            "pub",
            "--endpoint",
            &ep,
            "--size",
            &size_s,
            "--count",
            &count_s,
            "--interval-us",
            &int_s,
        ]),
    )?;
    wait(publ, LIMIT, "raw zenoh publisher")?;
    wait(sub, LIMIT, "raw zenoh subscriber")?;
    read(&out)
}

fn psi_case(
    exe: &Path,
    dir: &Path,
    size: usize,
    count: u64,
    interval_us: u64,
) -> Result<Received, BoxError> {
    let ep = free_endpoint()?;
    let out = dir.join(format!("psi-{size}-{count}.json"));
    let graph = dir.join(format!("psi-{size}-{count}.yaml"));
    std::fs::write(
        &graph,
        format!(
            "name: bench-transport\ntransport: zenoh\nzenoh: {{namespace: psi-bench, peer_timeout_s: 30}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: {size}, count: {count}, interval_us: {interval_us}}}}}\n  - {{id: sink, operator: bench.sink, machine: b, config: {{slot: s, expect: {count}, out: {}}}, inputs: {{in: {{from: src/out, queue: 64}}}}}}\n",
            out.display()
        ),
    )?;
    let g = graph.to_str().unwrap_or("");
    let sink = spawn(
        exe,
        &s(&["run", g, "--quiet", "--machine", "b", "--listen", &ep]),
    )?;
    let src = spawn(
        exe,
        &s(&["run", g, "--quiet", "--machine", "a", "--connect", &ep]),
    )?;
    wait(src, LIMIT, "psi producer")?;
    wait(sink, LIMIT, "psi consumer")?;
    read(&out)
}

fn pool_case(
    exe: &Path,
    dir: &Path,
    workers: usize,
    plan: &TransportPlan,
) -> Result<Received, BoxError> {
    let out = dir.join(format!("pool-{workers}.json"));
    let graph = dir.join(format!("pool-{workers}.yaml"));
    std::fs::write(
        &graph,
        format!(
            "name: bench-pool\ntransport: zenoh\nzenoh: {{namespace: psi-bench, peer_timeout_s: 30}}\nnodes:\n  - {{id: src, operator: bench.source, machine: a, config: {{size: 64, count: {}}}}}\n  - {{id: work, operator: bench.work, machine: w, pool: true, config: {{work_us: {}, spin: true}}, inputs: {{in: {{from: src/out, queue: 1}}}}}}\n  - {{id: sink, operator: bench.sink, machine: a, config: {{slot: s, out: {}}}, inputs: {{in: work/out}}}}\n",
            plan.pool_jobs,
            plan.pool_job_us,
            out.display()
        ),
    )?;
    let g = graph.to_str().unwrap_or("");
    let eps: Vec<String> = (0..=workers)
        .map(|_| free_endpoint())
        .collect::<Result<_, _>>()?;
    let mut children = vec![spawn(
        exe,
        &s(&["run", g, "--quiet", "--machine", "a", "--listen", &eps[0]]),
    )?];
    for w in 1..=workers {
        let mut args = s(&["run", g, "--quiet", "--machine", "w", "--listen", &eps[w]]);
        for e in &eps[..w] {
            args.extend(s(&["--connect", e]));
        }
        wait_listening(&eps[w - 1], LIMIT)?;
        children.push(spawn(exe, &args)?);
    }
    for (i, c) in children.into_iter().enumerate() {
        wait(
            c,
            LIMIT,
            if i == 0 {
                "pool coordinator"
            } else {
                "pool worker"
            },
        )?;
    }
    read(&out)
}

/// Run the transport benchmark with the `psi` executable `exe`.
pub fn run(
    exe: &Path,
    plan: &TransportPlan,
) -> Result<(Vec<TransportRow>, Vec<PoolRow>, Option<CameraRow>), BoxError> {
    let dir = std::env::temp_dir().join(format!("psi-bench-transport-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    for &size in &plan.sizes {
        let count = (plan.throughput_count)(size);
        let (n, gap) = (plan.latency_count, (plan.latency_interval_us)(size));
        let n = if gap >= 10_000 { n / 4 } else { n };
        // Each repeat runs every case once, interleaved, so a noisy phase of the machine
        // touches raw and psi alike.
        let mut runs: [Vec<f64>; 6] = Default::default();
        for _ in 0..plan.repeat.max(1) {
            runs[0].push(raw_case(exe, &dir, size, count, 0, false)?.msgs_per_s());
            runs[1].push(raw_case(exe, &dir, size, count, 0, true)?.msgs_per_s());
            runs[2].push(psi_case(exe, &dir, size, count, 0)?.msgs_per_s());
            runs[3].push(
                raw_case(exe, &dir, size, n, gap, false)?
                    .p50_us
                    .unwrap_or(f64::NAN),
            );
            runs[4].push(
                psi_case(exe, &dir, size, n, gap)?
                    .p50_us
                    .unwrap_or(f64::NAN),
            );
            runs[5].push(
                raw_case(exe, &dir, size, n, gap, true)?
                    .p50_us
                    .unwrap_or(f64::NAN),
            );
        }
        let [raw, raw_channel, psi, raw_lat, psi_lat, raw_channel_lat] = runs.map(median);
        rows.push(TransportRow {
            size,
            raw_channel_msgs_per_s: raw_channel,
            raw_msgs_per_s: raw,
            psi_msgs_per_s: psi,
            throughput_ratio: psi / raw,
            raw_p50_us: raw_lat,
            raw_channel_p50_us: raw_channel_lat,
            psi_p50_us: psi_lat,
            latency_ratio: psi_lat / raw_lat,
        });
    }
    let mut pool = Vec::new();
    if plan.pool {
        let one = pool_case(exe, &dir, 1, plan)?;
        let two = pool_case(exe, &dir, 2, plan)?;
        let base = one.msgs_per_s();
        pool.push(PoolRow {
            worker_processes: 1,
            jobs: one.count,
            jobs_per_s: base,
            speedup: 1.0,
        });
        pool.push(PoolRow {
            worker_processes: 2,
            jobs: two.count,
            jobs_per_s: two.msgs_per_s(),
            speedup: two.msgs_per_s() / base,
        });
    }
    let camera = (plan.camera_frames > 0)
        .then(|| camera_case(exe, &dir, plan))
        .transpose()?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok((rows, pool, camera))
}

/// RGB-D frames (color and depth in one message) at the camera's rate, psi to psi.
fn camera_case(exe: &Path, dir: &Path, plan: &TransportPlan) -> Result<CameraRow, BoxError> {
    let pixels = plan.camera_width as usize * plan.camera_height as usize;
    let frame_bytes = pixels * (3 + 2);
    let interval_us = (1e6 / plan.camera_fps.max(1e-3)).round() as u64;
    let r = psi_case(exe, dir, frame_bytes, plan.camera_frames, interval_us)?;
    Ok(CameraRow {
        width: plan.camera_width,
        height: plan.camera_height,
        frame_bytes,
        offered_fps: plan.camera_fps,
        frames_sent: plan.camera_frames,
        frames_received: r.count,
        fps: r.msgs_per_s(),
        p50_ms: r.p50_us.unwrap_or(f64::NAN) / 1e3,
        p99_ms: r.p99_us.unwrap_or(f64::NAN) / 1e3,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The tables `psi bench transport` prints.
/// The benchmark's tables, as `psi bench transport` prints them.
pub fn tables(rows: &[TransportRow], pool: &[PoolRow], camera: Option<&CameraRow>) -> String {
    let mut s = String::new();
    if !rows.is_empty() {
        s.push_str(&format!(
            "{:>10}  {:>12}  {:>14}  {:>12}  {:>7}  {:>10}  {:>12}  {:>10}  {:>7}\n",
            "size",
            "raw msg/s",
            "raw+thread/s",
            "psi msg/s",
            "ratio",
            "raw p50 µs",
            "+thread p50",
            "psi p50 µs",
            "ratio"
        ));
    }
    for r in rows {
        s.push_str(&format!(
            "{:>10}  {:>12.0}  {:>14.0}  {:>12.0}  {:>7.2}  {:>10.1}  {:>12.1}  {:>10.1}  {:>7.2}\n",
            crate::report::human_bytes(r.size as u64),
            r.raw_msgs_per_s,
            r.raw_channel_msgs_per_s,
            r.psi_msgs_per_s,
            r.throughput_ratio,
            r.raw_p50_us,
            r.raw_channel_p50_us,
            r.psi_p50_us,
            r.latency_ratio
        ));
    }
    if !pool.is_empty() {
        s.push_str(&format!(
            "\n{:>16}  {:>6}  {:>8}  {:>8}\n",
            "worker processes", "jobs", "jobs/s", "speedup"
        ));
    }
    for p in pool {
        s.push_str(&format!(
            "{:>16}  {:>6}  {:>8.1}  {:>7.2}×\n",
            p.worker_processes, p.jobs, p.jobs_per_s, p.speedup
        ));
    }
    if let Some(c) = camera {
        s.push_str(&format!(
            "\ncamera: {}×{} RGB-D ({} a frame) offered at {:.0} fps: {} of {} frames, {:.2} fps, p50 {:.2} ms, p99 {:.2} ms\n",
            c.width,
            c.height,
            crate::report::human_bytes(c.frame_bytes as u64),
            c.offered_fps,
            c.frames_received,
            c.frames_sent,
            c.fps,
            c.p50_ms,
            c.p99_ms
        ));
    }
    s
}
