//! `psi eval`: run an evaluation graph, then print the paper's tables from its report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use psi_eval::experiment::Results;

/// The report folder of a graph's `eval.report` node.
fn report_of(graph: &Path, set: &[psi_dataflow::Override]) -> Result<PathBuf, String> {
    let g = psi_dataflow::Graph::load_with(graph, &crate::registry(), set).map_err(|_| {
        format!(
            "{}: not a valid graph (`psi check {}` says why)",
            graph.display(),
            graph.display()
        )
    })?;
    let node = g
        .nodes
        .iter()
        .find(|n| n.operator == "eval.report")
        .ok_or_else(|| format!("{}: no `eval.report` node to report", graph.display()))?;
    let out = node
        .config_value
        .get("out")
        .and_then(|v| v.as_str())
        .ok_or_else(|| format!("{}: node `{}` has no `out`", graph.display(), node.id))?;
    Ok(PathBuf::from(out))
}

fn load(report: &Path) -> Result<Results, String> {
    let path = report.join("results.json");
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// Print the tables as text.
fn print(r: &Results, report: &Path) {
    let mut table = "";
    for row in &r.rows {
        if row.table != table {
            table = &row.table;
            println!("\n{table}");
            print!("  {:<44} {:<8}", "method", "robot");
            for t in &r.tasks {
                print!(" {t:>16}");
            }
            println!();
        }
        print!(
            "  {:<44} {:<8}",
            format!("{} ({})", row.method, row.tracker),
            row.robot
        );
        for t in &r.tasks {
            let c = row
                .tasks
                .get(t)
                .map(|c| {
                    let differs = c.vs_full_psi.as_ref().is_some_and(|p| p.p_value < 0.05);
                    format!(
                        "{}{}/{} ({}/{})",
                        if differs { "*" } else { "" },
                        c.successes,
                        c.trials,
                        c.validation.successes,
                        c.validation.trials
                    )
                })
                .unwrap_or_else(|| "-".into());
            print!(" {c:>16}");
        }
        println!();
    }
    println!(
        "\ncells: test successes/trials (validation); * differs from full PSI (same tracker) \
         on the test episodes, exact McNemar p < 0.05"
    );
    let targets = psi_eval::report::against_targets(&r.rows, &r.tasks);
    // The Markdown section without its heading and preamble: its list, as plain lines.
    for line in targets.lines().filter(|l| l.trim_start().starts_with("- ")) {
        println!("{}", line.replace("**", ""));
    }
    println!(
        "{} policies trained, {:.0} s; report: {}",
        r.policies.len(),
        r.seconds,
        report.join("report.md").display()
    );
}

pub fn eval(
    graph: &Path,
    set: &[psi_dataflow::Override],
    report: Option<&Path>,
    json: bool,
    run: impl FnOnce(&Path) -> ExitCode,
) -> ExitCode {
    let dir = match report {
        Some(r) => r.to_path_buf(),
        None => {
            let dir = match report_of(graph, set) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let code = run(graph);
            if code != ExitCode::SUCCESS {
                return code;
            }
            dir
        }
    };
    match load(&dir) {
        Ok(r) if json => {
            println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Ok(r) => {
            print(&r, &dir);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
