//! The main job through the `psi` binary: a small `configs/laptop.yaml` end to end (demos →
//! perception → simulation → training sets → training → evaluation → report/).

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{small_laptop, text};

fn psi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .output()
        .unwrap()
}

const LAPTOP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/laptop.yaml");

/// `psi run configs/laptop.yaml -q` with these overrides.
fn run_laptop(set: &[String]) -> Output {
    let mut args = vec!["run", LAPTOP, "-q"];
    args.extend(set.iter().map(String::as_str));
    psi(&args)
}

fn results(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap()
}

/// The numbers that must repeat: every row's cells and every trial (not the timings).
fn outcome(r: &serde_json::Value) -> (serde_json::Value, serde_json::Value) {
    (r["rows"].clone(), r["trials"].clone())
}

#[test]
fn the_laptop_pipeline_writes_a_report_whose_numbers_are_computed_and_repeat_with_the_seed() {
    let d = tempfile::tempdir().unwrap();
    let (a, b, c) = (d.path().join("a"), d.path().join("b"), d.path().join("c"));
    for (out, seed) in [(&a, 0), (&b, 0), (&c, 1)] {
        let mut set = small_laptop(out, seed);
        if out == &b {
            // The second run of seed 0 trains in a pool of three: the same numbers.
            set.extend(["--set".into(), "train.workers=3".into()]);
        }
        let o = run_laptop(&set);
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let r = results(&a);
    // Every table, with its rows, each with a cell per task of 2 held-out trials.
    let tasks: Vec<&str> = r["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert_eq!(tasks, ["pick-place", "pour", "stir", "draw"]);
    let rows = r["rows"].as_array().unwrap();
    let count = |table: &str| rows.iter().filter(|x| x["table"] == table).count();
    assert_eq!(
        (
            count("ablation"),
            count("data scaling"),
            count("embodiments"),
            count("pretraining"),
            count("diagnostics")
        ),
        (8, 4, 6, 4, 5)
    );
    assert_eq!(count("generalisation"), 2);
    // Per task, 2 test episodes after 1 validation episode, from disjoint seeds, none trained on.
    let names = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap().to_string())
            .collect()
    };
    for t in &tasks {
        let (held, test) = (names(&r["held_out"][t]), names(&r["test"][t]));
        assert_eq!((held.len(), test.len()), (3, 2), "{t}");
        assert_eq!(
            held[1..],
            test[..],
            "{t}: the test split is the last episodes"
        );
    }
    let trials = r["trials"].as_array().unwrap();
    // 3 held-out episodes a task, but a generalisation row runs on its variant's 2.
    assert_eq!(trials.len(), (rows.len() - 2) * 4 * 3 + 2 * 4 * 2);
    // Each cell counts its trials: successes on the test split with the Wilson interval,
    // the validation split apart, and the row paired with full PSI over the same episodes.
    // A row's (episode, success) trials of one task.
    let outcomes = |row: &serde_json::Value, task: &str| -> Vec<(String, bool)> {
        trials
            .iter()
            .filter(|x| {
                ["table", "method", "tracker", "robot"]
                    .iter()
                    .all(|k| x[*k] == row[*k])
                    && x["task"] == task
            })
            .map(|x| (x["episode"].as_str().unwrap().into(), x["success"] == true))
            .collect()
    };
    // The generalisation rows: full PSI's policy on the variants' episodes (the test seeds
    // with another object or camera), all of them test episodes, paired by seed.
    for (method, variant) in [("held-out objects", "objects"), ("moved camera", "camera")] {
        let row = rows
            .iter()
            .find(|x| x["table"] == "generalisation" && x["method"] == method)
            .unwrap();
        for t in &tasks {
            let episodes = names(&r["variants"][variant][t]);
            let test = names(&r["test"][t]);
            let want: Vec<String> = test.iter().map(|e| format!("{e}-{variant}")).collect();
            assert_eq!(episodes, want, "{method} {t}");
            let ran = outcomes(row, t);
            assert_eq!(ran.len(), 2, "{method} {t}");
            assert!(ran.iter().all(|(e, _)| episodes.contains(e)), "{ran:?}");
            let cell = &row["tasks"][t];
            let won = ran.iter().filter(|(_, s)| *s).count() as u64;
            assert_eq!(
                (cell["successes"].as_u64(), cell["trials"].as_u64()),
                (Some(won), Some(2))
            );
            assert_eq!(cell["validation"]["trials"], 0, "{method} {t}");
            assert_eq!(cell["vs_full_psi"]["episodes"], 2, "{method} {t}");
        }
    }
    for row in rows.iter().filter(|x| x["table"] != "generalisation") {
        for t in &tasks {
            let cell = &row["tasks"][t];
            let test_names = names(&r["test"][t]);
            let (test, validation): (Vec<_>, Vec<_>) = outcomes(row, t)
                .into_iter()
                .partition(|(e, _)| test_names.contains(e));
            let ok = |v: &[(String, bool)]| v.iter().filter(|(_, s)| *s).count() as u64;
            assert_eq!((cell["trials"].as_u64(), test.len()), (Some(2), 2), "{row}");
            assert_eq!(cell["successes"], ok(&test), "{row}");
            assert_eq!(cell["validation"]["trials"], 1, "{row}");
            assert_eq!(cell["validation"]["successes"], ok(&validation), "{row}");
            let lo = cell["interval"][0].as_f64().unwrap();
            let hi = cell["interval"][1].as_f64().unwrap();
            let rate = ok(&test) as f64 / 2.0;
            assert!(lo <= rate && rate <= hi && hi - lo > 0.3, "{row}");
            let full = rows.iter().find(|f| {
                f["table"] == "ablation"
                    && f["method"] == "full PSI"
                    && f["tracker"] == row["tracker"]
            });
            match full.filter(|f| *f != row) {
                Some(f) => {
                    let p = &cell["vs_full_psi"];
                    let theirs = outcomes(f, t);
                    let won = test
                        .iter()
                        .filter(|(e, s)| *s && theirs.contains(&(e.clone(), false)))
                        .count();
                    let lost = test
                        .iter()
                        .filter(|(e, s)| !*s && theirs.contains(&(e.clone(), true)))
                        .count();
                    assert_eq!(
                        (p["wins"].as_u64(), p["losses"].as_u64()),
                        (Some(won as u64), Some(lost as u64)),
                        "{row}"
                    );
                    assert_eq!(p["episodes"], 2, "{row}");
                    let pv = p["p_value"].as_f64().unwrap();
                    assert!(
                        if won + lost == 0 {
                            pv == 1.0
                        } else {
                            pv > 0.0 && pv <= 1.0
                        },
                        "{row}"
                    );
                }
                None => assert!(cell["vs_full_psi"].is_null(), "{row}"),
            }
            // A test-time simulation row is paired with its policy selecting by the head.
            let method = row["method"].as_str().unwrap();
            let base = match method.strip_suffix(", test-time simulation") {
                Some(b) => Some(b),
                None => (method == "test-time simulation").then_some("full PSI"),
            };
            match base {
                Some(base) => {
                    let b = rows
                        .iter()
                        .find(|b| {
                            b["table"] == row["table"]
                                && b["method"] == base
                                && b["tracker"] == row["tracker"]
                        })
                        .unwrap_or_else(|| panic!("no `{base}` row beside {row}"));
                    let theirs = outcomes(b, t);
                    let won = test
                        .iter()
                        .filter(|(e, s)| *s && theirs.contains(&(e.clone(), false)))
                        .count();
                    let p = &cell["vs_grasp_head"];
                    assert_eq!(p["wins"].as_u64(), Some(won as u64), "{row}");
                    assert_eq!(p["episodes"], 2, "{row}");
                }
                None => assert!(cell["vs_grasp_head"].is_null(), "{row}"),
            }
            // Embodiments are also counted on the episodes the xArm7 can perform.
            let pre = &cell["prefiltered"];
            if row["table"] == "embodiments" {
                let (k, n) = (
                    pre["successes"].as_u64().unwrap(),
                    pre["trials"].as_u64().unwrap(),
                );
                assert!(k <= n && n <= 2 && k <= ok(&test), "{row}");
            } else {
                assert!(pre.is_null(), "{row}");
            }
        }
    }
    // Test-time simulation rehearses full PSI's candidates before each run: at least one a
    // trial that had a candidate, never more than it had.
    let rehearsed = |t: &&serde_json::Value| {
        t["method"]
            .as_str()
            .is_some_and(|m| m.ends_with("test-time simulation"))
    };
    for t in trials.iter().filter(rehearsed) {
        let (n, c) = (
            t["rehearsals"].as_u64().unwrap(),
            t["candidates"].as_u64().unwrap(),
        );
        assert!(
            n <= c && (c == 0 || t["failure"] == "no-policy" || n >= 1),
            "{t}"
        );
    }
    assert!(
        trials
            .iter()
            .any(|t| t["method"] == "test-time simulation" && t["rehearsals"].as_u64() > Some(0))
    );
    // Every table has its test-time simulation rows, and each row's cost adds up the trials
    // it ran (a task without a policy runs none).
    let costs = r["test_time_simulation"].as_array().unwrap();
    assert_eq!(costs.len(), 2 + 2 + 3 + 2);
    for c in costs {
        let of_row: Vec<&serde_json::Value> = trials
            .iter()
            .filter(|t| {
                ["table", "method", "tracker"]
                    .iter()
                    .all(|k| t[*k] == c[*k])
                    && t["failure"] != "no-policy"
            })
            .collect();
        assert_eq!(c["trials"].as_u64(), Some(of_row.len() as u64), "{c}");
        let n: u64 = of_row
            .iter()
            .map(|t| t["rehearsals"].as_u64().unwrap())
            .sum();
        assert_eq!(c["rehearsals"].as_u64(), Some(n), "{c}");
        assert!(c["seconds"].as_f64().is_some_and(|s| s >= 0.0), "{c}");
    }
    // The grasp head, per ablation tracker and task, scored on the test split's labels.
    let heads = r["grasp_head"].as_array().unwrap();
    assert_eq!(heads.len(), 2 * 4 * 2);
    for g in heads {
        let episodes = if g["split"] == "test" { 2 } else { 1 };
        assert!(g["pairs"].as_u64().unwrap() <= episodes * 8, "{g}");
        assert!(
            g["accuracy"]
                .as_f64()
                .is_some_and(|a| (0.0..=1.0).contains(&a)),
            "{g}"
        );
        assert!(
            g["top_feasible"]["trials"].as_u64() <= Some(episodes),
            "{g}"
        );
    }
    // Computed, not constant: predictions differ between episodes and policies, and a failed
    // trial says why.
    let with_policy: Vec<&serde_json::Value> = trials
        .iter()
        .filter(|t| t["failure"] != "no-policy")
        .collect();
    assert!(with_policy.len() > trials.len() / 2);
    let errors: Vec<f64> = with_policy
        .iter()
        .map(|t| t["final_position_error_m"].as_f64().unwrap())
        .collect();
    assert!(errors.iter().all(|e| e.is_finite()));
    let mut distinct = errors.clone();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    assert!(
        distinct.len() > with_policy.len() / 4,
        "{} distinct final errors of {}",
        distinct.len(),
        with_policy.len()
    );
    for t in trials.iter().filter(|t| t["success"] == false) {
        assert!(t["failure"].is_string(), "{t}");
    }
    // The replayed demonstrations execute: the simulation is not what fails everything.
    let replayed = trials
        .iter()
        .filter(|t| t["method"] == "replayed demonstration" && t["success"] == true)
        .count();
    assert!(replayed > 0, "no replayed demonstration succeeds");
    // Every policy trained left its checkpoint and loss curve.
    let policies = r["policies"].as_array().unwrap();
    assert!(!policies.is_empty());
    for p in policies {
        let dir = Path::new(p["checkpoint"].as_str().unwrap());
        assert!(
            dir.join("policy.safetensors").exists() && dir.join("loss.png").exists(),
            "{p}"
        );
    }
    assert!(a.join("datasets/model.safetensors").exists());

    // The same seed repeats every number, whatever the training pool; another seed changes
    // them.
    assert_eq!(outcome(&r), outcome(&results(&b)));
    assert_ne!(outcome(&r).1, outcome(&results(&c)).1);

    // The report: tables, loss curves, pictures, all linked files present.
    let md = std::fs::read_to_string(a.join("report.md")).unwrap();
    for h in [
        "## Ablation",
        "## Data scaling",
        "## Embodiments",
        "## Pretraining",
        "| full PSI | model | xarm7 |",
        "loss.png",
        "-grasp.png",
        "-trajectory.png",
        "pictures/success-ablation.png",
        "## Grasp head",
        "## Against the targets",
        "- **Full PSI (model)** against the paper's rates",
    ] {
        assert!(md.contains(h), "report.md has no `{h}`");
    }
    for link in md.split("](").skip(1).filter_map(|s| s.split(')').next()) {
        assert!(a.join(link).exists(), "report.md links to a missing {link}");
    }
}

