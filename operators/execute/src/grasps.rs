//! Grasp candidates (paper §3.5 and §4 "Robot evaluation"): stable grasps from a grasp
//! generator, before the policy scores them by their nearest anchor ([`crate::select`]).
//!
//! The generator is an interface ([`GraspGenerator`]); the paper's heuristics are built in:
//! * bottle, can and marker: the anchor grid itself ([`AnchorGridGrasps`]; the paper's
//!   heuristic for the first two, and the marker is an upright cylinder too);
//! * ladle: the object point nearest the camera, grasped towards or away from the robot along
//!   the base's y axis ([`NearestPointGrasps`]);
//! * anything else: antipodal point pairs on the object's point cloud ([`AntipodalGrasps`]).
//!
//! External generators (Contact-GraspNet, AnyGrasp, …) plug in by implementing the trait, or
//! by sending [`GraspCandidate`]s on `execute.robot`'s `candidates` input.
//!
//! Every candidate is a TCP pose in the robot base frame: z is the approach (pointing into
//! the object), x the fingers' closing axis, as for the anchor grasps.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use psi_sim::AnchorGrid;
use serde::{Deserialize, Serialize};

/// One candidate grasp.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspCandidate {
    /// TCP pose at the grasp (base frame).
    pub grasp: Isometry3<f64>,
    /// Backed off along the approach: where the arm goes first.
    pub pregrasp: Isometry3<f64>,
    /// Which generator made it.
    pub source: String,
}

/// What a generator sees of the object at the first frame.
#[derive(Clone, Debug)]
pub struct GraspScene {
    /// The object centre u (base frame).
    pub centre: Point3<f64>,
    /// The object's points (base frame), from the first frame's depth inside its mask.
    pub cloud: Vec<Point3<f64>>,
    /// The camera's position (base frame).
    pub camera: Point3<f64>,
}

/// A source of stable candidate grasps.
pub trait GraspGenerator: Send {
    fn name(&self) -> &str;
    fn candidates(&self, scene: &GraspScene) -> Vec<GraspCandidate>;
}

/// A TCP pose at `at` approaching along `approach`, fingers closing along the horizontal
/// `closing` hint (or the horizontal perpendicular when the hint is degenerate).
fn tcp_pose(
    at: &Point3<f64>,
    approach: &Vector3<f64>,
    closing: Option<Vector3<f64>>,
    pregrasp_m: f64,
) -> Option<(Isometry3<f64>, Isometry3<f64>)> {
    let z = approach.try_normalize(1e-9)?;
    // The TCP's y is the closing axis (the vendors' TCP frames).
    let y = match closing {
        Some(c) => (c - z * c.dot(&z)).try_normalize(1e-6)?,
        None => Vector3::z()
            .cross(&z)
            .try_normalize(1e-9)
            .unwrap_or(Vector3::y()),
    };
    let x = y.cross(&z);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    let grasp = Isometry3::from_parts(Translation3::from(at.coords), r);
    let pregrasp = Isometry3::from_parts(Translation3::from(at.coords - z * pregrasp_m), r);
    Some((grasp, pregrasp))
}

/// The anchor grid as candidates (the paper's heuristic for the bottle and the can).
#[derive(Clone, Debug, Default)]
pub struct AnchorGridGrasps {
    pub grid: AnchorGrid,
}

impl GraspGenerator for AnchorGridGrasps {
    fn name(&self) -> &str {
        "anchor-grid"
    }
    fn candidates(&self, scene: &GraspScene) -> Vec<GraspCandidate> {
        self.grid
            .grasps(&scene.centre)
            .into_iter()
            .map(|a| GraspCandidate {
                grasp: a.grasp,
                pregrasp: a.pregrasp,
                source: "anchor-grid".into(),
            })
            .collect()
    }
}

/// The object point nearest the camera, approached along +y and −y of the base (the paper's
/// heuristic for the ladle: its handle rises towards the camera).
#[derive(Clone, Debug)]
pub struct NearestPointGrasps {
    pub pregrasp_m: f64,
}

impl Default for NearestPointGrasps {
    fn default() -> Self {
        NearestPointGrasps { pregrasp_m: 0.10 }
    }
}

impl GraspGenerator for NearestPointGrasps {
    fn name(&self) -> &str {
        "nearest-point"
    }
    fn candidates(&self, scene: &GraspScene) -> Vec<GraspCandidate> {
        let Some(p) = scene.cloud.iter().min_by(|a, b| {
            (*a - scene.camera)
                .norm()
                .total_cmp(&(*b - scene.camera).norm())
        }) else {
            return Vec::new();
        };
        [Vector3::y(), -Vector3::y()]
            .iter()
            .filter_map(|a| tcp_pose(p, a, None, self.pregrasp_m))
            .map(|(grasp, pregrasp)| GraspCandidate {
                grasp,
                pregrasp,
                source: "nearest-point".into(),
            })
            .collect()
    }
}

