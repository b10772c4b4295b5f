//! Generalized ICP (Segal, Haehnel & Thrun 2009): plane-to-plane registration of two clouds.
//!
//! Every point carries a covariance from its k nearest neighbours, flattened to a plane
//! (eigenvalues 1, 1, ε, as Open3D and small_gicp do); a correspondence (p in the source, its
//! nearest q in the target within the correspondence distance) costs
//! eᵀ (C_q + R C_p Rᵀ)⁻¹ e with e = q − T p. Each iteration re-finds correspondences and takes
//! one Gauss–Newton step on SE(3) (left perturbation, rotation first); it stops when the
//! step is below the translation and rotation tolerances or after `max_iterations`.
//!
//! Neighbour search is kiddo's immutable k-d tree (f32 coordinates: depth is only good to
//! ~1 mm, and f32 halves the tree's memory traffic); sums are accumulated in f64.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, Vector3, Vector6};

use crate::cloud::Point;

/// Why a registration could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GicpError {
    #[error("a cloud has {0} points: too few to register (need at least {MIN_POINTS})")]
    TooFewPoints(usize),
    #[error("no correspondences within {0} m")]
    NoCorrespondences(f64),
    #[error("the registration is degenerate ({0} correspondences constrain fewer than 6 degrees of freedom)")]
    Degenerate(usize),
}

/// The fewest points a cloud may have (its covariances need neighbours).
pub const MIN_POINTS: usize = 8;

/// GICP's parameters (Open3D's defaults where Open3D has one).
#[derive(Clone, Debug, PartialEq)]
pub struct GicpSettings {
    /// Neighbours per covariance (Open3D and small_gicp: 20).
    pub neighbours: usize,
    /// The smallest eigenvalue of a flattened covariance (Open3D: 1e-3).
    pub covariance_epsilon: f64,
    /// Iterations per stage (Open3D: 30).
    pub max_iterations: usize,
    /// Converged when a step moves less than this (metres) …
    pub translation_eps: f64,
    /// … and rotates less than this (radians).
    pub rotation_eps: f64,
}

impl Default for GicpSettings {
    fn default() -> GicpSettings {
        GicpSettings { neighbours: 20, covariance_epsilon: 1e-3, max_iterations: 30, translation_eps: 1e-5, rotation_eps: 1e-5 }
    }
}

/// A cloud ready for GICP: points, their k-d tree and their flattened covariances.
pub struct GicpCloud {
    pub points: Vec<Point>,
    covariances: Vec<Matrix3<f64>>,
    tree: ImmutableKdTree<f32, 3>,
}

impl GicpCloud {
    /// Build the tree and estimate each point's covariance from its `neighbours` nearest.
    pub fn new(points: Vec<Point>, settings: &GicpSettings) -> Result<GicpCloud, GicpError> {
        if points.len() < MIN_POINTS {
            return Err(GicpError::TooFewPoints(points.len()));
        }
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&points).map_err(|_| GicpError::TooFewPoints(points.len()))?;
        let k = NonZero::new(settings.neighbours.clamp(3, points.len())).unwrap_or(NonZero::<usize>::MIN);
        let eps = settings.covariance_epsilon;
        let covariances = points
            .iter()
            .map(|p| {
                let nn = tree.query(p).nearest_n::<SquaredEuclidean<f32>>(k).execute();
                let mut mean = Vector3::zeros();
                let mut outer = Matrix3::zeros();
                for n in &nn {
                    let q = &points[n.item as usize];
                    let v = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                    mean += v;
                    outer += v * v.transpose();
                }
                let n = nn.len() as f64;
                mean /= n;
                let cov = outer / n - mean * mean.transpose();
                flattened(&cov, eps)
            })
            .collect();
        Ok(GicpCloud { points, covariances, tree })
    }

    /// A cloud whose surface normals are known (a mesh's): covariances are planes across
    /// the normals, no neighbour search needed.
    pub fn with_normals(points: Vec<Point>, normals: &[[f32; 3]], settings: &GicpSettings) -> Result<GicpCloud, GicpError> {
        if points.len() < MIN_POINTS {
            return Err(GicpError::TooFewPoints(points.len()));
        }
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&points).map_err(|_| GicpError::TooFewPoints(points.len()))?;
        let covariances = normals
            .iter()
            .map(|n| {
                let n = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64).normalize();
                Matrix3::identity() - (1.0 - settings.covariance_epsilon) * n * n.transpose()
            })
            .collect();
        Ok(GicpCloud { points, covariances, tree })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point to `q` and its squared distance.
    pub fn nearest(&self, q: &Point) -> (usize, f32) {
        let n = self.tree.query(q).nearest_one::<SquaredEuclidean<f32>>().execute();
        (n.item as usize, n.distance)
    }
}

