//! Graph files: parsing, validation, and the resolved graph the runtime runs.
//!
//! ```yaml
//! name: psi-laptop
//! transport: inproc                 # inproc (default) | zenoh
//! zenoh:                            # read when transport: zenoh
//!   namespace: psi/lab1             # every key expression starts with it
//!   listen: [tcp/127.0.0.1:7447]
//!   connect: []
//! nodes:
//!   - id: demos
//!     operator: demo.tracks         # a registered operator (`psi operators` lists them)
//!     machine: capture-host         # where it runs when the graph is split over machines
//!     config: {episodes: 8, seed: 7}
//!     outputs: [tracks]             # optional: defaults to every output of the operator
//!   - id: smooth
//!     operator: demo.smooth
//!     workers: 2                    # a work pool: messages go to whichever worker is free
//!     ordered: true                 # pool results in input order (default: completion order)
//!     pool: true                    # a work pool even with workers: 1 (implied by workers > 1)
//!     lease_s: 60                   # distributed pools: a job not done by then is re-issued
//!     inputs:
//!       tracks: demos/tracks        # short form: <node>/<output>
//!   - id: report
//!     operator: demo.report
//!     inputs:
//!       raw: {from: demos/tracks, queue: 4, overflow: drop-oldest}   # long form
//!       smoothed: [smooth/tracks]   # a list: several upstreams feed one input (fan-in)
//! ```
//!
//! Validation runs before anything starts and reports every problem at once, each located:
//! YAML syntax, unknown or mistyped fields, duplicate or malformed ids, unknown operators,
//! invalid operator config, inputs wired to nodes or outputs that do not exist, message-type
//! mismatches, unwired inputs, and cycles. Cycles are rejected: every stream must end, and a
//! cycle would have no first producer to end it.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use serde::de::IgnoredAny;
use serde::{Deserialize, Serialize};

use crate::diag::{GraphErrors, Problem};
use crate::operator::{PortSpec, Shape};
use crate::overrides::Override;
use crate::queue::Overflow;
use crate::registry::{ConfigError, ParsedConfig, Registry, closest};
use crate::yaml::{Kind, Loc, Value};

/// Default capacity of an input queue, in messages.
pub const DEFAULT_QUEUE: usize = 16;

/// How the streams of a graph travel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// Channels inside one process.
    #[default]
    Inproc,
    /// zenoh key expressions, between processes and machines.
    Zenoh,
}

/// zenoh peer mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    #[default]
    Peer,
    Client,
}

/// The graph's `zenoh:` section. Multicast scouting is never used: peers meet only through
/// these explicit endpoints (or those given on the command line).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSettings {
    #[serde(default = "default_namespace")]
    pub namespace: String,
    #[serde(default)]
    pub mode: ZenohMode,
    #[serde(default)]
    pub listen: Vec<String>,
    #[serde(default)]
    pub connect: Vec<String>,
    /// A zenoh config file (JSON5) for TLS, authentication and the like.
    #[serde(default)]
    pub config: Option<String>,
    /// Seconds to wait for the other machines of the graph before giving up.
    #[serde(default = "default_peer_timeout")]
    pub peer_timeout_s: f64,
    /// Let peers learn each other's endpoints over their existing links (never multicast).
    #[serde(default)]
    pub gossip: bool,
}

fn default_namespace() -> String {
    "psi".into()
}

/// The longest `peer_timeout_s` and `lease_s`, seconds (a day): longer is a typo, and
/// beyond ~10^19 s a duration does not exist.
pub const MAX_WAIT_S: f64 = 86_400.0;
/// The longest input queue, messages.
pub const MAX_QUEUE: usize = 65_536;

/// A number as a user wrote it, short: `1e300`, not 301 digits.
fn short(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e9 {
        v.to_string()
    } else {
        format!("{v:e}")
    }
}

fn default_peer_timeout() -> f64 {
    30.0
}

impl Default for ZenohSettings {
    fn default() -> Self {
        ZenohSettings {
            namespace: default_namespace(),
            mode: ZenohMode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            config: None,
            peer_timeout_s: default_peer_timeout(),
            gossip: false,
        }
    }
}

/// `<node>/<output>`, as an input names its upstream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StreamRef {
    pub node: String,
    pub output: String,
    pub loc: Loc,
}

/// A wired input of a node.
#[derive(Clone, Debug)]
pub struct InputDef {
    pub name: String,
    pub from: Vec<StreamRef>,
    pub queue: usize,
    pub overflow: Overflow,
    /// The schema the operator expects (`None`: any).
    pub schema: Option<&'static str>,
    pub loc: Loc,
}

/// An output of a node.
#[derive(Clone, Debug)]
pub struct OutputDef {
    pub name: &'static str,
    pub schema: &'static str,
    pub encoding: &'static str,
    pub schema_def: fn() -> crate::message::SchemaDef,
}

impl OutputDef {
    fn of(p: &PortSpec) -> OutputDef {
        OutputDef {
            name: p.name,
            schema: p.schema.unwrap_or(""),
            encoding: p.encoding,
            schema_def: p.schema_def,
        }
    }
}

