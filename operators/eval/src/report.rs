//! The evaluation's report folder: `results.json` (every row's successes and trials per task,
//! every trial, every policy), `report.md` (the tables as in the paper, loss curves, pictures)
//! and the pictures: the chosen grasp drawn on the input image, predicted vs demonstrated
//! trajectories, and a failed trial's rollout drawn over the camera image.

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Image {
        path: std::path::PathBuf,
        source: image::ImageError,
    },
    #[error("episode `{0}`: no image or camera transform to draw on")]
    NoImage(String),
    #[error(transparent)]
    Plot(#[from] psi_imitate::ImitateError),
    #[error("results.json: {0}")]
    Json(#[from] serde_json::Error),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

use std::fmt::Write as _;
use std::path::Path;

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};
use nalgebra::{Isometry3, Point3, Vector3};
use psi_geometry::FirstFrame;
use psi_msgs::{CameraModel, ObjectTrajectory};
use psi_robot::Robot;

use crate::experiment::{Kept, Outcome, Results};
use psi_execute::plan::camera_to_base;

/// Projects base-frame points into an episode's color image.
struct Projector {
    base_to_camera: Isometry3<f64>,
    camera: CameraModel,
}

impl Projector {
    fn new(f: &FirstFrame) -> Option<Projector> {
        Some(Projector {
            base_to_camera: camera_to_base(&f.info)?.inverse(),
            camera: f.info.camera.scaled(f.color.width, f.color.height),
        })
    }

    fn pixel(&self, p: &Point3<f64>) -> Option<(f32, f32)> {
        let q = self.base_to_camera * p;
        let [u, v] = self
            .camera
            .project([q.x, q.y, q.z])
            .filter(|_| q.z > 0.05)?;
        Some((u as f32, v as f32))
    }

    fn line(&self, img: &mut RgbImage, a: &Point3<f64>, b: &Point3<f64>, c: Rgb<u8>) {
        if let (Some(pa), Some(pb)) = (self.pixel(a), self.pixel(b)) {
            draw_line_segment_mut(img, pa, pb, c);
        }
    }

    fn thick(&self, img: &mut RgbImage, a: &Point3<f64>, b: &Point3<f64>, c: Rgb<u8>) {
        if let (Some(pa), Some(pb)) = (self.pixel(a), self.pixel(b)) {
            for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)] {
                draw_line_segment_mut(img, (pa.0 + dx, pa.1 + dy), (pb.0 + dx, pb.1 + dy), c);
            }
        }
    }

    fn dot(&self, img: &mut RgbImage, p: &Point3<f64>, r: i32, c: Rgb<u8>) {
        if let Some((x, y)) = self.pixel(p) {
            draw_filled_circle_mut(img, (x as i32, y as i32), r, c);
        }
    }
}

/// A parallel gripper at a TCP pose: the fingers (along the closing axis x, pointing along the
/// approach z) and the stem back along the approach.
fn draw_gripper(p: &Projector, img: &mut RgbImage, tcp: &Isometry3<f64>, c: Rgb<u8>, thick: bool) {
    let at = |x: f64, z: f64| tcp * Point3::new(x, 0.0, z);
    let w = 0.045;
    let segs = [
        (at(-w, 0.02), at(-w, -0.04)),
        (at(w, 0.02), at(w, -0.04)),
        (at(-w, -0.04), at(w, -0.04)),
        (at(0.0, -0.04), at(0.0, -0.12)),
    ];
    for (a, b) in &segs {
        if thick {
            p.thick(img, a, b, c)
        } else {
            p.line(img, a, b, c)
        }
    }
}

fn image_of(f: &FirstFrame) -> Option<RgbImage> {
    RgbImage::from_raw(f.color.width, f.color.height, f.color.data.clone())
}