#[test]
fn an_evaluation_without_held_out_episodes_is_refused_by_name() {
    // No held-out episodes, a learning rate of zero, a motion of no duration.
    for (set, named) in [
        ("evaluate.config.test=0", "test"),
        ("evaluate.config.training.lr=0", "training.lr"),
        ("evaluate.config.duration_s=-1", "duration_s"),
    ] {
        let o = psi(&["check", LAPTOP, "--set", set]);
        let to = set;
        assert!(!o.status.success(), "{to}");
        let e = text(&o.stderr);
        assert!(e.contains("evaluate") && e.contains(named), "{to}: {e}");
        // The problem points at the override that set the value, not at the file's line.
        assert!(e.contains(&format!("--set {set}")), "{to}: {e}");
    }
}

#[test]
fn a_row_naming_an_unknown_tracker_or_dataset_fails_before_anything_runs() {
    // Rows read only what their tracker produced: a misspelt name is an error naming it, not
    // a row scored with the ground truth.
    for (set, named, input) in [
        (
            "evaluate.config.ablation.0.tracker=modle",
            "modle",
            "trajectories",
        ),
        (
            "evaluate.config.scaling.samples=data-mdl",
            "data-mdl",
            "samples",
        ),
        (
            "evaluate.config.generalisation.1.tracker=model-camra",
            "model-camra",
            "trajectories",
        ),
    ] {
        let o = psi(&["run", LAPTOP, "-q", "--set", set]);
        assert!(!o.status.success(), "{set}");
        let e = text(&o.stderr);
        assert!(
            e.contains("`evaluate`") && e.contains(&format!("no node `{named}` feeds `{input}`")),
            "{set}: {e}"
        );
    }
}