/// A validated node.
#[derive(Clone)]
pub struct NodeDef {
    pub id: String,
    pub operator: &'static str,
    pub shape: Shape,
    pub machine: Option<String>,
    pub workers: usize,
    /// A work pool emits its results in the order of its input (not of completion).
    pub ordered: bool,
    /// A work pool even with one worker per process (`workers > 1` implies it): over zenoh,
    /// every process of its machine takes jobs from one shared, leased queue.
    pub pool: bool,
    /// How long a worker of a distributed pool may hold a job before it is handed to another.
    pub lease: std::time::Duration,
    pub inputs: Vec<InputDef>,
    pub outputs: Vec<OutputDef>,
    /// The node's `config` as written (an empty mapping when absent).
    pub config_value: Value,
    pub(crate) config: ParsedConfig,
    pub loc: Loc,
}

impl NodeDef {
    pub fn output(&self, name: &str) -> Option<&OutputDef> {
        self.outputs.iter().find(|o| o.name == name)
    }
}

/// A validated graph.
#[derive(Clone)]
pub struct Graph {
    pub name: String,
    pub file: String,
    pub transport: TransportKind,
    pub zenoh: ZenohSettings,
    /// In file order.
    pub nodes: Vec<NodeDef>,
}

/// A graph file that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("cannot read graph file `{path}`: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(GraphErrors),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHead {
    name: String,
    #[serde(default)]
    transport: TransportKind,
    #[serde(default)]
    zenoh: Option<ZenohSettings>,
    #[serde(default)]
    #[allow(dead_code)]
    nodes: IgnoredAny,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    id: String,
    operator: String,
    #[serde(default)]
    machine: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    config: IgnoredAny,
    #[serde(default)]
    #[allow(dead_code)]
    inputs: IgnoredAny,
    #[serde(default)]
    outputs: Option<Vec<String>>,
    #[serde(default)]
    workers: Option<i64>,
    #[serde(default)]
    ordered: bool,
    #[serde(default)]
    pool: bool,
    #[serde(default)]
    lease_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLongInput {
    #[allow(dead_code)]
    from: IgnoredAny,
    #[serde(default)]
    queue: Option<i64>,
    #[serde(default)]
    overflow: Overflow,
}

impl Graph {
    /// Read and validate a graph file.
    pub fn load(path: &Path, registry: &Registry) -> Result<Graph, LoadError> {
        let source = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Graph::parse(&source, &path.display().to_string(), registry).map_err(LoadError::Invalid)
    }

    /// Read a graph file, apply `overrides` (`--set path=value`, see [`crate::overrides`]),
    /// and validate the result.
    pub fn load_with(
        path: &Path,
        registry: &Registry,
        overrides: &[Override],
    ) -> Result<Graph, LoadError> {
        let source = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Graph::parse_with(&source, &path.display().to_string(), registry, overrides)
            .map_err(LoadError::Invalid)
    }

    /// Validate graph text; `file` names it in diagnostics.
    pub fn parse(source: &str, file: &str, registry: &Registry) -> Result<Graph, GraphErrors> {
        Graph::parse_with(source, file, registry, &[])
    }

    /// [`Graph::parse`] with `overrides` applied before validation.
    pub fn parse_with(
        source: &str,
        file: &str,
        registry: &Registry,
        overrides: &[Override],
    ) -> Result<Graph, GraphErrors> {
        let mut v = Validator {
            problems: Vec::new(),
            broken: Vec::new(),
            base: psi_operator::paths::base_of(Path::new(file)),
        };
        let graph = v.graph(source, registry, overrides);
        match graph {
            Some(g) if v.problems.is_empty() => Ok(g.with_file(file)),
            _ => {
                let mut problems = v.problems;
                problems.sort_by_key(|p| p.loc.map(|l| (l.line, l.column)));
                Err(GraphErrors {
                    file: file.to_string(),
                    source: source.into(),
                    problems,
                    overrides: overrides.iter().map(|o| o.text.clone()).collect(),
                })
            }
        }
    }

    pub fn node(&self, id: &str) -> Option<&NodeDef> {
        self.nodes.iter().find(|n| n.id == id)
    }

