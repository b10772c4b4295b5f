//! What a run did: per stream and per node, printed as tables or JSON.

use std::fmt::Write as _;
use std::time::Duration;

use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct StreamReport {
    pub stream: String,
    pub schema: String,
    pub messages: u64,
    pub bytes: u64,
    /// Messages dropped by `drop-oldest` inputs reading this stream.
    pub drops: u64,
    pub subscribers: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct NodeReport {
    pub node: String,
    pub operator: String,
    pub workers: usize,
    /// Time spent in the operator's code, not counting waits on full downstream queues.
    #[serde(serialize_with = "secs")]
    pub busy: Duration,
    pub received: u64,
    /// Messages handled by each worker of a pool.
    pub received_per_worker: Vec<u64>,
    pub sent: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub graph: String,
    #[serde(serialize_with = "secs")]
    pub elapsed: Duration,
    pub streams: Vec<StreamReport>,
    pub nodes: Vec<NodeReport>,
}

fn secs<S: serde::Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}

impl RunReport {
    pub fn empty(graph: &str) -> RunReport {
        RunReport {
            graph: graph.into(),
            elapsed: Duration::ZERO,
            streams: Vec::new(),
            nodes: Vec::new(),
        }
    }

    pub fn stream(&self, name: &str) -> Option<&StreamReport> {
        self.streams.iter().find(|s| s.stream == name)
    }

    pub fn node(&self, id: &str) -> Option<&NodeReport> {
        self.nodes.iter().find(|n| n.node == id)
    }

    /// The two tables `psi run` prints at the end.
    pub fn table(&self) -> String {
        let mut rows = vec![[
            "stream".to_string(),
            "type".into(),
            "messages".into(),
            "bytes".into(),
            "drops".into(),
        ]];
        for s in &self.streams {
            rows.push([
                s.stream.clone(),
                s.schema.clone(),
                s.messages.to_string(),
                human_bytes(s.bytes),
                s.drops.to_string(),
            ]);
        }
        let mut out = format!(
            "graph `{}` ran for {:.3} s\n\n",
            self.graph,
            self.elapsed.as_secs_f64()
        );
        out.push_str(&render(&rows, &[false, false, true, true, true]));
        let mut rows = vec![[
            "node".to_string(),
            "operator".into(),
            "workers".into(),
            "busy".into(),
            "in".into(),
            "out".into(),
        ]];
        for n in &self.nodes {
            let workers = if n.workers > 1 {
                format!(
                    "{} ({})",
                    n.workers,
                    n.received_per_worker
                        .iter()
                        .map(|c| c.to_string())
                        .collect::<Vec<_>>()
                        .join("/")
                )
            } else {
                "1".into()
            };
            rows.push([
                n.node.clone(),
                n.operator.clone(),
                workers,
                format!("{:.3} s", n.busy.as_secs_f64()),
                n.received.to_string(),
                n.sent.to_string(),
            ]);
        }
        out.push('\n');
        out.push_str(&render(&rows, &[false, false, true, true, true, true]));
        out
    }
}

fn render<const N: usize>(rows: &[[String; N]], right: &[bool; N]) -> String {
    let mut widths = [0usize; N];
    for r in rows {
        for (w, c) in widths.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let mut out = String::new();
    for (k, r) in rows.iter().enumerate() {
        for (i, c) in r.iter().enumerate() {
            let pad = widths[i] - c.chars().count();
            if i > 0 {
                out.push_str("  ");
            }
            if right[i] {
                let _ = write!(out, "{}{c}", " ".repeat(pad));
            } else {
                let _ = write!(out, "{c}{}", " ".repeat(pad));
            }
        }
        let trimmed = out.trim_end().len();
        out.truncate(trimmed);
        out.push('\n');
        if k == 0 {
            let total: usize = widths.iter().sum::<usize>() + 2 * (N - 1);
            out.push_str(&"-".repeat(total));
            out.push('\n');
        }
    }
    out
}

/// `1.2 MiB`-style sizes.
pub fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u < UNITS.len() - 1 {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}