/// A covariance with its eigenvalues replaced by (1, 1, ε): the local surface as a plane.
fn flattened(cov: &Matrix3<f64>, eps: f64) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*cov);
    let (mut imin, mut vmin) = (0, f64::INFINITY);
    for i in 0..3 {
        if e.eigenvalues[i] < vmin {
            (imin, vmin) = (i, e.eigenvalues[i]);
        }
    }
    let n = e.eigenvectors.column(imin).into_owned();
    Matrix3::identity() - (1.0 - eps) * n * n.transpose()
}

/// The outcome of a registration: `transform` maps source points onto the target.
#[derive(Clone, Debug)]
pub struct Registration {
    pub transform: Isometry3<f64>,
    /// Inlier correspondences / source points (Open3D's fitness).
    pub fitness: f64,
    /// RMS distance of the inlier correspondences, metres.
    pub inlier_rmse: f64,
    pub correspondences: usize,
    pub iterations: usize,
    /// Open3D's information matrix of the alignment (rotation first), for pose graphs.
    pub information: Matrix6<f64>,
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// One stage of GICP at one correspondence distance, from `init`.
pub fn register(source: &GicpCloud, target: &GicpCloud, init: &Isometry3<f64>, max_distance: f64, settings: &GicpSettings) -> Result<Registration, GicpError> {
    let d2 = (max_distance * max_distance) as f32;
    let mut t = *init;
    let mut iterations = 0;
    loop {
        iterations += 1;
        let r = t.rotation.to_rotation_matrix().into_inner();
        // The normal equations in 3×3 blocks (rotation r, translation t).
        let (mut hrr, mut hrt, mut htt) = (Matrix3::<f64>::zeros(), Matrix3::<f64>::zeros(), Matrix3::<f64>::zeros());
        let (mut gr, mut gt) = (Vector3::<f64>::zeros(), Vector3::<f64>::zeros());
        let (mut irr, mut irt) = (Matrix3::<f64>::zeros(), Matrix3::<f64>::zeros());
        let (mut inliers, mut sq) = (0usize, 0.0f64);
        for (i, p) in source.points.iter().enumerate() {
            let q = t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let (j, dist) = target.nearest(&[q.x as f32, q.y as f32, q.z as f32]);
            if dist > d2 {
                continue;
            }
            let tp = &target.points[j];
            let e = Vector3::new(tp[0] as f64 - q.x, tp[1] as f64 - q.y, tp[2] as f64 - q.z);
            let c = target.covariances[j] + r * source.covariances[i] * r.transpose();
            let Some(m) = c.try_inverse() else { continue };
            let s = skew(&q.coords);
            let stm = s.transpose() * m;
            // J = [ [q]×, −I ]: JᵀMJ = [[SᵀMS, −SᵀM], [−MS, M]], JᵀMe = [SᵀMe, −Me].
            hrr += stm * s;
            hrt -= stm;
            htt += m;
            gr += stm * e;
            gt -= m * e;
            // Open3D's information: Σ GᵀG with G = [−[q]×, I].
            irr += s.transpose() * s;
            irt -= s.transpose();
            inliers += 1;
            sq += e.norm_squared();
        }
        if inliers == 0 {
            return Err(GicpError::NoCorrespondences(max_distance));
        }
        let mut h = Matrix6::<f64>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&hrr);
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&hrt);
        h.fixed_view_mut::<3, 3>(3, 0).copy_from(&hrt.transpose());
        h.fixed_view_mut::<3, 3>(3, 3).copy_from(&htt);
        let mut g = Vector6::<f64>::zeros();
        g.fixed_rows_mut::<3>(0).copy_from(&gr);
        g.fixed_rows_mut::<3>(3).copy_from(&gt);
        let mut info = Matrix6::<f64>::zeros();
        info.fixed_view_mut::<3, 3>(0, 0).copy_from(&irr);
        info.fixed_view_mut::<3, 3>(0, 3).copy_from(&irt);
        info.fixed_view_mut::<3, 3>(3, 0).copy_from(&irt.transpose());
        info.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * inliers as f64));
        let Some(chol) = h.cholesky() else { return Err(GicpError::Degenerate(inliers)) };
        let delta = -chol.solve(&g);
        let (w, v) = (Vector3::new(delta[0], delta[1], delta[2]), Vector3::new(delta[3], delta[4], delta[5]));
        t = Isometry3::new(v, w) * t;
        let done = w.norm() < settings.rotation_eps && v.norm() < settings.translation_eps;
        if done || iterations >= settings.max_iterations {
            return Ok(Registration {
                transform: t,
                fitness: inliers as f64 / source.len() as f64,
                inlier_rmse: (sq / inliers as f64).sqrt(),
                correspondences: inliers,
                iterations,
                information: info,
            });
        }
    }
}