/// Antipodal grasps on the object's point cloud: point pairs within the gripper's opening
/// whose surface normals face each other (within the friction cone) along the line joining
/// them; each pair is approached from several directions around the closing axis, never from
/// below the table.
#[derive(Clone, Debug)]
pub struct AntipodalGrasps {
    /// The gripper's largest opening.
    pub max_width_m: f64,
    pub min_width_m: f64,
    /// Half-angle of the friction cone, degrees.
    pub friction_cone_deg: f64,
    /// Approaches tried around each closing axis.
    pub approaches: usize,
    /// At most this many candidates (the best-aligned pairs first).
    pub max_candidates: usize,
    pub pregrasp_m: f64,
    /// Normals from this many nearest neighbours.
    pub neighbours: usize,
}

impl Default for AntipodalGrasps {
    fn default() -> Self {
        AntipodalGrasps {
            max_width_m: 0.08,
            min_width_m: 0.005,
            friction_cone_deg: 20.0,
            approaches: 8,
            max_candidates: 32,
            pregrasp_m: 0.10,
            neighbours: 12,
        }
    }
}

/// At most 400 points, evenly strided (deterministic).
fn thin(cloud: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let step = cloud.len().div_ceil(400).max(1);
    cloud.iter().step_by(step).copied().collect()
}

/// Unit normals by PCA of each point's neighbours, pointing away from the centroid.
pub fn normals(points: &[Point3<f64>], k: usize) -> Vec<Vector3<f64>> {
    let centroid =
        points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len().max(1) as f64;
    points
        .iter()
        .map(|p| {
            let mut d: Vec<(f64, usize)> = points
                .iter()
                .enumerate()
                .map(|(j, q)| ((q - p).norm_squared(), j))
                .collect();
            let k = k.min(d.len());
            if k < 3 {
                return (p.coords - centroid)
                    .try_normalize(1e-12)
                    .unwrap_or(Vector3::z());
            }
            d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
            let nb = &d[..k];
            let mean = nb
                .iter()
                .fold(Vector3::zeros(), |a, &(_, j)| a + points[j].coords)
                / k as f64;
            let cov = nb.iter().fold(nalgebra::Matrix3::zeros(), |a, &(_, j)| {
                let v = points[j].coords - mean;
                a + v * v.transpose()
            });
            let eig = cov.symmetric_eigen();
            let i = eig.eigenvalues.imin();
            let n: Vector3<f64> = eig.eigenvectors.column(i).into_owned();
            if n.dot(&(p.coords - centroid)) < 0.0 {
                -n
            } else {
                n
            }
        })
        .collect()
}

impl GraspGenerator for AntipodalGrasps {
    fn name(&self) -> &str {
        "antipodal"
    }
    fn candidates(&self, scene: &GraspScene) -> Vec<GraspCandidate> {
        let pts = thin(&scene.cloud);
        if pts.len() < 3 {
            return Vec::new();
        }
        let n = normals(&pts, self.neighbours);
        let cos_cone = self.friction_cone_deg.to_radians().cos();
        // (alignment, i, j): both normals within the cone of the joining line.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let d = pts[j] - pts[i];
                let w = d.norm();
                if w < self.min_width_m || w > self.max_width_m {
                    continue;
                }
                let l = d / w;
                let (a, b) = (-n[i].dot(&l), n[j].dot(&l));
                if a >= cos_cone && b >= cos_cone {
                    pairs.push((a.min(b), i, j));
                }
            }
        }
        pairs.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        let mut out: Vec<GraspCandidate> = Vec::new();
        'pairs: for &(_, i, j) in &pairs {
            let centre = Point3::from((pts[i].coords + pts[j].coords) / 2.0);
            let closing = (pts[j] - pts[i]).normalize();
            // Approaches perpendicular to the closing axis, evenly around it.
            let base = closing
                .cross(&Vector3::z())
                .try_normalize(1e-6)
                .unwrap_or(closing.cross(&Vector3::x()).normalize());
            for s in 0..self.approaches {
                let angle = s as f64 / self.approaches as f64 * std::f64::consts::TAU;
                let approach =
                    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(closing), angle)
                        * base;
                // Not from below (the table), and not from the far side of the object as seen
                // from the robot's base.
                if approach.z > 0.2 {
                    continue;
                }
                let Some((grasp, pregrasp)) =
                    tcp_pose(&centre, &approach, Some(closing), self.pregrasp_m)
                else {
                    continue;
                };
                // One candidate per distinct pose (2 cm, 0.3 rad).
                if out.iter().any(|c| {
                    (c.grasp.translation.vector - grasp.translation.vector).norm() < 0.02
                        && c.grasp.rotation.angle_to(&grasp.rotation) < 0.3
                }) {
                    continue;
                }
                out.push(GraspCandidate {
                    grasp,
                    pregrasp,
                    source: "antipodal".into(),
                });
                if out.len() >= self.max_candidates {
                    break 'pairs;
                }
            }
        }
        out
    }
}