/// The candidates (grey) and the chosen grasp (green, or red when the trial failed) on the
/// first frame, with u.
pub fn grasp_picture(k: &Kept, f: &FirstFrame, path: &Path) -> Result<(), ReportError> {
    let (Some(mut img), Some(p)) = (image_of(f), Projector::new(f)) else {
        return Err(ReportError::NoImage(f.info.name.clone()));
    };
    for c in &k.record.candidates {
        draw_gripper(&p, &mut img, &c.grasp, Rgb([170, 170, 170]), false);
    }
    if let (Some(chosen), Some(plan)) = (&k.record.trial.chosen, &k.record.plan) {
        let colour = if k.record.trial.success {
            Rgb([20, 200, 40])
        } else {
            Rgb([230, 30, 30])
        };
        draw_gripper(
            &p,
            &mut img,
            &k.record.candidates[chosen.candidate].grasp,
            colour,
            true,
        );
        p.dot(
            &mut img,
            &Point3::from(plan.object[0].translation.vector),
            3,
            Rgb([255, 220, 0]),
        );
    }
    save(img, path)
}

/// The predicted object path (blue), the demonstration (orange) and, where the arm ran, the
/// executed path (green) over the first frame; plus the arm at five instants (white links)
/// when the trial failed.
pub fn rollout_picture(
    k: &Kept,
    f: &FirstFrame,
    demo: &ObjectTrajectory,
    robot: Option<&Robot>,
    path: &Path,
) -> Result<(), ReportError> {
    let (Some(mut img), Some(p)) = (image_of(f), Projector::new(f)) else {
        return Err(ReportError::NoImage(f.info.name.clone()));
    };
    let demo_pts: Vec<Point3<f64>> = demo_points(k, demo).into_iter().map(Point3::from).collect();
    for w in demo_pts.windows(2) {
        p.thick(&mut img, &w[0], &w[1], Rgb([255, 140, 0]));
    }
    if let Some(plan) = &k.record.plan {
        let pred: Vec<Point3<f64>> = plan
            .object
            .iter()
            .map(|q| Point3::from(q.translation.vector))
            .collect();
        for w in pred.windows(2) {
            p.thick(&mut img, &w[0], &w[1], Rgb([40, 90, 255]));
        }
    }
    if let Some(e) = &k.record.execution {
        let exe: Vec<Point3<f64>> = e
            .executed_object
            .iter()
            .map(|q| Point3::from(q.translation.vector))
            .collect();
        for w in exe.windows(2) {
            p.line(&mut img, &w[0], &w[1], Rgb([20, 220, 60]));
        }
        if let (Some(robot), false) = (robot, e.joints.is_empty()) {
            let n = e.joints.len();
            for s in 0..5 {
                let (_, q) = &e.joints[(s * (n - 1)) / 4];
                let links = robot.link_poses(&robot.forward(q));
                let mut prev = Point3::origin();
                for l in links.iter() {
                    let here = Point3::from(l.translation.vector);
                    p.line(&mut img, &prev, &here, Rgb([255, 255, 255]));
                    prev = here;
                }
                let tcp = robot.tcp_pose(q);
                draw_gripper(&p, &mut img, &tcp, Rgb([255, 255, 255]), false);
            }
        }
    }
    save(img, path)
}

/// The demonstration's path of the point u (where the plan starts), as the criteria see it.
fn demo_points(k: &Kept, demo: &ObjectTrajectory) -> Vec<Vector3<f64>> {
    match &k.record.plan {
        Some(plan) => psi_execute::evaluate::anchored_at(
            demo,
            &Point3::from(plan.object[0].translation.vector),
        )
        .iter()
        .map(|p| p.translation.vector)
        .collect(),
        None => demo
            .poses
            .iter()
            .map(|q| Vector3::from(q.translation))
            .collect(),
    }
}