    /// Nodes that read `node/output`, with the input name.
    pub fn consumers<'a>(
        &'a self,
        node: &'a str,
        output: &'a str,
    ) -> impl Iterator<Item = (&'a NodeDef, &'a InputDef)> {
        self.nodes.iter().flat_map(move |n| {
            n.inputs
                .iter()
                .filter(move |i| i.from.iter().any(|r| r.node == node && r.output == output))
                .map(move |i| (n, i))
        })
    }

    /// The resolved graph as text: what `psi check` prints.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "graph `{}` ({}): {} nodes, transport {:?}",
            self.name,
            self.file,
            self.nodes.len(),
            self.transport
        );
        if self.transport == TransportKind::Zenoh {
            let z = &self.zenoh;
            let _ = writeln!(
                s,
                "  zenoh: namespace {}, mode {:?}, listen [{}], connect [{}], multicast scouting off",
                z.namespace,
                z.mode,
                z.listen.join(", "),
                z.connect.join(", ")
            );
        }
        for n in &self.nodes {
            let _ = writeln!(
                s,
                "  {} = {}{}{}",
                n.id,
                n.operator,
                n.machine
                    .as_ref()
                    .map(|m| format!(" on {m}"))
                    .unwrap_or_default(),
                if n.workers > 1 {
                    format!(" ×{} workers", n.workers)
                } else {
                    String::new()
                }
            );
            for i in &n.inputs {
                let from: Vec<String> = i
                    .from
                    .iter()
                    .map(|r| format!("{}/{}", r.node, r.output))
                    .collect();
                let _ = writeln!(
                    s,
                    "    in  {} <- {} [{}, queue {}, {}]",
                    i.name,
                    from.join(" + "),
                    i.schema.unwrap_or("any"),
                    i.queue,
                    i.overflow
                );
            }
            for o in &n.outputs {
                let readers: Vec<String> = self
                    .consumers(&n.id, o.name)
                    .map(|(c, i)| format!("{}.{}", c.id, i.name))
                    .collect();
                let _ = writeln!(
                    s,
                    "    out {} [{}] -> {}",
                    o.name,
                    o.schema,
                    if readers.is_empty() {
                        "(unread)".to_string()
                    } else {
                        readers.join(", ")
                    }
                );
            }
        }
        s
    }

    /// Graphviz DOT: nodes as boxes (grouped by machine), streams as labelled edges.
    pub fn to_dot(&self) -> String {
        let mut s = format!(
            "digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box, style=rounded];\n",
            self.name
        );
        let mut by_machine: BTreeMap<Option<&str>, Vec<&NodeDef>> = BTreeMap::new();
        for n in &self.nodes {
            by_machine.entry(n.machine.as_deref()).or_default().push(n);
        }
        for (i, (machine, nodes)) in by_machine.iter().enumerate() {
            let indent = if machine.is_some() { "    " } else { "  " };
            if let Some(m) = machine {
                let _ = writeln!(s, "  subgraph cluster_{i} {{\n    label=\"{m}\";");
            }
            for n in nodes {
                let workers = if n.workers > 1 {
                    format!("\\n×{} workers", n.workers)
                } else {
                    String::new()
                };
                let _ = writeln!(
                    s,
                    "{indent}\"{}\" [label=\"{}\\n{}{}\"];",
                    n.id, n.id, n.operator, workers
                );
            }
            if machine.is_some() {
                s.push_str("  }\n");
            }
        }
        // One edge per pair of nodes, labelled with every stream it carries: a node that
        // reads five streams of one producer gets one arrow, not five.
        let mut edges: BTreeMap<(&str, &str), (Vec<String>, bool)> = BTreeMap::new();
        for n in &self.nodes {
            for i in &n.inputs {
                for r in &i.from {
                    let e = edges.entry((r.node.as_str(), n.id.as_str())).or_default();
                    e.0.push(if r.output == i.name {
                        r.output.clone()
                    } else {
                        format!("{} → {}", r.output, i.name)
                    });
                    e.1 |= i.overflow == Overflow::DropOldest;
                }
            }
        }
        for ((from, to), (labels, dashed)) in edges {
            let style = if dashed { ", style=dashed" } else { "" };
            let _ = writeln!(
                s,
                "  \"{from}\" -> \"{to}\" [label=\"{}\"{style}];",
                labels.join("\\n")
            );
        }
        s.push_str("}\n");
        s
    }

    /// A Mermaid flowchart of the same.
    pub fn to_mermaid(&self) -> String {
        let mut s = String::from("flowchart LR\n");
        let id = |n: &str| n.replace('-', "_");
        for n in &self.nodes {
            let _ = writeln!(
                s,
                "  {}[\"{}<br/><small>{}</small>\"]",
                id(&n.id),
                n.id,
                n.operator
            );
        }
        for n in &self.nodes {
            for i in &n.inputs {
                for r in &i.from {
                    let arrow = if i.overflow == Overflow::DropOldest {
                        "-.->"
                    } else {
                        "-->"
                    };
                    let _ = writeln!(
                        s,
                        "  {} {arrow}|{} → {}| {}",
                        id(&r.node),
                        r.output,
                        i.name,
                        id(&n.id)
                    );
                }
            }
        }
        s
    }
}

/// Ids and output names become zenoh key-expression segments and MCAP topics.
fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

struct Validator {
    problems: Vec<Problem>,
    /// Ids of nodes too broken to resolve.
    broken: Vec<String>,
    /// The folder relative paths in configs resolve against (the graph file's).
    base: Option<std::path::PathBuf>,
}

impl Validator {
    fn push(&mut self, p: Problem) {
        self.problems.push(p);
    }

    fn de_problem(&mut self, e: crate::yaml::DeError, fallback: Loc, label: &str) {
        let help = unknown_field_hint(&e.message);
        let mut p = Problem::at(e.loc.unwrap_or(fallback), e.message, label);
        if let Some(h) = help {
            p = p.help(h);
        }
        self.push(p);
    }