/// GICP run at each correspondence distance in turn (the paper: 8 cm, then 2 cm), each stage
/// starting where the previous one ended. Iterations add up over the stages.
pub fn register_coarse_to_fine(source: &GicpCloud, target: &GicpCloud, init: &Isometry3<f64>, distances: &[f64], settings: &GicpSettings) -> Result<Registration, GicpError> {
    let mut t = *init;
    let mut out = None::<Registration>;
    for &d in distances {
        let mut r = register(source, target, &t, d, settings)?;
        t = r.transform;
        if let Some(prev) = &out {
            r.iterations += prev.iterations;
        }
        out = Some(r);
    }
    out.ok_or(GicpError::NoCorrespondences(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    /// Points on the visible faces (front, side, top) of a box 12×8×20 cm and a half cylinder beside it, 0.7 m away,
    /// with D455-like noise along z (σ 2 mm).
    fn noisy_object(seed: u64, n: usize) -> Vec<Point> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut pts = Vec::with_capacity(n);
        while pts.len() < n {
            let face: u32 = rng.random_range(0..4);
            let (a, b): (f32, f32) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let p = match face {
                0 => [a * 0.06, b * 0.10, -0.04],
                1 => [0.06, b * 0.10, a * 0.04],
                2 => [a * 0.06, -0.10, b * 0.04],
                _ => {
                    let th = a * 1.5;
                    [-0.06 - 0.03 + 0.03 * th.cos(), b * 0.10, -0.03 * th.sin().abs() - 0.01]
                }
            };
            let noise: f32 = (rng.random::<f32>() + rng.random::<f32>() + rng.random::<f32>() - 1.5) * 0.002 * 2.0;
            pts.push([p[0], p[1], p[2] + 0.7 + noise]);
        }
        pts
    }

    #[test]
    fn recovers_a_known_rigid_motion_of_a_noisy_cloud() {
        let settings = GicpSettings::default();
        let truth = Isometry3::new(Vector3::new(0.012, -0.008, 0.006), Vector3::new(0.05, -0.08, 0.1));
        let centre = Point3::new(0.0, 0.0, 0.7);
        // The motion about the object's centre: x ↦ R (x − c) + c + t.
        let truth_c = Isometry3::from_parts((centre.coords - truth.rotation * centre.coords + truth.translation.vector).into(), truth.rotation);
        // The target sees the object moved (fresh samples, fresh noise).
        let source = noisy_object(1, 3000);
        let moved: Vec<Point> = noisy_object(2, 3000)
            .iter()
            .map(|p| {
                let q = truth_c * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let src = GicpCloud::new(source, &settings).unwrap();
        let tgt = GicpCloud::new(moved, &settings).unwrap();
        let r = register_coarse_to_fine(&src, &tgt, &Isometry3::identity(), &[0.08, 0.02], &settings).unwrap();
        let centre_error = (r.transform * centre - truth_c * centre).norm();
        let angle = (r.transform.rotation.inverse() * truth_c.rotation).angle();
        assert!(centre_error < 1.5e-3, "centre error {centre_error} m");
        assert!(angle < 0.01, "rotation error {angle} rad");
        assert!(r.fitness > 0.9 && r.inlier_rmse < 0.01, "{r:?}");
    }

    #[test]
    fn too_few_points_and_no_overlap_are_errors() {
        let s = GicpSettings::default();
        assert_eq!(GicpCloud::new(vec![[0.0; 3]; 3], &s).err(), Some(GicpError::TooFewPoints(3)));
        let a = GicpCloud::new(noisy_object(3, 200), &s).unwrap();
        let far: Vec<Point> = noisy_object(4, 200).iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect();
        let b = GicpCloud::new(far, &s).unwrap();
        assert_eq!(register(&a, &b, &Isometry3::identity(), 0.02, &s).err(), Some(GicpError::NoCorrespondences(0.02)));
    }
}