fn save(img: RgbImage, path: &Path) -> Result<(), ReportError> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    img.save(path).map_err(|source| ReportError::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// Predicted vs demonstrated (and executed) trajectories: a top view and the height over the
/// motion.
pub fn trajectory_plot(k: &Kept, demo: &ObjectTrajectory, path: &Path) -> Result<(), ReportError> {
    let demo_pts = demo_points(k, demo);
    let mut lines_xy = vec![(
        "demonstration".to_string(),
        (255, 140, 0),
        demo_pts.iter().map(|v| (v.x, v.y)).collect(),
    )];
    let n = demo_pts.len().max(2) - 1;
    let mut lines_z = vec![(
        "demonstration".to_string(),
        (255, 140, 0),
        demo_pts
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64 / n as f64, v.z))
            .collect(),
    )];
    if let Some(plan) = &k.record.plan {
        let m = plan.object.len().max(2) - 1;
        lines_xy.push((
            "predicted".into(),
            (40, 90, 255),
            plan.object
                .iter()
                .map(|q| (q.translation.x, q.translation.y))
                .collect(),
        ));
        lines_z.push((
            "predicted".into(),
            (40, 90, 255),
            plan.object
                .iter()
                .enumerate()
                .map(|(i, q)| (i as f64 / m as f64, q.translation.z))
                .collect(),
        ));
    }
    if let Some(e) = k
        .record
        .execution
        .as_ref()
        .filter(|e| e.executed_object.len() > 1)
    {
        let m = e.executed_object.len() - 1;
        lines_xy.push((
            "executed".into(),
            (20, 180, 60),
            e.executed_object
                .iter()
                .map(|q| (q.translation.x, q.translation.y))
                .collect(),
        ));
        lines_z.push((
            "executed".into(),
            (20, 180, 60),
            e.executed_object
                .iter()
                .enumerate()
                .map(|(i, q)| (i as f64 / m as f64, q.translation.z))
                .collect(),
        ));
    }
    let title = format!(
        "{} ({}): {}",
        k.prediction.name,
        k.row,
        if k.record.trial.success {
            "success"
        } else {
            "failure"
        }
    );
    psi_imitate::plot::xy_plot(
        &title,
        &[
            (
                "top view (base frame)".into(),
                "x (m)".into(),
                "y (m)".into(),
                lines_xy,
            ),
            (
                "height".into(),
                "fraction of the motion".into(),
                "z (m)".into(),
                lines_z,
            ),
        ],
        path,
    )?;
    Ok(())
}

/// A cell: the test rate with its interval, the validation rate, and the paired test
/// against full PSI where there is one.
fn cell(c: Option<&crate::experiment::Cell>) -> String {
    let Some(c) = c else {
        return "–".into();
    };
    let pct = |x: f64| (100.0 * x).round();
    let mut s = format!(
        "**{}/{}** {}–{} % · val {}/{}",
        c.successes,
        c.trials,
        pct(c.interval[0]),
        pct(c.interval[1]),
        c.validation.successes,
        c.validation.trials
    );
    if let Some(p) = &c.vs_full_psi {
        let _ = write!(s, " · +{}/−{} p {:.2}", p.wins, p.losses, p.p_value);
    }
    if let Some(p) = &c.vs_grasp_head {
        let _ = write!(
            s,
            " · by the head +{}/−{} p {:.2}",
            p.wins, p.losses, p.p_value
        );
    }
    if let Some(f) = &c.prefiltered {
        let _ = write!(s, " · prefiltered {}/{}", f.successes, f.trials);
    }
    s
}

/// The paper's real-robot success rates of full PSI per task (its ablation table, "Ours (FP)":
/// 16, 13, 20 and 12 of 20 trials on the xArm7): what the evaluation issue asks full PSI
/// (model-based) to reach in simulation.
const PAPER_RATES: [(&str, f64); 4] = [
    ("pick-place", 0.80),
    ("pour", 0.65),
    ("stir", 1.00),
    ("draw", 0.60),
];

