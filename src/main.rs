//! `psi`: the command line of Perceive-Simulate-Imitate as a dataflow.
//!
//! Thin by design: it parses arguments, calls the crates, and presents their results
//! (progress bars, tables, JSON, located diagnostics). See `psi --help`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

mod args;
mod demo;
mod eval;
mod imitate;
mod import_bench;
mod perceive;
mod pool_bench;
mod robot;
mod sim;

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use psi_dataflow::{
    Graph, InProc, LoadError, Override, Registry, RunOptions, Transport, TransportKind, bench,
};
use psi_zenoh::{ZenohOverrides, ZenohTransport};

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
        #[command(flatten)]
        set: SetArgs,
    },
    /// Print a graph as Graphviz DOT or Mermaid (`psi graph g.yaml | dot -Tsvg > g.svg`).
    Graph {
        /// The graph YAML file.
        graph: PathBuf,
        #[arg(long, value_enum, default_value_t = GraphFormat::Dot)]
        format: GraphFormat,
        #[command(flatten)]
        set: SetArgs,
    },
    /// Run a graph; prints per-stream and per-node statistics at the end.
    Run {
        /// The graph YAML file.
        graph: PathBuf,
        #[command(flatten)]
        set: SetArgs,
        /// Run only the nodes placed on this machine (`machine:` in the graph; nodes without
        /// one are on `default`). Without it, the whole graph runs in this process.
        #[arg(long)]
        machine: Option<String>,
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Seconds to wait for the graph's other machines (default: the graph's `peer_timeout_s`).
        #[arg(long, value_name = "SECONDS", value_parser = args::seconds)]
        peer_timeout: Option<f64>,
        /// Print the run's statistics as JSON on standard output.
        #[arg(long)]
        json: bool,
        /// No progress bars or log lines while running.
        #[arg(long, short)]
        quiet: bool,
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Feed a recording back into a graph in place of the nodes that produced its streams (the
    /// rest of the graph runs on them), at the recorded rate, a multiple of it, or `max`.
    Replay {
        /// The MCAP file (`psi run --record`, or a `record.mcap` node).
        file: PathBuf,
        /// The graph to run on the recorded streams. Without one, the streams are published on
        /// zenoh under their recorded keys, for the graph's own `psi run --machine …` processes
        /// or any zenoh client (give endpoints with --listen / --connect).
        #[arg(long)]
        graph: Option<PathBuf>,
        #[command(flatten)]
        set: SetArgs,
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Without --graph: seconds to wait for a subscriber on every replayed stream.
        #[arg(long, value_name = "SECONDS", default_value_t = 30.0, value_parser = args::seconds)]
        wait: f64,
        /// `1` = as recorded, `2` = twice as fast, `max` = as fast as the graph takes them.
        #[arg(long, default_value = "1")]
        rate: psi_record::Rate,
        /// Replay only streams matching these globs (topic or `<node>/<output>`, `*` stops at `/`).
        #[arg(long, value_name = "GLOB", num_args = 1..)]
        topics: Vec<String>,
        /// Skip messages before this many seconds from the recording's first message.
        #[arg(long, value_name = "SECONDS", value_parser = args::offset_seconds)]
        start: Option<f64>,
        /// Skip messages after this many seconds from the recording's first message.
        #[arg(long, value_name = "SECONDS", value_parser = args::offset_seconds)]
        end: Option<f64>,
        /// Start over at the end, until Ctrl-C.
        #[arg(long = "loop")]
        looped: bool,
        /// Run only the nodes placed on this machine.
        #[arg(long)]
        machine: Option<String>,
        #[arg(long)]
        json: bool,
        #[arg(long, short)]
        quiet: bool,
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Summarise a recording: channels, schemas, message counts, time range, rates, sizes.
    /// A file whose writer was killed is read up to its last complete chunk and reported as
    /// cut short (exit 0); a file that is not MCAP is an error (exit 2).
    Inspect {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// List the built-in operators, or describe one: its ports and message types, and every
    /// `config` key with its type, default and meaning.
    Operators {
        /// An operator name, e.g. `demo.smooth`.
        name: Option<String>,
    },
    /// Synthetic human demonstrations.
    #[command(subcommand)]
    Demo(demo::DemoCommand),
    /// Robot models: list them, forward and inverse kinematics. Quaternions on the command
    /// line and in JSON are w, x, y, z (scalar first); TUM trajectory files keep TUM's order.
    #[command(subcommand)]
    Robot(robot::RobotCommand),
    /// The Simulate step: pair execution and its benchmark.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// The Perceive step: track the object through episodes, measure trackers against ground
    /// truth, time registration.
    #[command(subcommand)]
    Perceive(perceive::PerceiveCommand),
    /// The Imitate step: train the PSI policy on a dataset file (the paper's two-stage
    /// schedules, progress, loss curve, resumable checkpoints), report held-out error, or
    /// time training and inference (--bench).
    Train(imitate::TrainArgs),
    /// Run a trained policy on an episode folder's first frame, mask and goal point: the
    /// 16-waypoint trajectory and the K anchor-grasp probabilities.
    Predict(imitate::PredictArgs),
    /// The paper's tables in simulation: run an evaluation graph (an `eval.report` node;
    /// default configs/laptop.yaml, the whole pipeline) and print its tables, or print the
    /// tables of a report already written (`--report report`).
    Eval {
        /// The graph to run.
        #[arg(default_value = "configs/laptop.yaml")]
        graph: PathBuf,
        #[command(flatten)]
        set: SetArgs,
        /// Do not run anything: print the tables of this report folder (its results.json).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print results.json instead of the tables.
        #[arg(long)]
        json: bool,
        /// No progress bars or log lines while running.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Benchmarks that print tables.
    #[command(subcommand)]
    Bench(BenchCommand),
}

/// `--set`, for every command that reads a graph.
#[derive(clap::Args, Clone, Debug, Default)]
struct SetArgs {
    /// Override one value of the graph, validated like the file: `NODE.config.KEY=VALUE`,
    /// `NODE.workers=2`, `zenoh.listen=tcp/127.0.0.1:7447` (repeatable; the value is YAML).
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = parse_override)]
    set: Vec<Override>,
}

fn parse_override(text: &str) -> Result<Override, String> {
    Override::parse(text).map_err(|e| e.reason)
}

/// zenoh options of `psi run` and `psi replay`.
#[derive(clap::Args, Clone, Debug, Default)]
struct ZenohArgs {
    /// zenoh endpoint to listen on (repeatable), replacing the graph's `zenoh.listen`.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// zenoh endpoint to connect to (repeatable), replacing the graph's `zenoh.connect`.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A zenoh config file (JSON5) for TLS / mutual TLS and user-password authentication,
    /// replacing the graph's `zenoh.config`. Multicast scouting stays off regardless.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Journal the finished jobs of the work pools coordinated in this process in DIR (one
    /// MCAP file per pool, `<graph>.<pool>.journal.mcap`) and resume from it: if this process
    /// dies, the same command started again (within the graph's peer timeout) runs only the
    /// jobs that were not finished, and the run goes on.
    #[arg(long, value_name = "DIR")]
    journal: Option<PathBuf>,
}

impl ZenohArgs {
    fn overrides(self, peer_timeout: Option<f64>) -> ZenohOverrides {
        ZenohOverrides {
            listen: self.listen,
            connect: self.connect,
            mode: None,
            peer_timeout: peer_timeout
                .filter(|s| *s > 0.0)
                .map(Duration::from_secs_f64),
            config_file: self.zenoh_config,
            journal: self
                .journal
                .map(|d| psi_record::McapJournalStore::new(d).into_journal()),
        }
    }
}

/// Recording options of `psi run` and `psi replay`.
#[derive(clap::Args, Clone, Debug, Default)]
struct RecordArgs {
    /// Record the graph's streams to this MCAP file (one channel per stream, with schemas).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// With --record: only streams matching these globs (topic or `<node>/<output>`).
    #[arg(long = "record-topics", value_name = "GLOB", num_args = 1.., requires = "record")]
    record_topics: Vec<String>,
    /// With --record: chunk compression (none, lz4, zstd; default none, see `psi bench record`).
    #[arg(long, value_name = "ALGO", requires = "record")]
    compression: Option<psi_record::Compression>,
    /// With --record: bytes per chunk (default 4 MiB).
    #[arg(long, value_name = "BYTES", requires = "record")]
    chunk_size: Option<u64>,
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
    /// The zenoh transport between two processes beside raw zenoh in the same run, a
    /// distributed pool's job throughput with one and two worker processes, and a camera's
    /// 640×480 RGB-D stream at 30 fps (frames/s, p50/p99 latency); loopback only.
    Transport {
        /// Message sizes in bytes.
        #[arg(long, value_delimiter = ',', default_values_t = [64usize, 65536, 1228800])]
        sizes: Vec<usize>,
        /// Runs of every case; the table gives medians (single runs on a shared VM move by
        /// tens of percent).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// Which cases: `sizes` (psi beside raw zenoh per size), `pool` (a distributed pool
        /// with one and two worker processes), `camera` (640×480 RGB-D at 30 fps).
        #[arg(long, value_delimiter = ',', default_values_t = [String::from("sizes"), String::from("pool"), String::from("camera")])]
        cases: Vec<String>,
        /// Frames of the camera case (30 fps: 300 frames take 10 s).
        #[arg(long, default_value_t = 300)]
        camera_frames: u64,
        #[arg(long)]
        json: bool,
    },
    /// Recording throughput of 640×480 RGB-D frames (color + 16-bit depth, Foxglove RawImage)
    /// per compression setting, beside a plain sequential write of the same bytes.
    Record {
        /// RGB-D frame pairs to record per setting.
        #[arg(long, default_value_t = 90)]
        frames: usize,
        /// Where the files go (default: the system's temporary folder).
        #[arg(long)]
        dir: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// How fast a bag becomes episodes: reading and decoding alone, and the whole
    /// `psi demo import` with its PNG writes (frames per wall second and per CPU second).
    /// The Python `rosbags` reader's yardstick is `tests/interop/rosbags_read_bench.py`.
    Import {
        /// A rosbag2 (MCAP) file or folder, or a RealSense / ROS 1 bag (default topics).
        bag: PathBuf,
        /// Runs of each phase; medians are printed.
        #[arg(long, default_value_t = 5, value_parser = args::count)]
        repeat: usize,
        /// Where the timed import writes (default: the system's temporary folder).
        #[arg(long)]
        dir: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// RGB-D rendering speed (render and depth noise separately, one core) on a table-top
    /// scene like the synthetic demonstrations'.
    Capture {
        #[arg(long, default_value_t = 300, value_parser = args::count)]
        frames: usize,
        #[arg(long, default_value_t = 640, value_parser = args::image_side)]
        width: u32,
        #[arg(long, default_value_t = 480, value_parser = args::image_side)]
        height: u32,
        /// Also write the middle frame (color | depth) as a PNG here.
        #[arg(long, value_name = "FILE.png")]
        preview: Option<PathBuf>,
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
    psi_record::register(&mut r);
    psi_capture::operator::register(&mut r);
    psi_ros::register(&mut r);
    psi_ros2::register(&mut r);
    psi_simulate::operator::register(&mut r);
    psi_perceive::operator::register(&mut r);
    psi_imitate::operator::register(&mut r);
    psi_execute::operator::register(&mut r);
    psi_eval::operator::register(&mut r);
    bench::register(&mut r);
    r
}

/// Keep the memory a training step frees for the next step instead of handing it back to
/// the kernel. A step allocates and frees the same activations (up to ~16 MB each) every
/// time; glibc's defaults return such blocks with `munmap`/trim, and the kernel then zeroes
/// fresh pages on the next step's first touch (`clear_page` was 5–17 % of `psi train --bench`
/// under `perf`). Blocks under 32 MB (glibc's maximum threshold) now come from the heap, and
/// the heap is not trimmed: a step 7 % faster (8 paired runs; README, "Imitate"), at the price of a
/// process holding its peak memory until it exits.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}

fn main() -> ExitCode {
    // A reader that goes away (`psi eval --report report | head`) ends the process the way
    // it ends `cat`, instead of a panic on every later print.
    #[cfg(unix)]
    // SAFETY: called first thing, before any other thread exists; SIG_DFL is a valid action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PSI_LOG")
                .unwrap_or_else(|_| "info,zenoh=error,zenoh_transport=error,factrs=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Colours only on a terminal: a log sent to a file or a pipe stays plain text.
        .with_ansi(std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none())
        .with_target(false)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Check { graph, json, set } => check(&graph, &set.set, json),
        Command::Graph { graph, format, set } => match load(&graph, &set.set) {
            Ok(g) => {
                print!(
                    "{}",
                    match format {
                        GraphFormat::Dot => g.to_dot(),
                        GraphFormat::Mermaid => g.to_mermaid(),
                    }
                );
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
        Command::Eval {
            graph,
            report,
            json,
            quiet,
            set,
        } => eval::eval(&graph, &set.set, report.as_deref(), json, |g| {
            match load(g, &set.set) {
                Ok(g) => run(
                    g,
                    RunOptions::default(),
                    ZenohArgs::default().overrides(None),
                    &RecordArgs::default(),
                    false,
                    quiet,
                ),
                Err(code) => code,
            }
        }),
        Command::Run {
            graph,
            set,
            machine,
            zenoh,
            peer_timeout,
            json,
            quiet,
            record,
        } => {
            let overrides = zenoh.overrides(peer_timeout);
            match load(&graph, &set.set) {
                Ok(g) => run(
                    g,
                    RunOptions {
                        machine,
                        ..RunOptions::default()
                    },
                    overrides,
                    &record,
                    json,
                    quiet,
                ),
                Err(code) => code,
            }
        }
        Command::Replay {
            file,
            graph,
            set,
            rate,
            topics,
            start,
            end,
            looped,
            machine,
            zenoh,
            wait,
            json,
            quiet,
            record,
        } => {
            let topics = match psi_record::TopicFilter::new(&topics) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let plan = psi_record::ReplayPlan {
                path: file,
                topics,
                rate,
                start_s: start,
                end_s: end,
                looped,
            };
            let overrides = zenoh.overrides(None);
            match graph {
                Some(graph) => replay(
                    plan, &graph, &set.set, machine, overrides, &record, json, quiet,
                ),
                None => replay_to_zenoh(plan, overrides, wait, json),
            }
        }
        Command::Inspect { file, json } => inspect(&file, json),
        Command::Demo(command) => demo::run(command),
        Command::Robot(command) => robot::run(command),
        Command::Sim(command) => sim::run(command),
        Command::Perceive(command) => perceive::run(command),
        Command::Train(args) => imitate::train_command(args),
        Command::Predict(args) => imitate::predict_command(args),
        Command::Bench(BenchCommand::Import {
            bag,
            repeat,
            dir,
            json,
        }) => import_bench::run(&bag, repeat, dir, json),
        Command::Bench(BenchCommand::Record { frames, dir, json }) => {
            bench_record(frames, dir, json)
        }
        Command::Bench(BenchCommand::Capture {
            frames,
            width,
            height,
            preview,
            json,
        }) => {
            let b = match psi_capture::bench::run(width, height, frames.max(1), preview.as_deref())
            {
                Ok(b) => b,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&b).unwrap_or_default());
            } else {
                println!(
                    "RGB-D rendering, {}×{}, {} triangles, {} frames, one core",
                    b.width, b.height, b.triangles, b.frames
                );
                println!(
                    "render      {:>8.0} frames/s  (the whole scene each frame)",
                    b.render_fps
                );
                println!(
                    "render over {:>8.0} frames/s  (bottle and hand over a layer of the still scene)",
                    b.render_over_fps
                );
                println!("depth noise {:>8.0} frames/s", b.noise_fps);
                println!(
                    "both        {:>8.0} frames/s  (render over, noise)",
                    b.total_fps
                );
                println!(
                    "episodes    {:>8.0} frames/s  (one per task, {} frames: scenes, hand, blur, noise)",
                    b.episode_fps, b.episode_frames
                );
            }
            ExitCode::SUCCESS
        }
        Command::Operators { name } => operators(name.as_deref()),
        Command::Bench(BenchCommand::Transport {
            sizes,
            repeat,
            cases,
            camera_frames,
            json,
        }) => {
            if let Some(bad) = cases
                .iter()
                .find(|c| !["sizes", "pool", "camera"].contains(&c.as_str()))
            {
                eprintln!("error: unknown case `{bad}` in --cases (sizes, pool, camera)");
                return ExitCode::from(2);
            }
            let has = |c: &str| cases.iter().any(|x| x == c);
            let exe = match std::env::current_exe() {
                Ok(e) => e,
                Err(e) => {
                    eprintln!("error: cannot find the psi executable: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let plan = psi_zenoh::bench::TransportPlan {
                sizes: if has("sizes") { sizes } else { Vec::new() },
                repeat,
                pool: has("pool"),
                camera_frames: if has("camera") { camera_frames } else { 0 },
                ..Default::default()
            };
            eprintln!("benchmarking on 127.0.0.1 (separate processes; about a minute per repeat)…");
            match psi_zenoh::bench::run(&exe, &plan) {
                Ok((rows, pool, camera)) if json => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(
                            &serde_json::json!({"transport": rows, "pool": pool, "camera": camera})
                        )
                        .unwrap_or_default()
                    );
                    ExitCode::SUCCESS
                }
                Ok((rows, pool, camera)) => {
                    println!(
                        "zenoh transport, two processes on loopback, beside raw zenoh (same run; medians of {repeat})",
                        repeat = plan.repeat.max(1)
                    );
                    println!(
                        "throughput: back to back (raw: counted in zenoh's callback; raw+thread: taken on an application"
                    );
                    println!(
                        "thread from zenoh's FIFO channel); ratios are psi / raw; p50: paced (1 ms apart; 10 ms over 128 KiB),\nraw in zenoh's callback, +thread on an application thread\n"
                    );
                    print!(
                        "{}",
                        psi_zenoh::bench::tables(&rows, &pool, camera.as_ref())
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: benchmark failed: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bench(BenchCommand::ZenohRaw {
            role,
            endpoint,
            size,
            count,
            interval_us,
            out,
            channel,
        }) => {
            use psi_zenoh::bench::{raw_publisher, raw_subscriber};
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
        Command::Bench(BenchCommand::Dataflow {
            sizes,
            count,
            latency_count,
            interval_us,
            spin_us,
            json,
        }) => {
            let plan = bench::BenchPlan {
                sizes,
                throughput_count: count,
                latency_count,
                latency_interval_us: interval_us,
                spin: Duration::from_micros(spin_us),
            };
            match bench::run(&plan) {
                Ok(rows) if json => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&rows).unwrap_or_default()
                    );
                    ExitCode::SUCCESS
                }
                Ok(rows) => {
                    println!(
                        "dataflow benchmark: two operators, in-process transport, queue 64 (block)"
                    );
                    println!(
                        "throughput: {count} messages back to back; latency: {latency_count} messages every {interval_us} µs\n"
                    );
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
fn load(path: &std::path::Path, set: &[Override]) -> Result<Graph, ExitCode> {
    match Graph::load_with(path, &registry(), set) {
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

fn check(path: &std::path::Path, set: &[Override], json: bool) -> ExitCode {
    let g = match load(path, set) {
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
                    "pool": n.pool,
                    "ordered": n.ordered,
                    "config": n.config_value.deserialize::<serde_json::Value>().ok(),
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

/// Wire a `record.mcap` node into `graph` reading every stream that `args` selects.
fn add_recorder(
    graph: &mut Graph,
    registry: &Registry,
    args: &RecordArgs,
    machine: Option<&str>,
) -> Result<(), String> {
    let Some(path) = &args.record else {
        return Ok(());
    };
    let filter = psi_record::TopicFilter::new(&args.record_topics).map_err(|e| e.to_string())?;
    let mut from = Vec::new();
    for n in &graph.nodes {
        for o in &n.outputs {
            let key = psi_dataflow::StreamKey {
                graph: graph.name.clone(),
                node: n.id.clone(),
                output: o.name.into(),
            }
            .key_expr(&graph.zenoh.namespace);
            if filter.matches(&key, Some(&format!("{}/{}", n.id, o.name))) {
                from.push((n.id.clone(), o.name.to_string()));
            }
        }
    }
    if from.is_empty() {
        return Err(format!(
            "--record: no stream of graph `{}` matches {}",
            graph.name,
            args.record_topics.join(", ")
        ));
    }
    let mut config = serde_json::json!({ "path": path });
    if let Some(c) = args.compression {
        config["compression"] = serde_json::json!(c);
    }
    if let Some(c) = args.chunk_size {
        config["chunk_size"] = serde_json::json!(c);
    }
    let id = (0..)
        .map(|i| {
            if i == 0 {
                "record".to_string()
            } else {
                format!("record-{i}")
            }
        })
        .find(|id| graph.node(id).is_none())
        .unwrap_or_default();
    graph
        .add_node(
            registry,
            psi_dataflow::NewNode {
                id,
                operator: "record.mcap".into(),
                machine: machine.map(str::to_string),
                config_yaml: config.to_string(),
                inputs: vec![("in".into(), from)],
                queue: 64,
            },
        )
        .map_err(|e| e.to_string())
}

#[allow(clippy::too_many_arguments)]
fn replay(
    plan: psi_record::ReplayPlan,
    graph: &std::path::Path,
    set: &[Override],
    machine: Option<String>,
    overrides: ZenohOverrides,
    record: &RecordArgs,
    json: bool,
    quiet: bool,
) -> ExitCode {
    let g = match load(graph, set) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let applied = match plan.apply(g) {
        Ok(a) => a,
        Err(e @ psi_record::RecordError::NotMcap { .. }) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if !quiet {
        tracing::info!(
            replayed = applied.replaced.join(", "),
            dropped = if applied.dropped.is_empty() {
                "none".to_string()
            } else {
                applied.dropped.join(", ")
            },
            "replaying {}",
            plan.path.display()
        );
    }
    let options = RunOptions {
        machine,
        replace: applied.replace,
        ..RunOptions::default()
    };
    run(applied.graph, options, overrides, record, json, quiet)
}

fn replay_to_zenoh(
    plan: psi_record::ReplayPlan,
    overrides: ZenohOverrides,
    wait: f64,
    json: bool,
) -> ExitCode {
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) =
        ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst))
    {
        tracing::warn!("Ctrl-C will not stop the replay cleanly: {e}");
    }
    tracing::info!(
        "publishing {} on zenoh once every stream has a subscriber",
        plan.path.display()
    );
    let wait = Duration::from_secs_f64(if wait > 0.0 && wait.is_finite() {
        wait
    } else {
        30.0
    });
    match plan.to_zenoh(
        &psi_dataflow::graph::ZenohSettings::default(),
        &overrides,
        wait,
        &stop,
    ) {
        Ok(published) => {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&published).unwrap_or_default()
                );
            } else {
                for (key, n) in &published.streams {
                    eprintln!("{n:>9} messages on {key}");
                }
            }
            ExitCode::SUCCESS
        }
        Err(e @ psi_record::RecordError::NotMcap { .. }) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn inspect(file: &std::path::Path, json: bool) -> ExitCode {
    match psi_record::inspect(file) {
        Ok(i) => {
            if json {
                println!("{}", serde_json::to_string_pretty(&i).unwrap_or_default());
            } else {
                print!("{}", i.table());
            }
            if i.cut_short {
                eprintln!(
                    "warning: {} was cut short ({}); recovered {} messages in {} complete chunks",
                    file.display(),
                    i.cut_reason.as_deref().unwrap_or("?"),
                    i.messages,
                    i.chunks
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn bench_record(frames: usize, dir: Option<PathBuf>, json: bool) -> ExitCode {
    let dir = dir
        .unwrap_or_else(std::env::temp_dir)
        .join(format!("psi-bench-record-{}", std::process::id()));
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("error: cannot create {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    let (messages, streams) = psi_msgs::sensor::synthetic_rgbd(frames, 640, 480);
    eprintln!(
        "recording {frames} RGB-D frame pairs (640×480) per setting in {}…",
        dir.display()
    );
    let r = psi_record::bench::run(&messages, &streams, 2, 30.0, &dir, 3);
    let _ = std::fs::remove_dir_all(&dir);
    match r {
        Ok(b) if json => {
            println!("{}", serde_json::to_string_pretty(&b).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Ok(b) => {
            print!("{}", b.table());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: benchmark failed: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(
    mut graph: Graph,
    mut options: RunOptions,
    overrides: ZenohOverrides,
    record: &RecordArgs,
    json: bool,
    quiet: bool,
) -> ExitCode {
    let registry = registry();
    let machine = options.machine.clone();
    if let Err(e) = add_recorder(&mut graph, &registry, record, machine.as_deref()) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    if let Some(m) = machine.as_deref()
        && !graph
            .nodes
            .iter()
            .any(|n| psi_dataflow::runtime::placed_on(n, Some(m)))
    {
        let mut machines: Vec<&str> = graph
            .nodes
            .iter()
            .map(|n| n.machine.as_deref().unwrap_or("default"))
            .collect();
        machines.sort();
        machines.dedup();
        eprintln!(
            "error: no node of graph `{}` is placed on machine `{m}`; its machines: {}",
            graph.name,
            machines.join(", ")
        );
        return ExitCode::from(2);
    }
    let transport: Arc<dyn Transport> = match graph.transport {
        TransportKind::Inproc => Arc::new(InProc::new()),
        TransportKind::Zenoh => {
            match ZenohTransport::open(&graph, machine.as_deref(), &overrides) {
                Ok(t) => Arc::new(t),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
    };
    if !quiet && graph.transport == TransportKind::Zenoh {
        tracing::info!(
            machine = machine.as_deref().unwrap_or("(all nodes)"),
            "waiting for the graph's other machines"
        );
    }
    // How long idle consumers spin before sleeping (µs); see `RunOptions::spin`.
    if let Some(us) = std::env::var("PSI_SPIN_US")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        options.spin = Some(Duration::from_micros(us));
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
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).unwrap_or_default()
                );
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
            for p in snapshot
                .iter()
                .filter(|p| !p.finished && (p.done > 0 || p.total > 0))
            {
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
                    println!(
                        "  input  {:<12} {:<28} {}{}",
                        p.name,
                        p.schema.unwrap_or("any"),
                        p.doc,
                        if p.optional { " (optional)" } else { "" }
                    );
                }
                for p in &op.outputs {
                    println!(
                        "  output {:<12} {:<28} {}",
                        p.name,
                        p.schema.unwrap_or("any"),
                        p.doc
                    );
                }
                let keys = op.config_keys();
                if keys.is_empty() {
                    println!("  config: none");
                }
                for k in keys {
                    let default = match (&k.default, k.required) {
                        (_, true) => "(required)".to_string(),
                        (Some(d), _) => format!("= {d}"),
                        (None, _) => String::new(),
                    };
                    println!(
                        "  config {:<16} {:<24} {:<16} {}",
                        k.name, k.ty, default, k.doc
                    );
                }
                ExitCode::SUCCESS
            }
            None => {
                eprintln!(
                    "error: unknown operator `{name}`{}",
                    r.closest(name)
                        .map(|c| format!("; did you mean `{c}`?"))
                        .unwrap_or_default()
                );
                ExitCode::from(2)
            }
        },
    }
}