#[test]
fn a_generalisation_row_whose_variant_never_arrives_is_an_error_naming_it() {
    let d = tempfile::tempdir().unwrap();
    let mut set = small_laptop(d.path(), 0);
    set.extend([
        "--set".to_string(),
        "evaluate.config.generalisation.0.variant=objekts".into(),
    ]);
    let o = run_laptop(&set);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("`held-out objects`") && e.contains("no episode of variant `objekts` arrived"),
        "{e}"
    );
}

#[test]
fn execute_robot_runs_each_predicted_episode_on_the_simulated_arm_and_the_dry_run() {
    let d = tempfile::tempdir().unwrap();
    // A policy to predict with: the imitate graph, tiny.
    let policy = d.path().join("policy");
    let policy_set = format!("train.config.out={}", policy.parent().unwrap().display());
    let imitate = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/imitate.yaml");
    let mut args = vec!["run", imitate, "-q"];
    for set in [
        "capture.config.tasks=[pick-place]",
        "capture.config.episodes=3",
        "capture.config.width=160",
        "capture.config.height=120",
        "capture.config.hard_rate=0",
        "dataset.config.path=null",
        &policy_set,
        "job.config.epochs_scale=0.01",
        "job.config.width=32",
        "job.config.height=24",
        "job.config.channels=8",
    ] {
        args.extend(["--set", set]);
    }
    let o = psi(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));

    let (rec, log) = (d.path().join("exec.mcap"), d.path().join("commands.jsonl"));
    let frames = "{episode: capture/episode, color: capture/color, mask: capture/mask, depth: capture/depth}";
    let graph = format!(
        "name: execute\ntransport: inproc\nnodes:\n  - id: capture\n    operator: capture.synthetic\n    config: {{tasks: [pick-place], episodes: 2, seed: 40, width: 160, height: 120}}\n  - id: track\n    operator: perceive.oracle\n    inputs: {{episode: capture/episode, ground_truth: capture/ground_truth}}\n  - id: policy\n    operator: imitate.policy\n    config: {{checkpoint: {}}}\n    inputs: {{episode: capture/episode, color: capture/color, mask: capture/mask}}\n  - id: arm\n    operator: execute.robot\n    config: {{robot: xarm7}}\n    inputs: {{predictions: policy/predictions, trajectories: track/trajectories, {f}}}\n  - id: dry\n    operator: execute.robot\n    config: {{robot: xarm7, backend: dry-run, log: {}}}\n    inputs: {{predictions: policy/predictions, trajectories: track/trajectories, {f}}}\n  - id: record\n    operator: record.mcap\n    config: {{path: {}}}\n    inputs: {{in: [arm/executions, dry/executions, dry/commands]}}\n",
        policy.display(),
        log.display(),
        rec.display(),
        f = &frames[1..frames.len() - 1],
    );
    let g = d.path().join("execute.yaml");
    std::fs::write(&g, graph).unwrap();
    let o = psi(&["run", g.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut r = psi_record::Reader::open(&rec).unwrap();
    let mut seen = Vec::new();
    let mut commanded = Vec::new();
    let robot = psi_robot::Robot::load("xarm7").unwrap();
    while let Some(m) = r.next_message().unwrap() {
        if m.channel.topic.ends_with("dry/commands") {
            // The joint trajectory a real arm would get: from home, timed, within the limits.
            let t: psi_msgs::JointTrajectory = serde_json::from_slice(&m.data).unwrap();
            assert!(!t.armed);
            assert_eq!(t.joint_names.len(), robot.joints.len());
            assert_eq!(t.points[0].positions, robot.config.home);
            assert_eq!(t.points[0].time_from_start_s, 0.0);
            assert!(t.gripper.iter().any(|g| g.close));
            assert!(t.time_scale >= 1.0);
            for w in t.points.windows(2) {
                let dt = w[1].time_from_start_s - w[0].time_from_start_s;
                assert!(dt > 0.0);
                for (j, joint) in robot.joints.iter().enumerate() {
                    let q = w[1].positions[j];
                    assert!(q >= joint.lower && q <= joint.upper);
                    let v = (q - w[0].positions[j]).abs() / dt;
                    assert!(
                        v <= 0.5 * joint.velocity * (1.0 + 1e-6),
                        "{} at {v}",
                        joint.name
                    );
                }
            }
            commanded.push(t.name.clone());
            continue;
        }
        let e: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if e["backend"] == "dry-run" && e["not_commanded"].is_null() {
            commanded.push(format!("report {}", e["name"].as_str().unwrap()));
        }
        // Bottles: the anchor grid's 8 candidates, those the arm reaches kept.
        assert_eq!(e["generator"], "anchor-grid", "{e}");
        assert!(e["candidates"].as_u64().unwrap() <= 8);
        if e["completed"] == true {
            assert!(
                e["failure"].is_null() && e["commands"].as_u64().unwrap() > 0,
                "{e}"
            );
        } else {
            assert!(e["failure"].is_string(), "{e}");
        }
        let backend = if e["backend"] == "dry-run" {
            "dry-run"
        } else {
            "simulated"
        };
        seen.push((backend.to_string(), e["name"].as_str().unwrap().to_string()));
    }
    seen.sort();
    assert_eq!(
        seen,
        [
            ("dry-run".into(), "pick-place-000040".into()),
            ("dry-run".into(), "pick-place-000041".into()),
            ("simulated".into(), "pick-place-000040".into()),
            ("simulated".into(), "pick-place-000041".into())
        ] as [(String, String); 4]
    );
    // Every episode the dry run reports as commanded has its trajectory on `commands`.
    commanded.sort();
    let (reports, trajectories): (Vec<_>, Vec<_>) =
        commanded.iter().partition(|c| c.starts_with("report "));
    assert!(!trajectories.is_empty());
    assert_eq!(
        reports.iter().map(|r| &r[7..]).collect::<Vec<_>>(),
        trajectories.iter().map(|t| t.as_str()).collect::<Vec<_>>()
    );
    // The dry run's log: a plan line per episode, then its commands.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.iter().filter(|l| l.get("plan").is_some()).count(), 2);
    assert!(lines.iter().any(|l| l["command"] == "move-joints"));
}

#[test]
fn a_pretrained_network_unlike_the_task_policies_is_refused_before_they_train() {
    let d = tempfile::tempdir().unwrap();
    let mut set = small_laptop(d.path(), 0);
    set.extend(["--set".into(), "pretrain-job.config.channels=4".into()]);
    let o = run_laptop(&set);
    assert!(!o.status.success() && o.status.code() != Some(101));
    let e = text(&o.stderr);
    assert!(
        e.contains("evaluate") && e.contains("base width 4") && e.contains("width 8"),
        "{e}"
    );
    // Nothing of the task policies was trained.
    assert!(!d.path().join("policies/data-model_pour_filtered").exists());
}