/// The paired test's level for "significantly".
const SIGNIFICANT: f64 = 0.05;

fn listed(tasks: &[&str]) -> String {
    if tasks.is_empty() {
        "none".into()
    } else {
        tasks.join(", ")
    }
}

/// What the ablation table says of full PSI against the paper's rates, the two ablations it
/// should beat and test-time simulation, per tracker, counted from the rows (numerically, and
/// by the exact McNemar test where it says the two differ): the report says where a target is
/// missed rather than leaving the reader to find it in the table.
pub fn against_targets(rows: &[crate::experiment::Row], tasks: &[String]) -> String {
    let mut s = String::new();
    let ablation = |method: &str, tracker: &str| {
        rows.iter()
            .find(|r| r.table == "ablation" && r.method == method && r.tracker == tracker)
    };
    let mut trackers: Vec<&str> = Vec::new();
    for r in rows
        .iter()
        .filter(|r| r.table == "ablation" && r.method == "full PSI")
    {
        if !trackers.contains(&r.tracker.as_str()) {
            trackers.push(&r.tracker);
        }
    }
    for tracker in trackers {
        let Some(full) = ablation("full PSI", tracker) else {
            continue;
        };
        let rate = |c: &crate::experiment::Cell| c.successes as f64 / c.trials.max(1) as f64;
        let (mut at, mut below) = (Vec::new(), Vec::new());
        for (task, paper) in PAPER_RATES {
            if let Some(c) = full.tasks.get(task) {
                if rate(c) >= paper {
                    at.push(task);
                } else {
                    below.push(format!(
                        "{task} ({:.0} % against {:.0} %)",
                        100.0 * rate(c),
                        100.0 * paper
                    ));
                }
            }
        }
        let _ = writeln!(
            s,
            "- **Full PSI ({tracker})** against the paper's rates (80 / 65 / 100 / 60 %): at or above on {}; below on {}.",
            listed(&at),
            if below.is_empty() {
                "none".into()
            } else {
                below.join(", ")
            }
        );
        for (method, full_should_lead) in [
            ("naive grasp", true),
            ("no trajectory filtering", true),
            (crate::experiment::TTS, false),
        ] {
            let Some(other) = ablation(method, tracker) else {
                continue;
            };
            let (mut ahead, mut significant) = (Vec::new(), Vec::new());
            for task in tasks {
                let (Some(f), Some(o)) = (full.tasks.get(task), other.tasks.get(task)) else {
                    continue;
                };
                // Ahead: the row that should lead has more successes over the same episodes.
                let (lead, trail) = if full_should_lead { (f, o) } else { (o, f) };
                if lead.successes > trail.successes {
                    ahead.push(task.as_str());
                    if o.vs_full_psi
                        .as_ref()
                        .is_some_and(|p| p.p_value < SIGNIFICANT)
                    {
                        significant.push(task.as_str());
                    }
                }
            }
            let what = if full_should_lead {
                format!("full PSI ahead of {method}")
            } else {
                format!("{method} ahead of full PSI")
            };
            let _ = writeln!(
                s,
                "  - {what} on {} of {} tasks ({}); by the paired test on {}.",
                ahead.len(),
                tasks.len(),
                listed(&ahead),
                listed(&significant)
            );
        }
    }
    if !s.is_empty() {
        s.insert_str(
            0,
            "## Against the targets

The evaluation issue asks full PSI (model-based) to reach the paper's rates and to lead naive grasp and no filtering on at least 3 of 4 tasks, and test-time simulation to lead full PSI on at least 2; counted here from the test split.

",
        );
        s.push('\n');
    }
    s
}

