use std::collections::BTreeMap;
use std::path::PathBuf;

use psi_msgs::PositionTrack;
use psi_operator::{
    BoxError, BuildInfo, Context, Instance, Message, Operator, OperatorDef, PortSpec, Shape,
};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReportConfig {
    /// Write the report as JSON here (its folder is created).
    #[serde(default, deserialize_with = "psi_operator::paths::resolve_opt")]
    pub out: Option<PathBuf>,
    /// Print the table to standard output.
    pub print: Option<bool>,
}

/// `demo.report`: tracking error per episode, observed vs smoothed.
pub struct Report;

impl OperatorDef for Report {
    const NAME: &'static str = "demo.report";
    const SUMMARY: &'static str =
        "per-episode error of observed and smoothed tracks against ground truth";
    const SHAPE: Shape = Shape::Operator;
    type Config = ReportConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<PositionTrack>("observed", "observed tracks, with truth"),
            PortSpec::of::<PositionTrack>("smoothed", "smoothed tracks, with truth"),
        ]
    }
    fn build(c: &ReportConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(ReportSink {
            config: c.clone(),
            rows: BTreeMap::new(),
        })))
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct EpisodeRow {
    pub episode: u32,
    pub frames: usize,
    pub observed_rmse_mm: Option<f64>,
    pub smoothed_rmse_mm: Option<f64>,
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct ReportFile {
    pub episodes: Vec<EpisodeRow>,
    pub mean_observed_rmse_mm: f64,
    pub mean_smoothed_rmse_mm: f64,
    /// Episodes seen on one input but not the other (dropped upstream).
    pub incomplete: usize,
}

struct ReportSink {
    config: ReportConfig,
    /// Keyed by episode, so the report does not depend on arrival order.
    rows: BTreeMap<u32, EpisodeRow>,
}

impl Operator for ReportSink {
    fn on_message(&mut self, input: &str, msg: &Message, _: &mut Context) -> Result<(), BoxError> {
        let t: PositionTrack = msg.decode()?;
        let rmse_mm = t
            .rmse()
            .map(|r| r * 1000.0)
            .ok_or_else(|| format!("track of episode {} has no ground truth", t.episode))?;
        let row = self.rows.entry(t.episode).or_insert_with(|| EpisodeRow {
            episode: t.episode,
            ..Default::default()
        });
        row.frames = t.positions.len();
        match input {
            "observed" => row.observed_rmse_mm = Some(rmse_mm),
            _ => row.smoothed_rmse_mm = Some(rmse_mm),
        }
        Ok(())
    }

    fn on_finish(&mut self, _: &mut Context) -> Result<(), BoxError> {
        let rows: Vec<EpisodeRow> = self.rows.values().cloned().collect();
        let complete: Vec<&EpisodeRow> = rows
            .iter()
            .filter(|r| r.observed_rmse_mm.is_some() && r.smoothed_rmse_mm.is_some())
            .collect();
        let mean = |f: fn(&EpisodeRow) -> Option<f64>| {
            if complete.is_empty() {
                0.0
            } else {
                complete.iter().filter_map(|r| f(r)).sum::<f64>() / complete.len() as f64
            }
        };
        let report = ReportFile {
            mean_observed_rmse_mm: round3(mean(|r| r.observed_rmse_mm)),
            mean_smoothed_rmse_mm: round3(mean(|r| r.smoothed_rmse_mm)),
            incomplete: rows.len() - complete.len(),
            episodes: rows,
        };
        if self.config.print.unwrap_or(true) {
            let mut s = String::from("episode  frames  observed RMSE mm  smoothed RMSE mm\n");
            for r in &report.episodes {
                let f = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
                s.push_str(&format!(
                    "{:>7}  {:>6}  {:>16}  {:>16}\n",
                    r.episode,
                    r.frames,
                    f(r.observed_rmse_mm),
                    f(r.smoothed_rmse_mm)
                ));
            }
            s.push_str(&format!(
                "   mean          {:>16.2}  {:>16.2}\n",
                report.mean_observed_rmse_mm, report.mean_smoothed_rmse_mm
            ));
            println!("{s}");
        }
        if let Some(path) = &self.config.out {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
            }
            let json = serde_json::to_string_pretty(&report)?;
            std::fs::write(path, json + "\n")
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
        Ok(())
    }
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}
