//! The paper's task criteria (DESIGN §4), applied to the object trajectory a pair executed,
//! against the demonstration it imitates. The numbers live in `configs/tasks/<task>.yaml`.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use serde::Deserialize;

/// A task's success test and its numbers.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(tag = "task", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TaskCriterion {
    /// Ends within `max_height_m` of the table, `max_distance_m` of the demonstration's final
    /// position, and `max_tilt_deg` of upright.
    PickPlace {
        max_height_m: f64,
        max_distance_m: f64,
        max_tilt_deg: f64,
    },
    /// The up axis tilts more than `min_tilt_deg` from its start, toward the start-to-goal
    /// direction (positive dot product), ending within `max_distance_m` of the final position.
    Pour {
        min_tilt_deg: f64,
        max_distance_m: f64,
    },
    /// A path longer than `min_path_m` inside the demonstration's region: a cylinder of
    /// `region_height_m` × `region_radius_m` (stir: the pot, vertical; draw: the board, along
    /// the marker's axis).
    Stir {
        min_path_m: f64,
        region_height_m: f64,
        region_radius_m: f64,
    },
    Draw {
        min_path_m: f64,
        region_height_m: f64,
        region_radius_m: f64,
    },
}

#[derive(Debug, thiserror::Error)]
#[error("`{path}`: {reason}")]
pub struct CriterionError {
    pub path: PathBuf,
    pub reason: String,
}

/// The task criteria shipped with psi, built into the binary.
const SHIPPED: [(&str, &str); 4] = [
    (
        "pick-place",
        include_str!("../../../configs/tasks/pick-place.yaml"),
    ),
    ("pour", include_str!("../../../configs/tasks/pour.yaml")),
    ("stir", include_str!("../../../configs/tasks/stir.yaml")),
    ("draw", include_str!("../../../configs/tasks/draw.yaml")),
];