/// The Markdown report.
pub fn markdown(r: &Results, out: &Path, pictures: &[(String, String, String)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# PSI evaluation report\n");
    let held: Vec<String> = r
        .held_out
        .iter()
        .map(|(t, v)| {
            let test = r.test.get(t).map_or(0, Vec::len);
            format!("{t}: {} validation, {test} test", v.len() - test)
        })
        .collect();
    let t = &r.config.training;
    let _ = writeln!(
        s,
        "Simulation proxy evaluation on held-out synthetic episodes ({}), robot `{}` unless the row says otherwise, `{:?}` execution. Policies: {}×{} input, ResNet18 base width {}, task schedule × {} ({} epochs, then {} of the grasp head at {}× lr) at lr {}, seed {}. {} policies trained; {:.0} s in all.\n",
        held.join(", "),
        r.config.robot,
        r.config.mode,
        t.width,
        t.height,
        t.channels,
        t.epochs_scale,
        (1000.0 * t.epochs_scale).round(),
        t.grasp_epochs
            .map_or((500.0 * t.epochs_scale).round(), |e| e as f64),
        t.grasp_lr_scale.unwrap_or(0.1),
        t.lr.unwrap_or(1e-4),
        t.seed,
        r.policies.len(),
        r.seconds
    );
    let mut tables: Vec<&str> = Vec::new();
    for row in &r.rows {
        if !tables.contains(&row.table.as_str()) {
            tables.push(&row.table);
        }
    }
    for table in tables {
        let _ = writeln!(s, "## {}\n", capitalise(table));
        let _ = write!(s, "| Method | Tracker | Robot |");
        for task in &r.tasks {
            let _ = write!(s, " {task} |");
        }
        let _ = write!(s, " discarded |\n|---|---|---|");
        for _ in &r.tasks {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s, "---|");
        for row in r.rows.iter().filter(|x| x.table == table) {
            let _ = write!(s, "| {} | {} | {} |", row.method, row.tracker, row.robot);
            for task in &r.tasks {
                let _ = write!(s, " {} |", cell(row.tasks.get(task)));
            }
            let disc: Vec<String> = r
                .tasks
                .iter()
                .map(|t| {
                    row.tasks
                        .get(t)
                        .map(|c| {
                            format!(
                                "{}/{}",
                                c.discarded,
                                c.training_demos
                                    + if row.method == "no trajectory filtering" {
                                        0
                                    } else {
                                        c.discarded
                                    }
                            )
                        })
                        .unwrap_or_default()
                })
                .collect();
            let _ = writeln!(s, " {} |", disc.join(" · "));
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "Cells: **successes/trials on the test split** (episodes nobody tuned on) with the 95 % Wilson interval; *val*: the validation split (which tuning looked at); *+w/−l p*: against full PSI with the same tracker over the same test episodes, the episodes only this row / only full PSI succeeded on and the exact McNemar p-value; *by the head* (test-time simulation rows): the same against the row's own policy selecting by its grasp head; *prefiltered* (embodiments): on the test episodes whose trajectory Simulate keeps on the ablation's robot, as the paper filters them before comparing embodiments. *discarded*: training trajectories Simulate discarded, of those available, per task in column order.\n"
    );
    s.push_str(&against_targets(&r.rows, &r.tasks));
    if !r.test_time_simulation.is_empty() {
        let _ = writeln!(
            s,
            "Test-time simulation: each candidate, best-scored first, rehearsed in psi-sim with the predicted motion until one succeeds; its cost per trial:\n\n| Table | Method | Tracker | trials | rehearsals per trial | ms per trial |\n|---|---|---|---|---|---|"
        );
        for c in &r.test_time_simulation {
            let per = |v: f64| v / c.trials.max(1) as f64;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.1} | {:.1} |",
                c.table,
                c.method,
                c.tracker,
                c.trials,
                per(c.rehearsals as f64),
                per(1000.0 * c.seconds)
            );
        }
        let _ = writeln!(s);
    }
    if !r.grasp_head.is_empty() {
        let _ = writeln!(
            s,
            "## Grasp head\n\nFull PSI's grasp probabilities against Simulate's labels of the test episodes (pairs: episodes × anchors), and the two baselines: chance (AUC 0.50, accuracy 50 %) and the *prior* (each anchor scored by how often it was feasible in the task's kept training trajectories). *top feasible*: episodes whose top-scored anchor is feasible.\n\n| Tracker | Task | pairs (feasible) | AUC | accuracy | prior AUC | prior accuracy | top feasible: head | prior |\n|---|---|---|---|---|---|---|---|---|"
        );
        let f = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or("–".into());
        for g in r.grasp_head.iter().filter(|g| g.split == "test") {
            let _ = writeln!(
                s,
                "| {} | {} | {} ({}) | {} | {:.0} % | {} | {:.0} % | {}/{} | {}/{} |",
                g.tracker,
                g.task,
                g.pairs,
                g.feasible,
                f(g.auc),
                100.0 * g.accuracy,
                f(g.prior_auc),
                100.0 * g.prior_accuracy,
                g.top_feasible.successes,
                g.top_feasible.trials,
                g.prior_top_feasible.successes,
                g.prior_top_feasible.trials
            );
        }
        let _ = writeln!(s);
    }
    let mut failures: std::collections::BTreeMap<String, usize> = Default::default();
    for t in r.trials.iter().filter(|t| !t.success) {
        *failures
            .entry(t.failure.clone().unwrap_or_default())
            .or_default() += 1;
    }
    let _ = writeln!(s, "## Failures\n");
    for (k, v) in &failures {
        let _ = writeln!(s, "- {k}: {v} trials");
    }
    let _ = writeln!(
        s,
        "\n## Policies and loss curves\n\n| Policy | samples | seconds | final L_traj | final L_grasp |\n|---|---|---|---|---|"
    );
    for p in &r.policies {
        let f = |v: Option<f64>| v.map(|v| format!("{v:.5}")).unwrap_or("–".into());
        let _ = writeln!(
            s,
            "| [{}]({}/loss.png) | {} | {:.1} | {} | {} |",
            p.key,
            relative(out, &p.checkpoint),
            p.samples,
            p.seconds,
            f(p.final_trajectory_loss),
            f(p.final_grasp_loss)
        );
    }
    if let Some(p) = r
        .policies
        .iter()
        .find(|p| p.key.contains("/filtered") && !p.key.contains("demos"))
    {
        let _ = writeln!(
            s,
            "\n![loss curve of {}]({}/loss.png)",
            p.key,
            relative(out, &p.checkpoint)
        );
    }
    let _ = writeln!(s, "\n## Pictures\n");
    for (title, file, caption) in pictures {
        let _ = writeln!(s, "### {title}\n\n![{title}]({file})\n\n{caption}\n");
    }
    s
}

