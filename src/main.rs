//! `psi`: the command line of Perceive-Simulate-Imitate as a dataflow.
//!
//! Thin by design: it parses arguments, calls the crates, and presents their results
//! (progress bars, tables, JSON, located diagnostics). See `psi --help`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use psi_dataflow::{bench, Graph, InProc, LoadError, Registry, RunOptions, Transport, TransportKind, ZenohOverrides, ZenohTransport};

/// Teach robots manipulation from human RGB-D videos: Perceive, Simulate, Imitate — as a
/// dataflow graph of operators, in one process or over many machines.
#[derive(Parser)]
#[command(name = "psi", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a graph file and print the resolved graph; every problem is reported with
    /// file:line:column. Exits 2 if the graph is invalid.
    Check {
        /// The graph YAML file.
        graph: PathBuf,
        /// Print the resolved graph as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a graph as Graphviz DOT or Mermaid (`psi graph g.yaml | dot -Tsvg > g.svg`).
    Graph {
        /// The graph YAML file.
        graph: PathBuf,
        #[arg(long, value_enum, default_value_t = GraphFormat::Dot)]
        format: GraphFormat,
    },
    /// Run a graph; prints per-stream and per-node statistics at the end.
    Run {
        /// The graph YAML file.
        graph: PathBuf,
        /// Run only the nodes placed on this machine (`machine:` in the graph; nodes without
        /// one are on `default`). Without it, the whole graph runs in this process.
        #[arg(long)]
        machine: Option<String>,
        /// zenoh endpoint to listen on (repeatable), replacing the graph's `zenoh.listen`.
        #[arg(long, value_name = "ENDPOINT")]
        listen: Vec<String>,
        /// zenoh endpoint to connect to (repeatable), replacing the graph's `zenoh.connect`.
        #[arg(long, value_name = "ENDPOINT")]
        connect: Vec<String>,
        /// Seconds to wait for the graph's other machines (default: the graph's `peer_timeout_s`).
        #[arg(long, value_name = "SECONDS")]
        peer_timeout: Option<f64>,
        /// A zenoh config file (JSON5) for TLS / mutual TLS and user-password authentication,
        /// replacing the graph's `zenoh.config`. Multicast scouting stays off regardless.
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// Print the run's statistics as JSON on standard output.
        #[arg(long)]
        json: bool,
        /// No progress bars or log lines while running.
        #[arg(long, short)]
        quiet: bool,
    },
    /// List the built-in operators, or describe one (ports, message types).
    Operators {
        /// An operator name, e.g. `demo.smooth`.
        name: Option<String>,
    },
    /// Benchmarks that print tables.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Throughput and p50/p99 latency between two operators over the in-process transport.
    Dataflow {
        /// Message sizes in bytes.
        #[arg(long, value_delimiter = ',', default_values_t = [64usize, 65536, 1228800])]
        sizes: Vec<usize>,
        /// Messages per throughput run.
        #[arg(long, default_value_t = 200_000)]
        count: u64,
        /// Messages per latency run (sent every `--interval-us`).
        #[arg(long, default_value_t = 20_000)]
        latency_count: u64,
        #[arg(long, default_value_t = 50)]
        interval_us: u64,
        /// How long an idle consumer spins before sleeping, µs.
        #[arg(long, default_value_t = 50)]
        spin_us: u64,
        #[arg(long)]
        json: bool,
    },
    /// The zenoh transport between two processes beside raw zenoh in the same run, and a
    /// distributed pool's job throughput with one and two worker processes (loopback only).
    Transport {
        /// Message sizes in bytes.
        #[arg(long, value_delimiter = ',', default_values_t = [64usize, 65536, 1228800])]
        sizes: Vec<usize>,
        #[arg(long)]
        json: bool,
    },
    /// One side of the raw-zenoh baseline (used by `psi bench transport`).
    #[command(hide = true)]
    ZenohRaw {
        #[arg(long, value_enum)]
        role: RawRole,
        /// The subscriber listens here; the publisher connects here.
        #[arg(long)]
        endpoint: String,
        #[arg(long, default_value_t = 64)]
        size: usize,
        #[arg(long)]
        count: u64,
        #[arg(long, default_value_t = 0)]
        interval_us: u64,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Subscriber: take samples on this thread from a FIFO channel, not in the callback.
        #[arg(long)]
        channel: bool,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum RawRole {
    Pub,
    Sub,
}

#[derive(Clone, Copy, ValueEnum)]
enum GraphFormat {
    Dot,
    Mermaid,
}

/// Every operator the `psi` binary knows.
fn registry() -> Registry {
    let mut r = Registry::new();
    psi_demo::register(&mut r);
    bench::register(&mut r);
    r
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PSI_LOG").unwrap_or_else(|_| "info,zenoh=error,zenoh_transport=error".into()),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Check { graph, json } => check(&graph, json),
        Command::Graph { graph, format } => match load(&graph) {
            Ok(g) => {
                print!("{}", match format {
                    GraphFormat::Dot => g.to_dot(),
                    GraphFormat::Mermaid => g.to_mermaid(),
                });
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
        Command::Run { graph, machine, listen, connect, peer_timeout, zenoh_config, json, quiet } => {
            let overrides = ZenohOverrides {
                listen,
                connect,
                mode: None,
                peer_timeout: peer_timeout.filter(|s| *s > 0.0).map(Duration::from_secs_f64),
                config_file: zenoh_config,
            };
            run(&graph, machine, overrides, json, quiet)
        }
        Command::Operators { name } => operators(name.as_deref()),
        Command::Bench(BenchCommand::Transport { sizes, json }) => {
            let exe = match std::env::current_exe() {
                Ok(e) => e,
                Err(e) => {
                    eprintln!("error: cannot find the psi executable: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let plan = psi_dataflow::zenoh::bench::TransportPlan { sizes, ..Default::default() };
            eprintln!("benchmarking on 127.0.0.1 (separate processes; this takes a minute)…");
            match psi_dataflow::zenoh::bench::run(&exe, &plan) {
                Ok((rows, pool)) if json => {
                    println!("{}", serde_json::to_string_pretty(&serde_json::json!({"transport": rows, "pool": pool})).unwrap_or_default());
                    ExitCode::SUCCESS
                }
                Ok((rows, pool)) => {
                    println!("zenoh transport, two processes on loopback, beside raw zenoh (same run)");
                    println!("throughput: back to back (raw: counted in zenoh's callback; raw+thread: taken on an application");
                    println!("thread from zenoh's FIFO channel); ratios are psi / raw; p50: paced (1 ms apart; 10 ms over 128 KiB)\n");
                    print!("{}", psi_dataflow::zenoh::bench::tables(&rows, &pool));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: benchmark failed: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bench(BenchCommand::ZenohRaw { role, endpoint, size, count, interval_us, out, channel }) => {
            use psi_dataflow::zenoh::bench::{raw_publisher, raw_subscriber};
            let r = match (role, out) {
                (RawRole::Sub, Some(out)) => raw_subscriber(&endpoint, count, &out, channel),
                (RawRole::Sub, None) => Err("--out is required for the subscriber".into()),
                (RawRole::Pub, _) => raw_publisher(&endpoint, size, count, interval_us),
            };
            match r {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bench(BenchCommand::Dataflow { sizes, count, latency_count, interval_us, spin_us, json }) => {
            let plan = bench::BenchPlan {
                sizes,
                throughput_count: count,
                latency_count,
                latency_interval_us: interval_us,
                spin: Duration::from_micros(spin_us),
            };
            match bench::run(&plan) {
                Ok(rows) if json => {
                    println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
                    ExitCode::SUCCESS
                }
                Ok(rows) => {
                    println!("dataflow benchmark: two operators, in-process transport, queue 64 (block)");
                    println!("throughput: {count} messages back to back; latency: {latency_count} messages every {interval_us} µs\n");
                    print!("{}", bench::table(&rows));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: benchmark failed: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

/// Load and validate; on failure print the diagnostics and return the exit code.
fn load(path: &std::path::Path) -> Result<Graph, ExitCode> {
    match Graph::load(path, &registry()) {
        Ok(g) => Ok(g),
        Err(LoadError::Invalid(errors)) => {
            eprint!("{}", errors.render());
            Err(ExitCode::from(2))
        }
        Err(e @ LoadError::Io { .. }) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(2))
        }
    }
}

fn check(path: &std::path::Path, json: bool) -> ExitCode {
    let g = match load(path) {
        Ok(g) => g,
        Err(code) => return code,
    };
    if json {
        let nodes: Vec<serde_json::Value> = g
            .nodes
            .iter()
            .map(|n| {
                serde_json::json!({
                    "id": n.id,
                    "operator": n.operator,
                    "machine": n.machine,
                    "workers": n.workers,
                    "inputs": n.inputs.iter().map(|i| serde_json::json!({
                        "name": i.name,
                        "from": i.from.iter().map(|r| format!("{}/{}", r.node, r.output)).collect::<Vec<_>>(),
                        "schema": i.schema,
                        "queue": i.queue,
                        "overflow": i.overflow,
                    })).collect::<Vec<_>>(),
                    "outputs": n.outputs.iter().map(|o| serde_json::json!({"name": o.name, "schema": o.schema})).collect::<Vec<_>>(),
                })
            })
            .collect();
        let out = serde_json::json!({"name": g.name, "file": g.file, "transport": g.transport, "zenoh": g.zenoh, "nodes": nodes});
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        print!("{}", g.describe());
        println!("ok: {} is valid", g.file);
    }
    ExitCode::SUCCESS
}

fn run(path: &std::path::Path, machine: Option<String>, overrides: ZenohOverrides, json: bool, quiet: bool) -> ExitCode {
    let graph = match load(path) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let registry = registry();
    if let Some(m) = machine.as_deref()
        && !graph.nodes.iter().any(|n| psi_dataflow::runtime::placed_on(n, Some(m))) {
            let mut machines: Vec<&str> = graph.nodes.iter().map(|n| n.machine.as_deref().unwrap_or("default")).collect();
            machines.sort();
            machines.dedup();
            eprintln!("error: no node of graph `{}` is placed on machine `{m}`; its machines: {}", graph.name, machines.join(", "));
            return ExitCode::from(2);
        }
    let transport: Arc<dyn Transport> = match graph.transport {
        TransportKind::Inproc => Arc::new(InProc::new()),
        TransportKind::Zenoh => match ZenohTransport::open(&graph, machine.as_deref(), &overrides) {
            Ok(t) => Arc::new(t),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        },
    };
    if !quiet && graph.transport == TransportKind::Zenoh {
        tracing::info!(machine = machine.as_deref().unwrap_or("(all nodes)"), "waiting for the graph's other machines");
    }
    let mut options = RunOptions { machine, ..RunOptions::default() };
    // How long idle consumers spin before sleeping (µs); see `RunOptions::spin`.
    if let Some(us) = std::env::var("PSI_SPIN_US").ok().and_then(|v| v.parse::<u64>().ok()) {
        options.spin = Duration::from_micros(us);
    }
    let running = match psi_dataflow::start(&graph, &registry, transport, &options) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let stop = running.stop_handle();
    let presses = std::sync::atomic::AtomicU32::new(0);
    // First Ctrl-C: stop cleanly (sources stop, queued work drains). Second: leave now.
    if let Err(e) = ctrlc::set_handler(move || {
        if presses.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 0 {
            eprintln!("\nstopping (Ctrl-C again to quit at once)…");
            stop.stop();
        } else {
            std::process::exit(130);
        }
    }) {
        tracing::warn!("Ctrl-C will not stop the run cleanly: {e}");
    }
    if !quiet {
        show_progress(&running);
    }
    match running.wait() {
        Ok(report) => {
            if json {
                println!("{}", serde_json::to_string_pretty(&report).unwrap_or_default());
            } else {
                eprint!("{}", report.table());
            }
            ExitCode::SUCCESS
        }
        Err(failure) => {
            eprint!("{}", failure.report.table());
            eprintln!("\nerror: {}", failure.error);
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({"error": failure.error.to_string(), "report": failure.report}))
                        .unwrap_or_default()
                );
            }
            ExitCode::FAILURE
        }
    }
}

/// Progress bars on a terminal; a log line every few seconds otherwise.
fn show_progress(running: &psi_dataflow::Running) {
    let tty = std::io::stderr().is_terminal();
    let multi = MultiProgress::new();
    let style = ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {elapsed}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    let mut bars: Vec<Option<ProgressBar>> = Vec::new();
    let mut last_log = Instant::now();
    while !running.is_finished() {
        std::thread::sleep(Duration::from_millis(100));
        let snapshot = running.progress();
        if tty {
            bars.resize(snapshot.len(), None);
            for (p, bar) in snapshot.iter().zip(bars.iter_mut()) {
                if p.total == 0 {
                    continue;
                }
                let b = bar.get_or_insert_with(|| {
                    let b = multi.add(ProgressBar::new(p.total));
                    b.set_style(style.clone());
                    b.set_prefix(p.node.clone());
                    b
                });
                b.set_length(p.total);
                b.set_position(p.done);
            }
        } else if last_log.elapsed() > Duration::from_secs(5) {
            last_log = Instant::now();
            for p in snapshot.iter().filter(|p| !p.finished && (p.done > 0 || p.total > 0)) {
                tracing::info!(node = %p.node, done = p.done, total = p.total, "progress");
            }
        }
    }
    for b in bars.into_iter().flatten() {
        b.finish();
    }
}

fn operators(name: Option<&str>) -> ExitCode {
    let r = registry();
    match name {
        None => {
            for op in r.iter() {
                println!("{:<16} {}", op.name, op.summary);
            }
            ExitCode::SUCCESS
        }
        Some(name) => match r.get(name) {
            Some(op) => {
                println!("{} ({:?}): {}", op.name, op.shape, op.summary);
                for p in &op.inputs {
                    println!("  input  {:<12} {:<28} {}", p.name, p.schema.unwrap_or("any"), p.doc);
                }
                for p in &op.outputs {
                    println!("  output {:<12} {:<28} {}", p.name, p.schema.unwrap_or("any"), p.doc);
                }
                ExitCode::SUCCESS
            }
            None => {
                eprintln!(
                    "error: unknown operator `{name}`{}",
                    r.closest(name).map(|c| format!("; did you mean `{c}`?")).unwrap_or_default()
                );
                ExitCode::from(2)
            }
        },
    }
}