    fn graph(
        &mut self,
        source: &str,
        registry: &Registry,
        overrides: &[Override],
    ) -> Option<Graph> {
        let mut root = match Value::parse(source) {
            Ok(v) => v,
            Err(e) => {
                let text = e.to_string();
                let first = text
                    .lines()
                    .next()
                    .unwrap_or("invalid YAML")
                    .trim_start_matches("error: ");
                // "line 7 column 7: while parsing …"
                let (pos, message) = match first.split_once(": ") {
                    Some((pre, rest)) if pre.starts_with("line ") => (Some(pre), rest.to_string()),
                    _ => (None, first.to_string()),
                };
                let from_text = pos.and_then(|p| {
                    let mut it = p.split_whitespace();
                    let line: u32 = it.nth(1)?.parse().ok()?;
                    let column: u32 = it.nth(1)?.parse().ok()?;
                    Some(Loc {
                        line,
                        column,
                        offset: offset_of(source, line, column),
                    })
                });
                // The position in the message is the parser's; prefer it to `location()`,
                // which for some syntax errors points at the start of the document.
                let loc = from_text.or_else(|| {
                    e.location().filter(|l| l.line() > 0).map(|l| Loc {
                        line: l.line() as u32,
                        column: l.column() as u32,
                        offset: l.span().byte_offset().unwrap_or(0) as usize,
                    })
                });
                self.push(Problem {
                    loc,
                    message: format!("YAML syntax error: {message}"),
                    label: "here".into(),
                    help: None,
                });
                return None;
            }
        };
        if !matches!(root.kind, Kind::Map(_)) {
            self.push(Problem::at(
                root.loc,
                "a graph file is a mapping with `name` and `nodes`",
                "expected a mapping",
            ));
            return None;
        }
        for p in crate::overrides::apply(&mut root, overrides) {
            self.push(p);
        }
        let head = match root.deserialize::<RawHead>() {
            Ok(h) => Some(h),
            Err(e) => {
                self.de_problem(e, root.loc, "in the graph header");
                None
            }
        };
        if let Some(h) = &head {
            if !valid_name(&h.name) {
                let loc = root.get("name").map(|v| v.loc).unwrap_or(root.loc);
                self.push(
                    Problem::at(
                        loc,
                        format!("graph name `{}` is not a valid name", h.name),
                        "invalid name",
                    )
                    .help("use letters, digits, `-` and `_`: the name is part of every zenoh key"),
                );
            }
            if let Some(z) = &h.zenoh {
                self.zenoh(z, root.get("zenoh").unwrap_or(&root));
            }
        }

        let nodes = self.nodes(&root, registry);
        self.wiring(&nodes);
        self.cycles(&nodes);
        let head = head?;
        Some(Graph {
            name: head.name,
            file: String::new(),
            transport: head.transport,
            zenoh: head.zenoh.unwrap_or_default(),
            nodes,
        })
    }

    fn zenoh(&mut self, z: &ZenohSettings, at: &Value) {
        let ns_loc = at.get("namespace").map(|v| v.loc).unwrap_or(at.loc);
        if z.namespace.is_empty()
            || z.namespace.starts_with('/')
            || z.namespace.ends_with('/')
            || z.namespace.split('/').any(|seg| !valid_name(seg))
        {
            self.push(
                Problem::at(
                    ns_loc,
                    format!(
                        "zenoh namespace `{}` is not a valid key prefix",
                        z.namespace
                    ),
                    "invalid namespace",
                )
                .help("segments of letters, digits, `-`, `_`, separated by `/`; no wildcards"),
            );
        }
        for (field, list) in [("listen", &z.listen), ("connect", &z.connect)] {
            for (i, ep) in list.iter().enumerate() {
                if let Err(why) = check_endpoint(ep) {
                    let loc = at
                        .get(field)
                        .and_then(|v| v.index(i))
                        .map(|v| v.loc)
                        .unwrap_or(at.loc);
                    self.push(
                        Problem::at(
                            loc,
                            format!("zenoh endpoint `{ep}`: {why}"),
                            "invalid endpoint",
                        )
                        .help("write `<protocol>/<host>:<port>`, e.g. `tcp/127.0.0.1:7447`"),
                    );
                }
            }
        }
        if !(z.peer_timeout_s > 0.0 && z.peer_timeout_s <= MAX_WAIT_S) {
            let loc = at.get("peer_timeout_s").map(|v| v.loc).unwrap_or(at.loc);
            self.push(Problem::at(
                loc,
                format!(
                    "`peer_timeout_s: {}` must be positive and at most {MAX_WAIT_S} (a day)",
                    short(z.peer_timeout_s)
                ),
                "out of range",
            ));
        }
    }

    fn nodes(&mut self, root: &Value, registry: &Registry) -> Vec<NodeDef> {
        let Some(list) = root.get("nodes") else {
            self.push(Problem::at(
                root.loc,
                "the graph has no `nodes`",
                "missing `nodes`",
            ));
            return Vec::new();
        };
        let items = match &list.kind {
            Kind::Seq(items) if !items.is_empty() => items,
            Kind::Seq(_) => {
                self.push(Problem::at(list.loc, "`nodes` is empty", "no nodes"));
                return Vec::new();
            }
            _ => {
                self.push(Problem::at(
                    list.loc,
                    "`nodes` must be a list of nodes",
                    "expected a list",
                ));
                return Vec::new();
            }
        };
        let mut seen: HashMap<String, Loc> = HashMap::new();
        let mut out = Vec::new();
        for item in items {
            // Ids are checked on the raw tree, so a node with other problems still counts for
            // duplicates and as a wiring target (no spurious "unknown node" for it).
            if let Some(id_value) = item.get("id")
                && let Some(id) = id_value.as_str()
            {
                if let Some(first) = seen.get(id) {
                    self.push(
                        Problem::at(
                            id_value.loc,
                            format!("duplicate node id `{id}`"),
                            "defined again here",
                        )
                        .help(format!(
                            "first defined at line {}, column {}; ids must be unique",
                            first.line, first.column
                        )),
                    );
                } else {
                    seen.insert(id.to_string(), id_value.loc);
                }
            }
            match self.node(item, registry) {
                Some(node) => out.push(node),
                None => {
                    if let Some(id) = item.get("id").and_then(Value::as_str) {
                        self.broken.push(id.to_string());
                    }
                }
            }
        }
        out
    }