fn relative(out: &Path, p: &str) -> String {
    Path::new(p)
        .strip_prefix(out)
        .map(|r| r.display().to_string())
        .unwrap_or_else(|_| p.to_string())
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
        .unwrap_or_default()
}

/// Write `results.json`, the pictures and `report.md` into `out`.
pub fn write(
    outcome: &Outcome,
    frames: &std::collections::BTreeMap<String, FirstFrame>,
    demos: &std::collections::BTreeMap<String, ObjectTrajectory>,
    out: &Path,
) -> Result<(), ReportError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let json = serde_json::to_string_pretty(&outcome.results)?;
    let tmp = out.join("results.json.tmp");
    std::fs::write(&tmp, json)
        .and_then(|_| std::fs::rename(&tmp, out.join("results.json")))
        .map_err(io(&out.join("results.json")))?;
    let robot = Robot::load(&outcome.results.config.robot).ok();
    let mut pictures = Vec::new();
    for k in &outcome.examples {
        let name = &k.prediction.name;
        let (Some(f), Some(demo)) = (frames.get(name), demos.get(name)) else {
            continue;
        };
        let verdict = if k.record.trial.success {
            "success"
        } else {
            "failure"
        };
        let task = k.prediction.task.clone().unwrap_or_default();
        let why = k
            .record
            .trial
            .reason
            .clone()
            .map(|r| format!(" ({r})"))
            .unwrap_or_default();
        let tag: String = k
            .row
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect::<String>()
            .split('-')
            .filter(|p| !p.is_empty())
            .collect::<Vec<_>>()
            .join("-");
        let stem = format!("{name}-{tag}");
        let g = format!("pictures/{stem}-grasp.png");
        grasp_picture(k, f, &out.join(&g))?;
        pictures.push((format!("{task}, {name}, {}: chosen grasp ({verdict})", k.row), g, format!("Grey: the {} candidates of the `{}` generator; {}: the chosen one (nearest anchor {}, predicted success {:.2}); yellow: u.", k.record.trial.candidates, k.record.trial.generator, if k.record.trial.success { "green" } else { "red" }, k.record.trial.chosen.as_ref().map_or(0, |c| c.anchor), k.record.trial.chosen.as_ref().map_or(0.0, |c| c.score))));
        let t = format!("pictures/{stem}-trajectory.png");
        trajectory_plot(k, demo, &out.join(&t))?;
        pictures.push((
            format!(
                "{task}, {name}, {}: predicted vs demonstrated trajectory",
                k.row
            ),
            t,
            format!("{verdict}{why}."),
        ));
        if !k.record.trial.success {
            let r = format!("pictures/{stem}-rollout.png");
            rollout_picture(k, f, demo, robot.as_ref(), &out.join(&r))?;
            pictures.push((format!("{task}, {name}, {}: the failed rollout", k.row), r, format!("Orange: the demonstration; blue: the prediction; green: what the held object did; white: the arm at five instants.{why}")));
        }
    }
    let charts = success_charts(&outcome.results, out)?;
    pictures.splice(0..0, charts);
    remove_stale_pictures(&out.join("pictures"), &pictures);
    let md = markdown(&outcome.results, out, &pictures);
    let report = out.join("report.md");
    std::fs::write(&report, md).map_err(io(&report))
}

