//! Helpers shared by the end-to-end tests: free loopback ports, bounded waits on the `psi`
//! processes a test starts (killed by pid if they overstay).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Output};
use std::time::{Duration, Instant};

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Wait at most `limit` for `child`; one still running then is killed (it is ours) and its
/// output returned with a failed status.
pub fn finish(mut child: Child, limit: Duration) -> Output {
    let t = Instant::now();
    while t.elapsed() < limit {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().unwrap()
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Multi-process tests of one file take turns: on a 2-core machine, several runs of three or
/// four processes at once would only measure the scheduler.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}

/// `--set` overrides that make configs/laptop.yaml (or configs/lab.yaml, node for node the
/// same) a tenth of its size, writing its report to `out`, with `seed` for the demonstrations
/// (and the policies' initial weights).
pub fn small_laptop(out: &Path, seed: u64) -> Vec<String> {
    let out = out.display();
    let mut set = vec![
        // 320×240 frames: a quarter of the rendering and tracking.
        "capture.config.episodes=6".to_string(),
        format!("capture.config.seed={seed}"),
        "capture.config.width=320".into(),
        "capture.config.height=240".into(),
        "icp.config.min_points=60".into(),
        "model.config.min_points=60".into(),
        // The variants' episodes: the 2 test seeds (4 and 5 after 6 episodes), small.
        "model-objects.config.min_points=60".into(),
        "model-camera.config.min_points=60".into(),
        "clips.config.episodes=4".into(),
        format!("report.config.out={out}"),
        format!("pretrain.config.out={out}/policies"),
        format!("train.config.out={out}/policies"),
        "evaluate.config.validation=1".into(),
        "evaluate.config.test=2".into(),
        "evaluate.config.scaling.demos=[1, 2]".into(),
        "evaluate.config.training.width=32".into(),
        "evaluate.config.training.height=24".into(),
        "evaluate.config.training.channels=8".into(),
        "evaluate.config.training.epochs_scale=0.02".into(),
        format!("evaluate.config.training.seed={seed}"),
        // The pretrained network is the task policies' (width, height, channels, seed).
        "pretrain-job.config.width=32".into(),
        "pretrain-job.config.height=24".into(),
        "pretrain-job.config.channels=8".into(),
        format!("pretrain-job.config.seed={seed}"),
        "pretrain-job.config.epochs_scale=0.02".into(),
    ];
    for variant in ["capture-objects", "capture-camera"] {
        set.extend([
            format!("{variant}.config.episodes=2"),
            format!("{variant}.config.seed={}", seed + 4),
            format!("{variant}.config.width=320"),
            format!("{variant}.config.height=240"),
        ]);
    }
    for data in ["icp", "model", "panda", "gen3", "ur5e", "oracle", "clips"] {
        set.push(format!(
            "data-{data}.config.path={out}/datasets/{data}.safetensors"
        ));
    }
    set.into_iter()
        .flat_map(|s| ["--set".to_string(), s])
        .collect()
}

/// A Python that can `import` every module of `modules` (comma-separated), or `None` (the test
/// then skips, saying so and what to install: `pip`). `PSI_PYTHON` names it (`python3`
/// otherwise); with `PSI_REQUIRE_INTEROP` set, as `.ci/run` sets it, a missing module fails the
/// test instead of skipping it.
pub fn python_with(modules: &str, pip: &str) -> Option<String> {
    let py = std::env::var("PSI_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    assert!(
        std::env::var_os("PSI_REQUIRE_INTEROP").is_none(),
        "PSI_REQUIRE_INTEROP is set but `{py}` cannot import {modules} (pip install {pip})"
    );
    eprintln!("skipping: `{py}` cannot import {modules} (pip install {pip}, or run .ci/run)");
    None
}

/// A Python with `eclipse-zenoh` (see [`python_with`]).
pub fn python_zenoh() -> Option<String> {
    python_with("zenoh", "eclipse-zenoh==1.10.2")
}

fn sh(args: &[&str]) -> Result<(), String> {
    let o = std::process::Command::new(args[0])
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

/// Why network namespaces cannot be made here (not root, no usable `ip netns`), if so. With
/// `PSI_REQUIRE_NETNS=1` (CI, which runs as root) there is no reason to skip: the test fails
/// with it instead.
pub fn netns_skip_reason() -> Option<String> {
    let why = netns_unavailable();
    if let Some(why) = &why
        && std::env::var_os("PSI_REQUIRE_NETNS").is_some_and(|v| v == "1")
    {
        panic!("PSI_REQUIRE_NETNS=1, but network namespaces cannot be used here: {why}");
    }
    why
}

fn netns_unavailable() -> Option<String> {
    let uid = std::process::Command::new("id")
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

/// Hosts on a virtual network: one network namespace per host, each with a veth cable to a
/// bridge in a hub namespace, on a /24 of its own. Made by [`Lan::new`] (root and `ip netns`
/// needed), removed on drop with their links.
pub struct Lan {
    id: u32,
    tag: String,
    hosts: Vec<String>,
    subnet: String,
    names: Vec<String>,
}

impl Lan {
    /// `hosts` (short names, ≤ 4 characters), distinguished from other tests' by `tag` (one
    /// character).
    pub fn new(tag: &str, hosts: &[&str]) -> Result<Lan, String> {
        let id = std::process::id() % 10000;
        let mut lan = Lan {
            id,
            tag: tag.to_string(),
            hosts: hosts.iter().map(|h| h.to_string()).collect(),
            subnet: format!("10.{}.{}", 200 + id % 50, (id + tag.len() as u32 * 7) % 250),
            names: Vec::new(),
        };
        let hub = lan.ns("hub");
        sh(&["ip", "netns", "add", &hub])?;
        lan.names.push(hub.clone());
        sh(&[
            "ip", "netns", "exec", &hub, "ip", "link", "add", "br0", "type", "bridge",
        ])?;
        sh(&[
            "ip", "netns", "exec", &hub, "ip", "link", "set", "br0", "up",
        ])?;
        for (i, h) in hosts.iter().enumerate() {
            let name = lan.ns(h);
            sh(&["ip", "netns", "add", &name])?;
            lan.names.push(name.clone());
            let (host_end, hub_end) = (lan.host_end(h), lan.hub_end(h));
            sh(&[
                "ip", "link", "add", &host_end, "type", "veth", "peer", "name", &hub_end,
            ])?;
            sh(&["ip", "link", "set", &host_end, "netns", &name])?;
            sh(&["ip", "link", "set", &hub_end, "netns", &hub])?;
            sh(&[
                "ip", "netns", "exec", &hub, "ip", "link", "set", &hub_end, "master", "br0",
            ])?;
            sh(&[
                "ip", "netns", "exec", &hub, "ip", "link", "set", &hub_end, "up",
            ])?;
            let addr = format!("{}.{}/24", lan.subnet, i + 1);
            sh(&[
                "ip", "netns", "exec", &name, "ip", "addr", "add", &addr, "dev", &host_end,
            ])?;
            sh(&[
                "ip", "netns", "exec", &name, "ip", "link", "set", &host_end, "up",
            ])?;
            sh(&[
                "ip", "netns", "exec", &name, "ip", "link", "set", "lo", "up",
            ])?;
        }
        Ok(lan)
    }

    fn ns(&self, host: &str) -> String {
        format!("psi{}{}{host}", self.id, self.tag)
    }

    fn host_end(&self, host: &str) -> String {
        format!("h{}{}{host}", self.id, self.tag)
    }

    fn hub_end(&self, host: &str) -> String {
        format!("s{}{}{host}", self.id, self.tag)
    }

    /// `host`'s address.
    pub fn addr(&self, host: &str) -> String {
        let i = self
            .hosts
            .iter()
            .position(|h| h == host)
            .expect("a host of this LAN");
        format!("{}.{}", self.subnet, i + 1)
    }

    /// `program` to run inside `host`'s namespace.
    pub fn command(&self, host: &str, program: &str) -> std::process::Command {
        let mut c = std::process::Command::new("ip");
        c.args(["netns", "exec", &self.ns(host), program]);
        c
    }

    /// Unplug `host`'s cable at the bridge.
    pub fn unplug(&self, host: &str) -> Result<(), String> {
        sh(&[
            "ip",
            "netns",
            "exec",
            &self.ns("hub"),
            "ip",
            "link",
            "set",
            &self.hub_end(host),
            "down",
        ])
    }
}

impl Drop for Lan {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = sh(&["ip", "netns", "del", n]);
        }
    }
}

/// The `simulate/labels` message bodies a recording holds, sorted (an unordered pool's
/// outputs come in any order).
#[allow(dead_code)]
pub fn recorded_labels(path: &Path) -> Vec<Vec<u8>> {
    let mut r = psi_record::Reader::open(path).unwrap_or_else(|e| panic!("{e}"));
    let mut out = Vec::new();
    while let Some(m) = r.next_message().unwrap() {
        if m.channel.stream.as_deref() == Some("simulate/labels") {
            out.push(m.data.to_vec());
        }
    }
    out.sort();
    out
}

/// A zenoh config file `dir/name` with user/password authentication as `user`:`password`,
/// checked against the dictionary `dict` (`user:password` lines).
#[allow(dead_code)]
pub fn usrpwd_config(dir: &Path, name: &str, dict: &Path, user: &str, password: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!(r#"{{ transport: {{ auth: {{ usrpwd: {{ user: "{user}", password: "{password}", dictionary_file: "{}" }} }} }} }}"#, dict.display()),
    )
    .unwrap();
    p
}

/// Every episode in the recording, assembled; and the ground-truth messages.
pub fn assemble(
    rec: &Path,
) -> (
    Vec<psi_capture::assemble::Episode>,
    Vec<psi_msgs::GroundTruth>,
) {
    use psi_capture::assemble::EpisodeAssembler;
    use psi_dataflow::{Header, Message};
    let mut reader = psi_record::Reader::open(rec).unwrap();
    let mut assembler = EpisodeAssembler::new();
    let (mut episodes, mut truth) = (Vec::new(), Vec::new());
    while let Some(m) = reader.next_message().unwrap() {
        let c = &m.channel;
        let msg = Message {
            header: Header {
                stream: c.stream.clone().unwrap_or_default().into(),
                seq: m.sequence as u64,
                timestamp_ns: m.log_time,
                schema: c.schema_name().into(),
                encoding: c.message_encoding.clone().into(),
            },
            body: m.data.clone(),
        };
        if c.schema_name() == "psi.msgs.GroundTruth" {
            truth.push(<psi_msgs::GroundTruth as psi_msgs::Payload>::decode(&m.data).unwrap());
        }
        episodes.extend(assembler.push(&msg).unwrap());
    }
    assert!(
        assembler.incomplete().is_empty(),
        "{:?}",
        assembler.incomplete()
    );
    episodes.sort_by_key(|e| e.info.episode);
    (episodes, truth)
}

/// A command that runs `program` as on another x86-64 CPU (`tests/common/other_cpu.sh`: an
/// emulated AMD EPYC without AVX-512, with another L1d), or why it cannot here (not an x86-64
/// Linux host, not root, no `qemu-x86_64` or `unshare`). With `PSI_REQUIRE_OTHER_CPU=1` (CI,
/// which installs qemu-user and runs as root) there is no reason to skip: the test fails
/// instead.
pub fn on_other_cpu(program: &Path) -> Result<std::process::Command, String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/common/other_cpu.sh");
    // Probed once per test process: the emulated CPU runs a program that only exits.
    static PROBE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let probe = PROBE.get_or_init(|| {
        if !cfg!(all(target_arch = "x86_64", target_os = "linux")) {
            return Err("not an x86-64 Linux host".into());
        }
        sh(&["sh", script.to_str().unwrap(), "/bin/true"])
    });
    match probe.clone() {
        Ok(()) => {
            let mut cmd = std::process::Command::new("sh");
            cmd.arg(&script).arg(program);
            Ok(cmd)
        }
        Err(why) => {
            if std::env::var_os("PSI_REQUIRE_OTHER_CPU").is_some_and(|v| v == "1") {
                panic!("PSI_REQUIRE_OTHER_CPU=1, but no other CPU can be emulated here: {why}");
            }
            Err(why)
        }
    }
}