    /// The node as far as it can be resolved: `None` only when it cannot take part in the
    /// wiring checks (unreadable fields, unknown operator). A node returned here may still
    /// have problems; they are recorded, and the graph as a whole is then refused.
    fn node(&mut self, item: &Value, registry: &Registry) -> Option<NodeDef> {
        let raw = match item.deserialize::<RawNode>() {
            Ok(r) => r,
            Err(e) => {
                self.de_problem(e, item.loc, "in this node");
                return None;
            }
        };
        let id_loc = item.get("id").map(|v| v.loc).unwrap_or(item.loc);
        if !valid_name(&raw.id) {
            self.push(
                Problem::at(id_loc, format!("node id `{}` is not a valid name", raw.id), "invalid id")
                    .help("use letters, digits, `-` and `_`: ids become zenoh key segments and MCAP topics"),
            );
        }
        let op_loc = item.get("operator").map(|v| v.loc).unwrap_or(item.loc);
        let Some(info) = registry.get(&raw.operator) else {
            let mut p = Problem::at(
                op_loc,
                format!("unknown operator `{}`", raw.operator),
                "not a registered operator",
            );
            p = match registry.closest(&raw.operator) {
                Some(c) => p.help(format!(
                    "did you mean `{c}`? (`psi operators` lists them all)"
                )),
                None => p.help("`psi operators` lists the registered operators"),
            };
            self.push(p);
            return None;
        };

        let workers_loc = item.get("workers").map(|v| v.loc).unwrap_or(item.loc);
        let workers = match raw.workers {
            None => 1,
            Some(w) if (1..=1024).contains(&w) => {
                if w > 1 && info.shape == Shape::Source {
                    self.push(
                        Problem::at(workers_loc, format!("`{}` is a source; a source cannot be a work pool", info.name), "workers on a source")
                            .help("work pools share their inputs' messages; a source has no inputs to share"),
                    );
                }
                w as usize
            }
            Some(w) => {
                self.push(Problem::at(
                    workers_loc,
                    format!("`workers: {w}` is out of range"),
                    "expected 1 to 1024",
                ));
                1
            }
        };

        if let Some(l) = raw.lease_s
            && !(l > 0.0 && l <= MAX_WAIT_S)
        {
            let loc = item.get("lease_s").map(|v| v.loc).unwrap_or(item.loc);
            self.push(Problem::at(
                loc,
                format!(
                    "`lease_s: {l}` must be a positive number of seconds, at most {MAX_WAIT_S}"
                ),
                "out of range",
            ));
        }
        if raw.pool && info.shape == Shape::Source {
            let loc = item.get("pool").map(|v| v.loc).unwrap_or(item.loc);
            self.push(Problem::at(
                loc,
                format!(
                    "`{}` is a source; a source cannot be a work pool",
                    info.name
                ),
                "pool on a source",
            ));
        }
        let config_value = match item.get("config") {
            Some(
                v @ Value {
                    kind: Kind::Null, ..
                },
            ) => Value::empty_map(v.loc),
            Some(v) => v.clone(),
            None => Value::empty_map(id_loc),
        };
        let parsed = psi_operator::paths::with_base(self.base.as_deref(), || {
            info.parse_config(&config_value)
        });
        let config: ParsedConfig = match parsed {
            Ok(c) => c,
            Err(ConfigError::Shape(e)) => {
                let loc = e.loc.unwrap_or(config_value.loc);
                self.push(
                    Problem::at(
                        loc,
                        format!(
                            "invalid config for node `{}` (`{}`): {}",
                            raw.id, info.name, e.message
                        ),
                        "in this config",
                    )
                    .help(format!("`psi operators {}` shows its config", info.name)),
                );
                Arc::new(())
            }
            Err(ConfigError::Check(why)) => {
                // A check of the whole config names its keys; if one of them came from a
                // `--set` override, the problem points at the override, not the file.
                let loc = overridden_key_named(&config_value, &why).unwrap_or(config_value.loc);
                self.push(Problem::at(
                    loc,
                    format!(
                        "invalid config for node `{}` (`{}`): {why}",
                        raw.id, info.name
                    ),
                    "in this config",
                ));
                Arc::new(())
            }
        };

        let outputs = match &raw.outputs {
            None => info.outputs.iter().map(OutputDef::of).collect(),
            Some(names) => {
                let mut outs = Vec::new();
                for (i, name) in names.iter().enumerate() {
                    match info.output(name) {
                        Some(p) => outs.push(OutputDef::of(p)),
                        None => {
                            let loc = item
                                .get("outputs")
                                .and_then(|v| v.index(i))
                                .map(|v| v.loc)
                                .unwrap_or(item.loc);
                            let names: Vec<&str> = info.outputs.iter().map(|p| p.name).collect();
                            self.push(
                                Problem::at(
                                    loc,
                                    format!("`{}` has no output `{name}`", info.name),
                                    "no such output",
                                )
                                .help(if names.is_empty() {
                                    "it has no outputs".to_string()
                                } else {
                                    format!("its outputs: {}", names.join(", "))
                                }),
                            );
                        }
                    }
                }
                outs
            }
        };

        let inputs = self.inputs(item, info.name, &info.inputs, info.shape);
        if raw.ordered {
            let single = inputs.len() == 1
                && inputs[0].from.len() == 1
                && inputs[0].overflow == Overflow::Block;
            if !single {
                let loc = item.get("ordered").map(|v| v.loc).unwrap_or(item.loc);
                self.push(
                    Problem::at(loc, "`ordered` needs exactly one input, with one upstream and `overflow: block`", "cannot order")
                        .help("results are ordered by their input's sequence numbers, which must come from one lossless stream"),
                );
            }
        }
        Some(NodeDef {
            id: raw.id,
            operator: info.name,
            shape: info.shape,
            machine: raw.machine,
            workers,
            ordered: raw.ordered,
            pool: raw.pool || workers > 1,
            lease: std::time::Duration::from_secs_f64(
                raw.lease_s
                    .filter(|l| *l > 0.0 && *l <= MAX_WAIT_S)
                    .unwrap_or(60.0),
            ),
            inputs,
            outputs,
            config_value,
            config,
            loc: id_loc,
        })
    }