/// A bar chart per table: each row's test success rate per task with its 95 % Wilson
/// interval.
fn success_charts(r: &Results, out: &Path) -> Result<Vec<(String, String, String)>, ReportError> {
    const COLOURS: [(u8, u8, u8); 8] = [
        (160, 160, 160),
        (255, 140, 0),
        (40, 90, 255),
        (20, 170, 60),
        (200, 60, 160),
        (120, 80, 40),
        (0, 170, 190),
        (230, 200, 0),
    ];
    let mut tables: Vec<&str> = Vec::new();
    for row in &r.rows {
        if !tables.contains(&row.table.as_str()) {
            tables.push(&row.table);
        }
    }
    let mut charts = Vec::new();
    for table in tables {
        let rows: Vec<&crate::experiment::Row> =
            r.rows.iter().filter(|x| x.table == table).collect();
        let series: Vec<psi_imitate::plot::Bars> = rows
            .iter()
            .enumerate()
            .map(|(i, row)| {
                let name = match row.table.as_str() {
                    "embodiments" => row.robot.clone(),
                    _ => format!("{} ({})", row.method, row.tracker),
                };
                let values = r
                    .tasks
                    .iter()
                    .map(|t| {
                        row.tasks.get(t).filter(|c| c.trials > 0).map(|c| {
                            (
                                c.successes as f64 / c.trials as f64,
                                c.interval[0],
                                c.interval[1],
                            )
                        })
                    })
                    .collect();
                (name, COLOURS[i % COLOURS.len()], values)
            })
            .collect();
        let file = format!("pictures/success-{}.png", table.replace(' ', "-"));
        psi_imitate::plot::bar_chart(
            &format!("{}: test success rate", capitalise(table)),
            "success rate (test split)",
            &r.tasks,
            &series,
            &out.join(&file),
        )?;
        charts.push((
            format!("Success rates: {table}"),
            file,
            "Bars: successes / trials on the test split; whiskers: the 95 % Wilson interval."
                .into(),
        ));
    }
    Ok(charts)
}