impl TaskCriterion {
    /// Read `configs/tasks/<task>.yaml` style files.
    pub fn load(path: &Path) -> Result<TaskCriterion, CriterionError> {
        let text = std::fs::read_to_string(path).map_err(|e| CriterionError {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        TaskCriterion::parse(&text, path)
    }

    /// A criterion from YAML text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<TaskCriterion, CriterionError> {
        serde_saphyr::from_str(text).map_err(|e| CriterionError {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// The shipped criterion of `task` (`pick-place`, `pour`, `stir`, `draw`): the
    /// repository's `configs/tasks/<task>.yaml`, built into the binary, so a `psi` copied to
    /// a simulation worker labels with the same criteria.
    pub fn shipped(task: &str) -> Result<TaskCriterion, CriterionError> {
        let path = Path::new("configs/tasks").join(format!("{task}.yaml"));
        let (_, text) = SHIPPED
            .iter()
            .find(|(t, _)| *t == task)
            .ok_or_else(|| CriterionError {
                path: path.clone(),
                reason: format!(
                    "no shipped criterion for task `{task}` (pick-place, pour, stir, draw)"
                ),
            })?;
        TaskCriterion::parse(text, &path)
    }

    /// `None` on success, else why the executed trajectory fails the task.
    pub fn check(&self, executed: &[Isometry3<f64>], demo: &[Isometry3<f64>]) -> Option<String> {
        let (Some(end), Some(demo_end), Some(start)) =
            (executed.last(), demo.last(), executed.first())
        else {
            return Some("empty trajectory".into());
        };
        let up = |p: &Isometry3<f64>| p.rotation * Vector3::z();
        match *self {
            TaskCriterion::PickPlace {
                max_height_m,
                max_distance_m,
                max_tilt_deg,
            } => {
                let h = end.translation.z - demo.first().map_or(0.0, |d| d.translation.z);
                let d = (end.translation.vector - demo_end.translation.vector).norm();
                let tilt = up(end).angle(&Vector3::z()).to_degrees();
                if h > max_height_m {
                    Some(format!(
                        "ends {h:.3} m above where it started (max {max_height_m})"
                    ))
                } else if d > max_distance_m {
                    Some(format!(
                        "ends {d:.3} m from the demonstration's final position (max {max_distance_m})"
                    ))
                } else if tilt > max_tilt_deg {
                    Some(format!("ends tilted {tilt:.0}° (max {max_tilt_deg})"))
                } else {
                    None
                }
            }
            TaskCriterion::Pour {
                min_tilt_deg,
                max_distance_m,
            } => {
                let up0 = up(start);
                let (tilt, at) = executed
                    .iter()
                    .map(|p| (up(p).angle(&up0).to_degrees(), p))
                    .fold((0.0, start), |a, b| if b.0 > a.0 { b } else { a });
                let toward = (demo_end.translation.vector - demo[0].translation.vector).xy();
                let lean = up(at).xy();
                let d = (end.translation.vector - demo_end.translation.vector).norm();
                if tilt < min_tilt_deg {
                    Some(format!("tilts at most {tilt:.0}° (min {min_tilt_deg})"))
                } else if lean.dot(&toward) <= 0.0 {
                    Some("tilts away from the target".into())
                } else if d > max_distance_m {
                    Some(format!(
                        "ends {d:.3} m from the demonstration's final position (max {max_distance_m})"
                    ))
                } else {
                    None
                }
            }
            TaskCriterion::Stir {
                min_path_m,
                region_height_m,
                region_radius_m,
            } => {
                let region = Region::stir(demo, region_height_m, region_radius_m);
                region.path_check(executed, min_path_m)
            }
            TaskCriterion::Draw {
                min_path_m,
                region_height_m,
                region_radius_m,
            } => {
                let region = Region::draw(demo, region_height_m, region_radius_m);
                region.path_check(executed, min_path_m)
            }
        }
    }
}

/// A cylinder: `base` point, unit `axis`, height along it and radius around it.
struct Region {
    base: Point3<f64>,
    axis: Vector3<f64>,
    height: f64,
    radius: f64,
}

impl Region {
    /// The pot: vertical, its bottom 2 cm under the lowest point of the demonstration's
    /// carried part, centred on its points in that lowest band. The carried part leaves out
    /// where the object rested before it was picked up (within 5 cm of its start,
    /// horizontally): a ladle standing beside the pot rests lower than it stirs, and the pot
    /// placed by the rest would end below the stirring (by the tracked point's height above
    /// the bowl, and more where tracking drifts along the handle).
    fn stir(demo: &[Isometry3<f64>], height: f64, radius: f64) -> Region {
        const REST_M: f64 = 0.05;
        let start = demo.first().map(|p| p.translation.vector.xy());
        let carried: Vec<Isometry3<f64>> = demo
            .iter()
            .filter(|p| start.is_some_and(|s| (p.translation.vector.xy() - s).norm() > REST_M))
            .copied()
            .collect();
        Region::along(
            if carried.is_empty() { demo } else { &carried },
            -Vector3::z(),
            height,
            radius,
        )
    }

    /// The board: its far end 2 cm beyond where the marker wrote, its axis the board's normal.
    /// The marker writes with the end at its frame's origin, so its body (+z) stays on the
    /// near side: the board lies along −z of the marker while it draws, whether it lies on the
    /// table or stands up. Where the strokes span a plane, that plane's normal is the board's
    /// (a marker is held tilted).
    fn draw(demo: &[Isometry3<f64>], height: f64, radius: f64) -> Region {
        // While drawing: the demonstration's second half (it picks the marker up first).
        let half = demo.len() / 2;
        let tail = &demo[half..];
        let axis = tail
            .iter()
            .map(|p| p.rotation * Vector3::z())
            .sum::<Vector3<f64>>()
            .try_normalize(1e-9)
            .unwrap_or(Vector3::z());
        let into = -axis;
        // In contact: the run of frames within 2.5 cm of the second half's deepest point
        // towards the board, around that point (a marker standing on the table before it is
        // picked up is as deep, but another run).
        let depth = |p: &Isometry3<f64>| p.translation.vector.dot(&into);
        let deepest = (half..demo.len())
            .max_by(|&a, &b| depth(&demo[a]).total_cmp(&depth(&demo[b])))
            .unwrap_or(0);
        let near = |i: &usize| depth(&demo[*i]) > depth(&demo[deepest]) - 0.025;
        let first = (0..=deepest)
            .rev()
            .take_while(near)
            .last()
            .unwrap_or(deepest);
        let last = (deepest..demo.len())
            .take_while(near)
            .last()
            .unwrap_or(deepest);
        let contact = &demo[first..=last];
        let into = match plane_normal(contact) {
            Some(n) if n.dot(&into) < 0.0 => -n,
            Some(n) => n,
            None => into,
        };
        Region::along(contact, into, height, radius)
    }

    /// A region whose far end (along `into`) is 2 cm beyond the demonstration's extreme point.
    fn along(demo: &[Isometry3<f64>], into: Vector3<f64>, height: f64, radius: f64) -> Region {
        let depth = |p: &Isometry3<f64>| p.translation.vector.dot(&into);
        let deepest = demo.iter().map(depth).fold(f64::NEG_INFINITY, f64::max);
        let band: Vec<Vector3<f64>> = demo
            .iter()
            .filter(|p| depth(p) > deepest - height)
            .map(|p| p.translation.vector)
            .collect();
        let centre = band.iter().sum::<Vector3<f64>>() / band.len().max(1) as f64;
        // Project the centre onto the plane at the region's far end, then step back.
        let far = centre + into * (deepest + 0.02 - centre.dot(&into));
        Region {
            base: Point3::from(far - into * height),
            axis: into,
            height,
            radius,
        }
    }

    fn contains(&self, p: &Vector3<f64>) -> bool {
        let d = p - self.base.coords;
        let along = d.dot(&self.axis);
        (0.0..=self.height).contains(&along) && (d - self.axis * along).norm() <= self.radius
    }

    fn path_check(&self, executed: &[Isometry3<f64>], min: f64) -> Option<String> {
        let path: f64 = executed
            .windows(2)
            .filter(|w| {
                self.contains(&w[0].translation.vector) && self.contains(&w[1].translation.vector)
            })
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .sum();
        (path <= min).then(|| format!("moves {path:.3} m inside the target region (min {min})"))
    }
}

/// The normal of the plane `poses`' positions span: the direction they vary least in, when
/// they clearly spread in two others (else `None`: a line or a blob has no plane).
fn plane_normal(poses: &[Isometry3<f64>]) -> Option<Vector3<f64>> {
    if poses.len() < 3 {
        return None;
    }
    let mean = poses
        .iter()
        .map(|p| p.translation.vector)
        .sum::<Vector3<f64>>()
        / poses.len() as f64;
    let cov = poses.iter().fold(nalgebra::Matrix3::zeros(), |c, p| {
        let d = p.translation.vector - mean;
        c + d * d.transpose()
    }) / poses.len() as f64;
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (least, mid) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
    // Spread over more than 1 cm (std) in two directions, and 3× less in the third.
    (mid > 1e-4 && mid > 9.0 * least.max(0.0))
        .then(|| eig.eigenvectors.column(order[0]).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    }

    fn line(a: Isometry3<f64>, b: Isometry3<f64>, n: usize) -> Vec<Isometry3<f64>> {
        (0..=n)
            .map(|i| a.lerp_slerp(&b, i as f64 / n as f64))
            .collect()
    }

    #[test]
    fn pick_and_place_needs_the_place_low_and_upright() {
        let c = TaskCriterion::shipped("pick-place").unwrap();
        let demo = line(at(0.4, -0.1, 0.06), at(0.45, 0.2, 0.06), 30);
        assert_eq!(c.check(&demo, &demo), None);
        let short = line(at(0.4, -0.1, 0.06), at(0.45, 0.1, 0.06), 30);
        assert!(
            c.check(&short, &demo)
                .unwrap()
                .contains("from the demonstration's final position")
        );
        let high = line(at(0.4, -0.1, 0.06), at(0.45, 0.2, 0.3), 30);
        assert!(c.check(&high, &demo).unwrap().contains("above"));
        let tipped = Isometry3::from_parts(
            Translation3::new(0.45, 0.2, 0.06),
            UnitQuaternion::from_euler_angles(1.0, 0.0, 0.0),
        );
        assert!(
            c.check(&line(at(0.4, -0.1, 0.06), tipped, 30), &demo)
                .unwrap()
                .contains("tilted")
        );
    }

    #[test]
    fn pouring_needs_a_tilt_toward_the_target() {
        let c = TaskCriterion::shipped("pour").unwrap();
        let start = at(0.4, -0.1, 0.06);
        let above = at(0.45, 0.05, 0.15);
        // Tilting about -x leans the up axis toward +y, where the bowl is.
        let tilt = |a: f64| {
            Isometry3::from_parts(
                above.translation,
                UnitQuaternion::from_euler_angles(a, 0.0, 0.0),
            )
        };
        let mut demo = line(start, above, 20);
        demo.extend(line(above, tilt(-1.9), 20));
        demo.extend(line(tilt(-1.9), above, 20));
        assert_eq!(c.check(&demo, &demo), None);
        let mut away = line(start, above, 20);
        away.extend(line(above, tilt(1.9), 20));
        away.extend(line(tilt(1.9), above, 20));
        assert_eq!(
            c.check(&away, &demo).as_deref(),
            Some("tilts away from the target")
        );
        let mut timid = line(start, above, 20);
        timid.extend(line(above, tilt(-0.6), 20));
        assert!(c.check(&timid, &demo).unwrap().contains("tilts at most"));
    }

    fn circle(cx: f64, cy: f64, z: f64, r: f64, turns: f64) -> Vec<Isometry3<f64>> {
        (0..=60)
            .map(|i| {
                let a = i as f64 / 60.0 * turns * std::f64::consts::TAU;
                at(cx + r * a.cos(), cy + r * a.sin(), z)
            })
            .collect()
    }

    #[test]
    fn stirring_needs_a_path_inside_the_pot() {
        let c = TaskCriterion::shipped("stir").unwrap();
        let mut demo = line(at(0.4, -0.1, 0.1), at(0.5, 0.1, 0.2), 20);
        demo.extend(circle(0.5, 0.1, 0.05, 0.05, 1.5));
        assert_eq!(c.check(&demo, &demo), None);
        // The same circle 15 cm higher: above the pot.
        let mut above = line(at(0.4, -0.1, 0.1), at(0.5, 0.1, 0.2), 20);
        above.extend(circle(0.5, 0.1, 0.2, 0.05, 1.5));
        assert!(
            c.check(&above, &demo)
                .unwrap()
                .contains("inside the target region")
        );
        // A ladle tracked at its handle's middle rests beside the pot lower than it stirs: the
        // pot is where it stirred, not 2 cm under where it stood.
        let mut tall = line(at(0.4, -0.1, 0.0), at(0.5, 0.1, 0.2), 20);
        tall.extend(circle(0.5, 0.1, 0.07, 0.05, 1.5));
        assert_eq!(c.check(&tall, &tall), None);
        // Stirring 2 cm higher than the demonstration (tracking drift along the handle) is
        // still in the pot; 15 cm higher is not.
        for (dz, ok) in [(0.02, true), (0.15, false)] {
            let mut run = line(at(0.4, -0.1, 0.0), at(0.5, 0.1, 0.2), 20);
            run.extend(circle(0.5, 0.1, 0.07 + dz, 0.05, 1.5));
            assert_eq!(
                c.check(&run, &tall).is_none(),
                ok,
                "{dz} m higher: {:?}",
                c.check(&run, &tall)
            );
        }
    }

    #[test]
    fn drawing_needs_a_long_stroke_on_a_board_lying_on_the_table() {
        let c = TaskCriterion::shipped("draw").unwrap();
        // The marker stands tilted 10° (writing end down), carried over a board whose surface
        // is at z = 0.01, then zigzags on it.
        let lean = UnitQuaternion::from_euler_angles(0.0, 10f64.to_radians(), 0.0);
        let p = |x: f64, y: f64, z: f64| Isometry3::from_parts(Translation3::new(x, y, z), lean);
        let mut demo = line(p(0.45, -0.15, 0.0), p(0.45, -0.15, 0.15), 10);
        demo.extend(line(p(0.45, -0.15, 0.15), p(0.5, 0.1, 0.01), 10));
        demo.extend(line(p(0.5, 0.1, 0.01), p(0.56, 0.17, 0.01), 10));
        demo.extend(line(p(0.56, 0.17, 0.01), p(0.5, 0.24, 0.01), 10));
        demo.extend(line(p(0.5, 0.24, 0.01), p(0.56, 0.31, 0.01), 10));
        assert_eq!(c.check(&demo, &demo), None);
        // The same strokes 8 cm above the board draw nothing.
        let hover: Vec<_> = demo
            .iter()
            .map(|q| Translation3::new(0.0, 0.0, 0.08) * q)
            .collect();
        assert!(
            c.check(&hover, &demo)
                .unwrap()
                .contains("inside the target region")
        );
        // A dab on the board is too short.
        let mut dab = line(p(0.45, -0.15, 0.0), p(0.5, 0.1, 0.01), 10);
        dab.extend(line(p(0.5, 0.1, 0.01), p(0.52, 0.12, 0.01), 30));
        assert!(
            c.check(&dab, &demo)
                .unwrap()
                .contains("inside the target region")
        );
    }

    #[test]
    fn drawing_on_an_upright_board_uses_the_marker_axis() {
        let c = TaskCriterion::shipped("draw").unwrap();
        // The marker's writing end points along +x at a board at x = 0.6 (its body along −x).
        let point = UnitQuaternion::from_euler_angles(0.0, -std::f64::consts::FRAC_PI_2, 0.0);
        let p = |x: f64, y: f64, z: f64| Isometry3::from_parts(Translation3::new(x, y, z), point);
        let mut demo = line(p(0.4, -0.1, 0.15), p(0.59, -0.1, 0.15), 10);
        demo.extend(line(p(0.59, -0.1, 0.15), p(0.59, 0.15, 0.15), 30));
        assert_eq!(c.check(&demo, &demo), None);
        let mut dab = line(p(0.4, -0.1, 0.15), p(0.59, -0.1, 0.15), 10);
        dab.extend(line(p(0.59, -0.1, 0.15), p(0.59, -0.02, 0.15), 30));
        assert!(
            c.check(&dab, &demo)
                .unwrap()
                .contains("inside the target region")
        );
    }
}