    /// The node's inputs that could be read (problems with the others are recorded).
    fn inputs(
        &mut self,
        item: &Value,
        operator: &str,
        declared: &[PortSpec],
        shape: Shape,
    ) -> Vec<InputDef> {
        let mut out = Vec::new();
        let entries: &[(crate::yaml::Key, Value)] = match item.get("inputs") {
            None => &[],
            Some(Value {
                kind: Kind::Map(e), ..
            }) => e,
            Some(Value {
                kind: Kind::Null, ..
            }) => &[],
            Some(v) => {
                self.push(Problem::at(
                    v.loc,
                    "`inputs` must map input names to streams",
                    "expected a mapping",
                ));
                return out;
            }
        };
        if shape == Shape::Source && !entries.is_empty() {
            self.push(Problem::at(
                entries[0].0.loc,
                format!("`{operator}` is a source and takes no inputs"),
                "unexpected input",
            ));
            return out;
        }
        for (key, v) in entries {
            let Some(port) = declared.iter().find(|p| p.name == key.name) else {
                let names: Vec<&str> = declared.iter().map(|p| p.name).collect();
                let mut p = Problem::at(
                    key.loc,
                    format!("`{operator}` has no input `{}`", key.name),
                    "no such input",
                );
                p = match closest(&key.name, names.iter().copied()) {
                    Some(c) => p.help(format!("did you mean `{c}`?")),
                    None => p.help(format!("its inputs: {}", names.join(", "))),
                };
                self.push(p);
                continue;
            };
            let (from_value, queue, overflow) = match &v.kind {
                Kind::Map(_) => match v.deserialize::<RawLongInput>() {
                    Ok(long) => {
                        let queue = match long.queue {
                            None => DEFAULT_QUEUE,
                            Some(q) if (1..=MAX_QUEUE as i64).contains(&q) => q as usize,
                            Some(q) => {
                                let loc = v.get("queue").map(|x| x.loc).unwrap_or(v.loc);
                                self.push(Problem::at(
                                    loc,
                                    format!("`queue: {q}` must be 1 to {MAX_QUEUE}"),
                                    "out of range",
                                ));
                                1
                            }
                        };
                        (v.get("from"), queue, long.overflow)
                    }
                    Err(e) => {
                        self.de_problem(e, v.loc, "in this input");
                        continue;
                    }
                },
                _ => (Some(v), DEFAULT_QUEUE, Overflow::Block),
            };
            let refs = match from_value.map(|f| (&f.kind, f)) {
                Some((Kind::Str(_), f)) => vec![f],
                Some((Kind::Seq(items), _)) if !items.is_empty() => items.iter().collect(),
                other => {
                    let loc = other.map(|(_, f)| f.loc).unwrap_or(v.loc);
                    self.push(
                        Problem::at(loc, format!("input `{}` must name its upstream as `<node>/<output>`", key.name), "expected a stream")
                            .help("a string `node/output`, a list of them, or `{from: node/output, queue: N, overflow: block|drop-oldest}`"),
                    );
                    continue;
                }
            };
            let mut from = Vec::new();
            for r in refs {
                match r
                    .as_str()
                    .and_then(|s| s.split_once('/'))
                    .filter(|(n, o)| valid_name(n) && valid_name(o))
                {
                    Some((node, output)) => from.push(StreamRef {
                        node: node.into(),
                        output: output.into(),
                        loc: r.loc,
                    }),
                    None => {
                        self.push(
                            Problem::at(
                                r.loc,
                                format!("`{}` is not a stream reference", display_scalar(r)),
                                "expected `<node>/<output>`",
                            )
                            .help("name the upstream node and its output, e.g. `demos/frames`"),
                        );
                    }
                }
            }
            out.push(InputDef {
                name: key.name.clone(),
                from,
                queue,
                overflow,
                schema: port.schema,
                loc: key.loc,
            });
        }
        for p in declared {
            if !p.optional && !entries.iter().any(|(k, _)| k.name == p.name) {
                let loc = item
                    .entry("inputs")
                    .map(|(k, _)| k.loc)
                    .or(item.get("id").map(|v| v.loc))
                    .unwrap_or(item.loc);
                self.push(
                    Problem::at(
                        loc,
                        format!("input `{}` of `{operator}` is not wired", p.name),
                        "missing input",
                    )
                    .help(format!(
                        "add `{}: <node>/<output>` under `inputs` ({})",
                        p.name, p.doc
                    )),
                );
            }
        }
        out
    }