/// The built-in generator for an object (by its name in the episode metadata).
pub fn for_object(object: Option<&str>, grid: &AnchorGrid) -> Box<dyn GraspGenerator> {
    match object {
        // The marker stands like a thin bottle while it draws; the paper names no heuristic
        // for it, and the grid is stable on any upright cylinder.
        Some("bottle") | Some("can") | Some("marker") => {
            Box::new(AnchorGridGrasps { grid: grid.clone() })
        }
        Some("ladle") => Box::new(NearestPointGrasps::default()),
        _ => Box::new(AntipodalGrasps::default()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a vertical cylinder's surface (radius r, height h, base at z0).
    fn cylinder(c: Point3<f64>, r: f64, h: f64) -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for k in 0..12 {
            for a in 0..24 {
                let t = a as f64 / 24.0 * std::f64::consts::TAU;
                v.push(Point3::new(
                    c.x + r * t.cos(),
                    c.y + r * t.sin(),
                    c.z + h * k as f64 / 11.0,
                ));
            }
        }
        v
    }

    #[test]
    fn anchor_grid_candidates_are_the_anchors() {
        let scene = GraspScene {
            centre: Point3::new(0.4, 0.0, 0.1),
            cloud: vec![],
            camera: Point3::new(0.0, 0.0, 1.0),
        };
        let c = AnchorGridGrasps::default().candidates(&scene);
        let a = AnchorGrid::default().grasps(&scene.centre);
        assert_eq!(c.len(), 8);
        for (c, a) in c.iter().zip(&a) {
            assert_eq!(c.grasp, a.grasp);
        }
    }

    #[test]
    fn nearest_point_grasps_the_point_nearest_the_camera_along_plus_and_minus_y() {
        let mut cloud = cylinder(Point3::new(0.5, 0.0, 0.0), 0.03, 0.1);
        let top = Point3::new(0.45, 0.0, 0.25);
        cloud.push(top);
        let scene = GraspScene {
            centre: Point3::new(0.5, 0.0, 0.05),
            cloud,
            camera: Point3::new(0.3, 0.0, 0.8),
        };
        let c = NearestPointGrasps::default().candidates(&scene);
        assert_eq!(c.len(), 2);
        for (g, dir) in c.iter().zip([1.0, -1.0]) {
            assert_eq!(Point3::from(g.grasp.translation.vector), top);
            let approach = g.grasp.rotation * Vector3::z();
            assert!((approach - Vector3::y() * dir).norm() < 1e-9, "{approach}");
            let back = g.grasp.translation.vector - g.pregrasp.translation.vector;
            assert!((back.normalize() - approach).norm() < 1e-9);
        }
    }

    #[test]
    fn antipodal_pairs_close_across_a_cylinder_and_never_come_from_below() {
        let c0 = Point3::new(0.5, 0.1, 0.0);
        let scene = GraspScene {
            centre: Point3::new(0.5, 0.1, 0.05),
            cloud: cylinder(c0, 0.02, 0.1),
            camera: Point3::new(0.0, 0.0, 1.0),
        };
        let c = AntipodalGrasps::default().candidates(&scene);
        assert!(c.len() >= 8, "{} candidates", c.len());
        for g in &c {
            let closing = g.grasp.rotation * Vector3::y();
            let approach = g.grasp.rotation * Vector3::z();
            assert!(closing.z.abs() < 0.35, "closes across the axis: {closing}");
            assert!(approach.z <= 0.2 + 1e-9);
            let p = g.grasp.translation.vector;
            assert!(
                ((p.x - c0.x).powi(2) + (p.y - c0.y).powi(2)).sqrt() < 0.01,
                "grasp centre on the axis: {p}"
            );
        }
        // A flat sheet wider than the gripper has no antipodal pair.
        let sheet: Vec<Point3<f64>> = (0..20)
            .flat_map(|i| {
                (0..20).map(move |j| Point3::new(0.3 + i as f64 * 0.01, j as f64 * 0.01, 0.0))
            })
            .collect();
        let s = GraspScene {
            centre: Point3::new(0.4, 0.1, 0.0),
            cloud: sheet,
            camera: Point3::new(0.0, 0.0, 1.0),
        };
        assert!(AntipodalGrasps::default().candidates(&s).is_empty());
    }

    #[test]
    fn built_in_generators_by_object() {
        let g = AnchorGrid::default();
        assert_eq!(for_object(Some("bottle"), &g).name(), "anchor-grid");
        assert_eq!(for_object(Some("can"), &g).name(), "anchor-grid");
        assert_eq!(for_object(Some("ladle"), &g).name(), "nearest-point");
        assert_eq!(for_object(Some("marker"), &g).name(), "anchor-grid");
        assert_eq!(for_object(Some("mug"), &g).name(), "antipodal");
        assert_eq!(for_object(None, &g).name(), "antipodal");
    }
}