/// Delete the PNGs an earlier report left in `dir` that this one did not write (another
/// run's examples would otherwise sit beside this run's as if they were its own).
fn remove_stale_pictures(dir: &Path, written: &[(String, String, String)]) {
    let keep: std::collections::BTreeSet<&str> = written
        .iter()
        .filter_map(|(_, f, _)| f.strip_prefix("pictures/"))
        .collect();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        if name.ends_with(".png")
            && !keep.contains(name)
            && let Err(err) = std::fs::remove_file(e.path())
        {
            tracing::warn!(
                "cannot remove the stale picture {}: {err}",
                e.path().display()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::{Cell, Row};
    use crate::stats::{Paired, Rate};

    fn row(method: &str, successes: [usize; 4], p: Option<[f64; 4]>) -> Row {
        let tasks = ["pick-place", "pour", "stir", "draw"];
        Row {
            table: "ablation".into(),
            method: method.into(),
            tracker: "model".into(),
            robot: "xarm7".into(),
            tasks: tasks
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let cell = Cell {
                        successes: successes[i],
                        trials: 20,
                        interval: [0.0, 1.0],
                        validation: Rate::new(8, 8),
                        vs_full_psi: p.map(|p| Paired {
                            wins: 0,
                            losses: 0,
                            episodes: 20,
                            p_value: p[i],
                        }),
                        vs_grasp_head: None,
                        prefiltered: None,
                        discarded: 0,
                        training_demos: 12,
                    };
                    (t.to_string(), cell)
                })
                .collect(),
        }
    }

    #[test]
    fn the_report_says_which_targets_the_test_split_misses() {
        let tasks: Vec<String> = ["pick-place", "pour", "stir", "draw"]
            .map(String::from)
            .into();
        let rows = [
            row("full PSI", [19, 16, 16, 19], None),
            row(
                "naive grasp",
                [20, 10, 11, 8],
                Some([1.0, 0.07, 0.06, 0.001]),
            ),
            row(
                "no trajectory filtering",
                [19, 15, 16, 10],
                Some([1.0, 1.0, 1.0, 0.004]),
            ),
            row(
                "test-time simulation",
                [20, 19, 16, 20],
                Some([1.0, 0.25, 1.0, 1.0]),
            ),
        ];
        let s = against_targets(&rows, &tasks);
        assert!(
            s.contains("at or above on pick-place, pour, draw; below on stir (80 % against 100 %)"),
            "{s}"
        );
        assert!(s.contains("full PSI ahead of naive grasp on 3 of 4 tasks (pour, stir, draw); by the paired test on draw."), "{s}");
        assert!(s.contains("full PSI ahead of no trajectory filtering on 2 of 4 tasks (pour, draw); by the paired test on draw."), "{s}");
        assert!(s.contains("test-time simulation ahead of full PSI on 3 of 4 tasks (pick-place, pour, draw); by the paired test on none."), "{s}");
        // No full PSI row, nothing to say.
        assert!(against_targets(&rows[1..], &tasks).is_empty());
    }

    #[test]
    fn an_earlier_reports_pictures_are_removed_and_this_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["pour-1-grasp.png", "old-run-grasp.png", "notes.txt"] {
            std::fs::write(dir.path().join(f), b"x").unwrap();
        }
        let written = vec![(
            "t".to_string(),
            "pictures/pour-1-grasp.png".to_string(),
            "c".to_string(),
        )];
        remove_stale_pictures(dir.path(), &written);
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["notes.txt", "pour-1-grasp.png"]);
        // A report folder without pictures yet is no error.
        remove_stale_pictures(&dir.path().join("missing"), &written);
    }
}