    fn wiring(&mut self, nodes: &[NodeDef]) {
        let by_id: HashMap<&str, &NodeDef> = nodes.iter().map(|n| (n.id.as_str(), n)).collect();
        for n in nodes {
            for input in &n.inputs {
                for r in &input.from {
                    if self.broken.contains(&r.node) {
                        continue; // its own problems are reported already
                    }
                    let Some(up) = by_id.get(r.node.as_str()) else {
                        let mut p = Problem::at(
                            r.loc,
                            format!(
                                "input `{}` of `{}` reads from unknown node `{}`",
                                input.name, n.id, r.node
                            ),
                            "no such node",
                        );
                        if let Some(c) = closest(&r.node, by_id.keys().copied()) {
                            p = p.help(format!("did you mean `{c}`?"));
                        }
                        self.push(p);
                        continue;
                    };
                    if r.node == n.id {
                        self.push(
                            Problem::at(
                                r.loc,
                                format!("node `{}` reads its own output", n.id),
                                "self loop",
                            )
                            .help("cycles are not allowed: every stream must end"),
                        );
                        continue;
                    }
                    let Some(out) = up.output(&r.output) else {
                        let names: Vec<&str> = up.outputs.iter().map(|o| o.name).collect();
                        self.push(
                            Problem::at(
                                r.loc,
                                format!(
                                    "node `{}` ({}) has no output `{}`",
                                    up.id, up.operator, r.output
                                ),
                                "no such output",
                            )
                            .help(if names.is_empty() {
                                "it has no outputs".to_string()
                            } else {
                                format!("its outputs: {}", names.join(", "))
                            }),
                        );
                        continue;
                    };
                    if let Some(expected) = input.schema
                        && expected != out.schema
                    {
                        self.push(
                                Problem::at(r.loc, format!("type mismatch: `{}/{}` carries `{}`, input `{}` of `{}` expects `{}`", up.id, out.name, out.schema, input.name, n.id, expected), "wrong message type")
                                    .help("wire an output of the expected type, or put a converting operator between them"),
                            );
                    }
                }
            }
        }
    }

    fn cycles(&mut self, nodes: &[NodeDef]) {
        let index: HashMap<&str, usize> = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.id.as_str(), i))
            .collect();
        let mut indegree = vec![0usize; nodes.len()];
        let mut downstream: Vec<Vec<usize>> = vec![Vec::new(); nodes.len()];
        for (i, n) in nodes.iter().enumerate() {
            for input in &n.inputs {
                for r in &input.from {
                    if let Some(&u) = index.get(r.node.as_str())
                        && u != i
                    {
                        downstream[u].push(i);
                        indegree[i] += 1;
                    }
                }
            }
        }
        let mut ready: Vec<usize> = (0..nodes.len()).filter(|&i| indegree[i] == 0).collect();
        let mut done = 0;
        while let Some(u) = ready.pop() {
            done += 1;
            for &d in &downstream[u] {
                indegree[d] -= 1;
                if indegree[d] == 0 {
                    ready.push(d);
                }
            }
        }
        if done < nodes.len() {
            let in_cycle: Vec<&str> = (0..nodes.len())
                .filter(|&i| indegree[i] > 0)
                .map(|i| nodes[i].id.as_str())
                .collect();
            let first = nodes.iter().find(|n| indegree[index[n.id.as_str()]] > 0);
            if let Some(first) = first {
                self.push(
                    Problem::at(first.loc, format!("the graph has a cycle through {}", in_cycle.iter().map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")), "part of a cycle")
                        .help("cycles are not allowed: a stream in a cycle has no producer that can end it"),
                );
            }
        }
    }
}

/// "did you mean" for serde's "unknown field `x`, expected one of `a`, `b`" messages.
fn unknown_field_hint(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (field, expected) = rest.split_once('`')?;
    let names: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    closest(field, names.iter().copied()).map(|c| format!("did you mean `{c}`?"))
}

fn display_scalar(v: &Value) -> String {
    match &v.kind {
        Kind::Str(s) => s.clone(),
        Kind::Int(i) => i.to_string(),
        Kind::UInt(u) => u.to_string(),
        Kind::Float(f) => f.to_string(),
        Kind::Bool(b) => b.to_string(),
        Kind::Null => "null".into(),
        Kind::Seq(_) => "a list".into(),
        Kind::Map(_) => "a mapping".into(),
    }
}

/// Byte offset of a 1-based line and (character) column.
fn offset_of(source: &str, line: u32, column: u32) -> usize {
    let mut offset = 0;
    for (i, l) in source.split_inclusive('\n').enumerate() {
        if i + 1 == line as usize {
            return offset
                + l.char_indices()
                    .nth(column.saturating_sub(1) as usize)
                    .map(|(b, _)| b)
                    .unwrap_or(0);
        }
        offset += l.len();
    }
    source.len()
}

/// Why a zenoh endpoint is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct EndpointError(pub String);

/// Check a zenoh endpoint `<protocol>/<address>`; multicast addresses are refused.
pub fn check_endpoint(ep: &str) -> Result<(), EndpointError> {
    let bad = |reason: &str| EndpointError(reason.to_string());
    let (proto, addr) = ep
        .split_once('/')
        .ok_or_else(|| bad("missing `<protocol>/`"))?;
    let addr = addr.split('#').next().unwrap_or(addr);
    match proto {
        "tcp" | "udp" | "tls" | "quic" | "ws" => {
            let (host, port) = addr
                .rsplit_once(':')
                .ok_or_else(|| bad("missing `:<port>`"))?;
            port.parse::<u16>()
                .map_err(|_| bad(&format!("`{port}` is not a port number")))?;
            if host.is_empty() {
                return Err(bad("missing host"));
            }
            let host = host.trim_start_matches('[').trim_end_matches(']');
            if let Ok(ip) = host.parse::<std::net::IpAddr>()
                && ip.is_multicast()
            {
                return Err(bad("multicast addresses are not allowed"));
            }
            Ok(())
        }
        "unixsock-stream" => {
            if addr.is_empty() {
                Err(bad("missing socket path"))
            } else {
                Ok(())
            }
        }
        other => Err(bad(&format!(
            "unknown protocol `{other}` (tcp, udp, tls, quic, ws, unixsock-stream)"
        ))),
    }
}

