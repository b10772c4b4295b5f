//! The README's commands, run as a newcomer would type them.
//!
//! Every `psi …` line in a ```sh block of README.md runs from the repository root. Quick ones
//! run for real and must succeed; the long ones (the main job, training, benchmarks) are
//! checked as far as a test can afford: `psi run GRAPH …` becomes `psi check GRAPH` with the
//! same `--set` overrides, any other long command gets `--help` appended, so a subcommand or
//! flag the README names but the binary lacks still fails here.

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `psi` command lines in the README's sh blocks: the part before a pipe or redirection,
/// without the trailing comment, as words.
fn readme_commands() -> Vec<Vec<String>> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let mut out = Vec::new();
    let mut in_sh = false;
    for line in readme.lines() {
        let t = line.trim();
        if t.starts_with("```") {
            in_sh = !in_sh && (t == "```sh" || t == "```bash" || t == "```console");
            continue;
        }
        if !in_sh {
            continue;
        }
        let t = t.strip_prefix("$ ").unwrap_or(t);
        let Some(rest) = t.strip_prefix("psi ") else {
            continue;
        };
        let rest = rest.split(" #").next().unwrap_or(rest);
        let rest = rest.split(['|', '>']).next().unwrap_or(rest);
        let words: Vec<String> = rest
            .split_whitespace()
            .map(|w| w.trim_matches(|c| c == '\'' || c == '"').to_string())
            .collect();
        out.push(words);
    }
    out
}

/// Subcommands quick enough to run for real in a test.
fn quick(words: &[String]) -> bool {
    let w = |i: usize| words.get(i).map(String::as_str).unwrap_or("");
    match w(0) {
        "check" | "graph" | "operators" | "inspect" => true,
        // `robot send` drives a real arm over the network: its flags are checked, not run.
        "robot" => w(1) != "send",
        "run" | "replay" => w(1) == "configs/tracks.yaml" || w(3) == "configs/tracks.yaml",
        _ => false,
    }
}

#[test]
fn every_psi_command_in_the_readme_runs_as_written() {
    let commands = readme_commands();
    assert!(
        commands.len() >= 8,
        "the README shows its commands in sh blocks ({} found)",
        commands.len()
    );
    for words in commands {
        let args: Vec<String> = if quick(&words) {
            words.clone()
        } else if words.first().map(String::as_str) == Some("run") {
            // The graph and its overrides, validated without running the job.
            let mut a = vec!["check".to_string()];
            let mut it = words.iter().skip(1);
            while let Some(w) = it.next() {
                if w == "--set" {
                    a.push(w.clone());
                    a.extend(it.next().cloned());
                } else if !w.starts_with('-') && a.len() == 1 {
                    a.push(w.clone());
                }
            }
            a
        } else {
            let mut a = words.clone();
            a.push("--help".into());
            a
        };
        let o = Command::new(env!("CARGO_BIN_EXE_psi"))
            .args(&args)
            .current_dir(root())
            .env("NO_COLOR", "1")
            .output()
            .unwrap();
        // The collection of bad graphs is shown to be refused: exit 2 with diagnostics.
        if words.iter().any(|w| w.starts_with("configs/bad/")) {
            assert_eq!(
                o.status.code(),
                Some(2),
                "README: `psi {}`",
                words.join(" ")
            );
            assert!(!o.stderr.is_empty(), "README: `psi {}`", words.join(" "));
            continue;
        }
        assert!(
            o.status.success(),
            "README: `psi {}` (ran as `psi {}`) failed:\n{}",
            words.join(" "),
            args.join(" "),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