impl Graph {
    /// Set the file name shown in reports (done by [`Graph::load`] callers).
    pub fn with_file(mut self, file: &str) -> Graph {
        self.file = file.to_string();
        self
    }

    /// Add a node that a tool wires in (`psi run --record` adds a recorder), validated like
    /// one written in the file: the operator exists, its config parses, each input is one of
    /// the operator's, and each upstream `(node, output)` exists with a matching type.
    pub fn add_node(&mut self, registry: &Registry, node: NewNode) -> Result<(), AddNodeError> {
        let bad = |reason: String| AddNodeError {
            node: node.id.clone(),
            reason,
        };
        if self.node(&node.id).is_some() {
            return Err(bad("a node of that id already exists".into()));
        }
        let info = registry
            .get(&node.operator)
            .ok_or_else(|| bad(format!("unknown operator `{}`", node.operator)))?;
        let config_value =
            Value::parse(&node.config_yaml).map_err(|e| bad(format!("config: {e}")))?;
        // A node added in code (`psi run --record FILE`) names its paths from the current
        // directory, as the command line does: no graph-folder base here.
        let config = info.parse_config(&config_value).map_err(|e| match e {
            ConfigError::Shape(e) => bad(format!("config: {e}")),
            ConfigError::Check(e) => bad(format!("config: {e}")),
        })?;
        let mut inputs = Vec::new();
        for (name, from) in node.inputs {
            let port = info
                .input(&name)
                .ok_or_else(|| bad(format!("operator `{}` has no input `{name}`", info.name)))?;
            let mut refs = Vec::new();
            for (n, o) in from {
                let out = self
                    .node(&n)
                    .and_then(|u| u.output(&o))
                    .ok_or_else(|| bad(format!("no stream `{n}/{o}` in the graph")))?;
                if let Some(want) = port.schema
                    && want != out.schema
                {
                    return Err(bad(format!(
                        "`{n}/{o}` carries `{}`, input `{name}` wants `{want}`",
                        out.schema
                    )));
                }
                refs.push(StreamRef {
                    node: n,
                    output: o,
                    loc: Loc::default(),
                });
            }
            inputs.push(InputDef {
                name,
                from: refs,
                queue: node.queue.max(1),
                overflow: Overflow::Block,
                schema: port.schema,
                loc: Loc::default(),
            });
        }
        self.nodes.push(NodeDef {
            id: node.id,
            operator: info.name,
            shape: info.shape,
            machine: node.machine,
            workers: 1,
            ordered: false,
            pool: false,
            lease: std::time::Duration::from_secs(60),
            inputs,
            outputs: info.outputs.iter().map(OutputDef::of).collect(),
            config_value,
            config,
            loc: Loc::default(),
        });
        Ok(())
    }
}

/// Why [`Graph::add_node`] refused a node.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("node `{node}`: {reason}")]
pub struct AddNodeError {
    pub node: String,
    pub reason: String,
}

/// A node for [`Graph::add_node`].
#[derive(Clone, Debug, Default)]
pub struct NewNode {
    pub id: String,
    pub operator: String,
    pub machine: Option<String>,
    /// The node's `config` as YAML text (`{}` for none).
    pub config_yaml: String,
    /// Input name → upstream `(node, output)` streams.
    pub inputs: Vec<(String, Vec<(String, String)>)>,
    /// Queue capacity of every input.
    pub queue: usize,
}

/// The location of a value in `config` that came from a `--set` override and whose key (or
/// dotted path, `training.lr`) `why` names in backticks.
fn overridden_key_named(config: &Value, why: &str) -> Option<Loc> {
    fn walk(v: &Value, path: &str, why: &str) -> Option<Loc> {
        if let Kind::Map(entries) = &v.kind {
            for (k, child) in entries {
                let p = if path.is_empty() {
                    k.name.clone()
                } else {
                    format!("{path}.{}", k.name)
                };
                if let Some(l) = walk(child, &p, why) {
                    return Some(l);
                }
            }
            return None;
        }
        let named = why.contains(&format!("`{path}`"))
            || path
                .rsplit('.')
                .next()
                .is_some_and(|last| why.contains(&format!("`{last}`")));
        (crate::diag::override_index(v.loc).is_some() && named).then_some(v.loc)
    }
    walk(config, "", why)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints() {
        assert!(check_endpoint("tcp/127.0.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/[::1]:7447").is_ok());
        assert!(check_endpoint("udp/224.0.0.224:7446").is_err());
        assert!(check_endpoint("tcp/127.0.0.1").is_err());
        assert!(check_endpoint("carrier-pigeon/x:1").is_err());
        assert!(check_endpoint("127.0.0.1:7447").is_err());
    }

    #[test]
    fn names() {
        assert!(valid_name("sim-worker_2"));
        assert!(!valid_name("a/b"));
        assert!(!valid_name(""));
        assert!(!valid_name("a*"));
    }
}
