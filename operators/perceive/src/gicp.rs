//! Generalized ICP (Segal, Haehnel & Thrun 2009): plane-to-plane registration of two clouds.
//!
//! Every point carries a covariance from its k nearest neighbours, flattened to a plane
//! (eigenvalues 1, 1, ε, as Open3D and small_gicp do); a correspondence (p in the source, its
//! nearest q in the target within the correspondence distance) costs
//! eᵀ (C_q + R C_p Rᵀ)⁻¹ e with e = q − T p. Each iteration re-finds correspondences and takes
//! one Gauss–Newton step on SE(3) (left perturbation, rotation first); it stops when the
//! step is below the translation and rotation tolerances or after `max_iterations`.
//!
//! A weak **motion prior** (`motion_prior`) adds seven virtual correspondences: a rigid body
//! around the source's centroid, held where the initial guess moves it (each finer stage:
//! where the coarser one moved it), unturned. It is
//! ~1/1000 of the data's stiffness, so it decides only directions the data leave nearly
//! free — without it a 2 cm marker's spin, constrained by nothing but its noisy normals,
//! turned 0.2–0.7 rad per frame and every such step was rejected as a jump. Measured with
//! `psi perceive eval --episodes 3 --min-points 100` (640×480): draw's median centre error
//! 18.6 → 8.1 mm and rejected frames 33 % → 0 %, pick-place and pour unchanged or better.
//!
//! Neighbours for the covariances come from [`crate::knn`]'s uniform grid, correspondences
//! from kiddo's immutable k-d tree (f32 coordinates: depth is only good to ~1 mm, and f32
//! halves the memory traffic); sums are accumulated in f64.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, Vector3, Vector6};

use crate::cloud::Point;
use crate::knn::Knn;

/// Why a registration could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GicpError {
    #[error("a cloud has {0} points: too few to register (need at least {MIN_POINTS})")]
    TooFewPoints(usize),
    #[error("no correspondences within {0} m")]
    NoCorrespondences(f64),
    #[error(
        "the registration is degenerate ({0} correspondences constrain fewer than 6 degrees of freedom)"
    )]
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
    /// Directions of the normal equations weaker than this share of the strongest are left
    /// as they start (unobservable or nearly: a symmetric object's spin, a cylinder's slide
    /// along its axis when its ends are hidden).
    pub null_space: f64,
    /// Weight of the prior that holds the motion where it starts (the caller's prediction),
    /// per inlier, against a plane-to-plane correspondence's normal stiffness of ~500: small
    /// enough to leave every observed direction to the data, large enough that a direction
    /// only noise constrains — a thin cylinder's spin, which a marker's 1 cm radius and its
    /// noisy normals leave neither free nor observed — does not wander.
    pub motion_prior: f64,
}

impl Default for GicpSettings {
    fn default() -> GicpSettings {
        GicpSettings {
            neighbours: 20,
            covariance_epsilon: 1e-3,
            max_iterations: 30,
            translation_eps: 3e-4,
            rotation_eps: 3e-4,
            null_space: 1e-6,
            motion_prior: 0.5,
        }
    }
}

/// The k-d tree of a cloud's points, for nearest-point queries.
fn tree(points: &[Point]) -> Result<ImmutableKdTree<f32, 3>, GicpError> {
    ImmutableKdTree::<f32, 3>::new_from_slice(points)
        .map_err(|_| GicpError::TooFewPoints(points.len()))
}

/// A cloud ready for GICP: points, their k-d tree and their plane covariances (as normals).
pub struct GicpCloud {
    pub points: Vec<Point>,
    /// Each point's surface normal (unit): its covariance is the plane `I − (1 − ε)nnᵀ`.
    normals: Vec<Vector3<f64>>,
    /// ε of those covariances (`GicpSettings::covariance_epsilon`).
    epsilon: f64,
    tree: ImmutableKdTree<f32, 3>,
    /// Each point's k nearest neighbours (k = `graph_k`), flattened: the k-NN graph that
    /// correspondence updates walk (see [`GicpCloud::descend`]).
    graph: Vec<u32>,
    graph_k: usize,
}

impl GicpCloud {
    /// Build the tree and estimate each point's covariance from its `neighbours` nearest.
    pub fn new(points: Vec<Point>, settings: &GicpSettings) -> Result<GicpCloud, GicpError> {
        if points.len() < MIN_POINTS {
            return Err(GicpError::TooFewPoints(points.len()));
        }
        let k = settings.neighbours.clamp(3, points.len());
        let mut knn = Knn::new(&points, k);
        let mut graph = Vec::with_capacity(points.len() * k);
        let normals = points
            .iter()
            .map(|p| {
                let nn = knn.query(p);
                let start = graph.len();
                graph.extend(nn.iter().map(|n| n.1));
                graph.extend(std::iter::repeat_n(nn[0].1, k - nn.len()));
                plane_normal(&points, p, &graph[start..start + nn.len()])
            })
            .collect();
        Ok(GicpCloud {
            tree: tree(&points)?,
            points,
            normals,
            epsilon: settings.covariance_epsilon,
            graph,
            graph_k: k,
        })
    }

    /// Statistical outlier removal and GICP's preparation in one pass over one set of
    /// neighbour lists: each raw point's `outlier_neighbours` nearest (sorted) decide whether
    /// it is kept (Open3D's rule, as [`crate::outlier`]), and a kept point's first
    /// `settings.neighbours` kept ones among them are exactly its nearest in the filtered
    /// cloud (any kept point not in the list is farther than all of them); only a point with
    /// too few kept in its list is queried again. The same result as filtering, then
    /// [`GicpCloud::new`], without a second tree and second k-NN pass. Fewer than `min_points`
    /// kept is [`GicpError::TooFewPoints`] (with the count kept).
    pub fn new_filtered(
        raw: &[Point],
        outlier_neighbours: usize,
        std_ratio: f64,
        min_points: usize,
        settings: &GicpSettings,
    ) -> Result<GicpCloud, GicpError> {
        if raw.len() < MIN_POINTS.max(min_points) {
            return Err(GicpError::TooFewPoints(raw.len()));
        }
        let ks = outlier_neighbours.clamp(1, raw.len());
        let mut knn = Knn::new(raw, ks);
        let mut lists: Vec<u32> = Vec::with_capacity(raw.len() * ks);
        let mut lens = Vec::with_capacity(raw.len());
        let means: Vec<f64> = raw
            .iter()
            .map(|p| {
                let nn = knn.query(p);
                let mut sorted: Vec<(f32, u32)> = nn.to_vec();
                sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
                lists.extend(sorted.iter().map(|n| n.1));
                lens.push(sorted.len());
                sorted.iter().map(|n| (n.0 as f64).sqrt()).sum::<f64>() / sorted.len().max(1) as f64
            })
            .collect();
        let keep = crate::outlier::keep_by_mean_distance(&means, std_ratio);
        let mut index = vec![u32::MAX; raw.len()];
        let mut points = Vec::with_capacity(raw.len());
        for (i, p) in raw.iter().enumerate() {
            if keep[i] {
                index[i] = points.len() as u32;
                points.push(*p);
            }
        }
        if points.len() < MIN_POINTS.max(min_points) {
            return Err(GicpError::TooFewPoints(points.len()));
        }
        let k = settings.neighbours.clamp(3, points.len());
        let mut fallback = Knn::new(&points, k);
        let mut graph = Vec::with_capacity(points.len() * k);
        let mut offset = 0;
        let mut normals = Vec::with_capacity(points.len());
        for (i, &n) in lens.iter().enumerate() {
            let list = &lists[offset..offset + n];
            offset += n;
            if !keep[i] {
                continue;
            }
            let start = graph.len();
            graph.extend(
                list.iter()
                    .map(|&j| index[j as usize])
                    .filter(|&j| j != u32::MAX)
                    .take(k),
            );
            if graph.len() - start < k {
                graph.truncate(start);
                graph.extend(fallback.query(&raw[i]).iter().map(|n| n.1));
            }
            let found = graph.len() - start;
            graph.extend(std::iter::repeat_n(graph[start], k - found));
            normals.push(plane_normal(&points, &raw[i], &graph[start..start + found]));
        }
        Ok(GicpCloud {
            tree: tree(&points)?,
            points,
            normals,
            epsilon: settings.covariance_epsilon,
            graph,
            graph_k: k,
        })
    }

    /// A cloud whose surface normals are known (a mesh's): covariances are planes across
    /// the normals, no neighbour search needed.
    pub fn with_normals(
        points: Vec<Point>,
        normals: &[[f32; 3]],
        settings: &GicpSettings,
    ) -> Result<GicpCloud, GicpError> {
        if points.len() < MIN_POINTS {
            return Err(GicpError::TooFewPoints(points.len()));
        }
        let unit = normals
            .iter()
            .map(|n| Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64).normalize())
            .collect();
        let k = settings.neighbours.clamp(3, points.len());
        let mut knn = Knn::new(&points, k);
        let mut graph = Vec::with_capacity(points.len() * k);
        for p in &points {
            let nn = knn.query(p);
            graph.extend(nn.iter().map(|n| n.1));
            graph.extend(std::iter::repeat_n(nn[0].1, k - nn.len()));
        }
        Ok(GicpCloud {
            tree: tree(&points)?,
            points,
            normals: unit,
            epsilon: settings.covariance_epsilon,
            graph,
            graph_k: k,
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point to `q` and its squared distance (exact, by the k-d tree: a query
    /// centimetres off the surface, as a coarse stage's first iteration makes, is where a
    /// tree beats the grid).
    pub fn nearest(&self, q: &Point) -> (usize, f32) {
        let n = self
            .tree
            .query(q)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        (n.item as usize, n.distance)
    }

    /// The nearest point to `q`, walking the k-NN graph downhill from point `start`: between
    /// two GICP iterations a source point moves by well under the point spacing, so its new
    /// nearest neighbour is its old one or a neighbour of it, found in a step or two (≈ 5×
    /// cheaper than a tree query). It is the exact nearest unless the walk stops in a local
    /// minimum; a registration's first iteration and any iteration after a large step query
    /// the tree instead.
    pub fn descend(&self, q: &Point, start: usize) -> (usize, f32) {
        let d2 = |j: usize| {
            let p = &self.points[j];
            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
        };
        let (mut j, mut best) = (start, d2(start));
        loop {
            let mut next = j;
            for &nb in &self.graph[j * self.graph_k..(j + 1) * self.graph_k] {
                let d = d2(nb as usize);
                if d < best {
                    (best, next) = (d, nb as usize);
                }
            }
            if next == j {
                return (j, best);
            }
            j = next;
        }
    }
}

/// A point's surface normal from its neighbours (indices into `points`): the smallest
/// eigenvector of their covariance, in closed form, from moments about the point itself (f32 is
/// plenty at this scale: neighbours lie within millimetres of it). GICP's covariance is then
/// the plane `I − (1 − ε)nnᵀ` (eigenvalues replaced by 1, 1, ε).
fn plane_normal(points: &[Point], p: &Point, neighbours: &[u32]) -> Vector3<f64> {
    let (mut s1, mut s2) = ([0.0f32; 3], [0.0f32; 6]);
    for &j in neighbours {
        let q = &points[j as usize];
        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
        for k in 0..3 {
            s1[k] += d[k];
        }
        s2[0] += d[0] * d[0];
        s2[1] += d[0] * d[1];
        s2[2] += d[0] * d[2];
        s2[3] += d[1] * d[1];
        s2[4] += d[1] * d[2];
        s2[5] += d[2] * d[2];
    }
    let n = neighbours.len().max(1) as f32;
    let m = [s1[0] / n, s1[1] / n, s1[2] / n];
    let c = [
        s2[0] / n - m[0] * m[0],
        s2[1] / n - m[0] * m[1],
        s2[2] / n - m[0] * m[2],
        s2[3] / n - m[1] * m[1],
        s2[4] / n - m[1] * m[2],
        s2[5] / n - m[2] * m[2],
    ];
    let normal = smallest_eigenvector(&c);
    Vector3::new(normal[0] as f64, normal[1] as f64, normal[2] as f64)
}

/// The information `(C_t + R C_s Rᵀ)⁻¹` of a correspondence between two plane covariances
/// `C = I − a nnᵀ` (a = 1 − ε), given the target normal `u` and the rotated source normal `v`
/// (unit). With `B = [u v]` the sum is `2I − B diag(a_t, a_s) Bᵀ`, and Woodbury's identity
/// gives `½I + ¼ B K⁻¹ Bᵀ` with `K = diag(1/a_t, 1/a_s) − ½BᵀB` (2×2, `BᵀB = [[1, c], [c, 1]]`,
/// `c = u·v`): a few outer products instead of rotating a covariance, summing and inverting
/// a 3×3. `None` where the sum is singular (ε = 0 and parallel normals).
fn plane_pair_information(
    u: &Vector3<f64>,
    eps_t: f64,
    v: &Vector3<f64>,
    eps_s: f64,
) -> Option<Matrix3<f64>> {
    let c = u.dot(v);
    let (k11, k22) = (1.0 / (1.0 - eps_t) - 0.5, 1.0 / (1.0 - eps_s) - 0.5);
    let det = k11 * k22 - 0.25 * c * c;
    if !(det > 1e-12) || !det.is_finite() {
        return None;
    }
    let f = 0.25 / det;
    let uv = u * v.transpose();
    Some(
        Matrix3::from_diagonal_element(0.5)
            + (u * u.transpose()) * (f * k22)
            + (v * v.transpose()) * (f * k11)
            + (uv + uv.transpose()) * (f * 0.5 * c),
    )
}

/// The unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix given as
/// (xx, xy, xz, yy, yz, zz): the local surface normal. Eigenvalues in closed form
/// (trigonometric solution of the characteristic cubic), the vector as the largest cross
/// product of two rows of A − λI; ~20× faster than an iterative decomposition.
pub fn smallest_eigenvector(c: &[f32; 6]) -> [f32; 3] {
    let a = [
        c[0] as f64,
        c[1] as f64,
        c[2] as f64,
        c[3] as f64,
        c[4] as f64,
        c[5] as f64,
    ];
    let (xx, xy, xz, yy, yz, zz) = (a[0], a[1], a[2], a[3], a[4], a[5]);
    let p1 = xy * xy + xz * xz + yz * yz;
    let q = (xx + yy + zz) / 3.0;
    let p2 = (xx - q).powi(2) + (yy - q).powi(2) + (zz - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-30 {
        return [0.0, 0.0, 1.0]; // isotropic (or zero): any direction
    }
    // B = (A − qI) / p; det(B)/2 = cos(3φ).
    let (bxx, byy, bzz, bxy, bxz, byz) = (
        (xx - q) / p,
        (yy - q) / p,
        (zz - q) / p,
        xy / p,
        xz / p,
        yz / p,
    );
    let det = bxx * (byy * bzz - byz * byz) - bxy * (bxy * bzz - byz * bxz)
        + bxz * (bxy * byz - byy * bxz);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    // The smallest of the three roots q + 2p cos(φ + 2πk/3).
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let r0 = Vector3::new(xx - lambda, xy, xz);
    let r1 = Vector3::new(xy, yy - lambda, yz);
    let r2 = Vector3::new(xz, yz, zz - lambda);
    let (c01, c02, c12) = (r0.cross(&r1), r0.cross(&r2), r1.cross(&r2));
    let (n01, n02, n12) = (c01.norm_squared(), c02.norm_squared(), c12.norm_squared());
    let v = if n01 >= n02 && n01 >= n12 {
        c01 / n01.sqrt()
    } else if n02 >= n12 {
        c02 / n02.sqrt()
    } else {
        c12 / n12.sqrt()
    };
    if !v.iter().all(|x| x.is_finite()) {
        // Two equal smallest eigenvalues (a line of points): any normal to the line.
        let e = SymmetricEigen::new(Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz));
        let i = (0..3)
            .min_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]))
            .unwrap_or(0);
        let n = e.eigenvectors.column(i);
        return [n[0] as f32, n[1] as f32, n[2] as f32];
    }
    [v.x as f32, v.y as f32, v.z as f32]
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
pub fn register(
    source: &GicpCloud,
    target: &GicpCloud,
    init: &Isometry3<f64>,
    max_distance: f64,
    settings: &GicpSettings,
) -> Result<Registration, GicpError> {
    let prior = prior_body(source, init);
    register_stage(
        source,
        target,
        init,
        max_distance,
        settings,
        &prior,
        &mut Vec::new(),
    )
}

/// The motion prior's rigid body in the source's frame: the source's centroid and six
/// points one RMS radius from it along the axes.
fn body_points(source: &GicpCloud) -> [Point3<f64>; 7] {
    let n = source.points.len().max(1) as f64;
    let c = source.points.iter().fold(Vector3::zeros(), |a, p| {
        a + Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }) / n;
    let r = (source
        .points
        .iter()
        .map(|p| (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - c).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-3);
    let at = |d: Vector3<f64>| Point3::from(c + d);
    [
        at(Vector3::zeros()),
        at(Vector3::x() * r),
        at(-Vector3::x() * r),
        at(Vector3::y() * r),
        at(-Vector3::y() * r),
        at(Vector3::z() * r),
        at(-Vector3::z() * r),
    ]
}

/// Where the prior holds that body (the target's frame): moved as `init` moves its centroid,
/// not turned. A turn the data do not show is not made up, and one they show overrules it.
fn prior_body(source: &GicpCloud, init: &Isometry3<f64>) -> [Point3<f64>; 7] {
    let rest = body_points(source);
    let shift = init * rest[0] - rest[0];
    rest.map(|p| p + shift)
}

/// A step below these (metres, radians) lets the next iteration update correspondences by
/// walking the target's k-NN graph instead of querying its tree.
const WALK_TRANSLATION_M: f64 = 0.005;

const WALK_ROTATION_RAD: f64 = 0.02;

fn register_stage(
    source: &GicpCloud,
    target: &GicpCloud,
    init: &Isometry3<f64>,
    max_distance: f64,
    settings: &GicpSettings,
    prior_points: &[Point3<f64>; 7],
    nearest: &mut Vec<u32>,
) -> Result<Registration, GicpError> {
    let d2 = (max_distance * max_distance) as f32;
    let mut t = *init;
    let mut iterations = 0;
    let prior_rest = body_points(source);
    // Each source point's nearest target point at the last iteration (empty: query all).
    let mut walk = nearest.len() == source.len();
    if !walk {
        nearest.clear();
        nearest.resize(source.len(), 0);
    }
    loop {
        iterations += 1;
        let r = t.rotation.to_rotation_matrix().into_inner();
        // The normal equations in 3×3 blocks (rotation r, translation t).
        let (mut hrr, mut hrt, mut htt) = (
            Matrix3::<f64>::zeros(),
            Matrix3::<f64>::zeros(),
            Matrix3::<f64>::zeros(),
        );
        let (mut gr, mut gt) = (Vector3::<f64>::zeros(), Vector3::<f64>::zeros());
        let (mut irr, mut irt) = (Matrix3::<f64>::zeros(), Matrix3::<f64>::zeros());
        let (mut inliers, mut sq) = (0usize, 0.0f64);
        for (i, p) in source.points.iter().enumerate() {
            let q = t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let qf = [q.x as f32, q.y as f32, q.z as f32];
            let (j, dist) = if walk {
                target.descend(&qf, nearest[i] as usize)
            } else {
                target.nearest(&qf)
            };
            nearest[i] = j as u32;
            if dist > d2 {
                continue;
            }
            let tp = &target.points[j];
            let e = Vector3::new(tp[0] as f64 - q.x, tp[1] as f64 - q.y, tp[2] as f64 - q.z);
            let Some(m) = plane_pair_information(
                &target.normals[j],
                target.epsilon,
                &(r * source.normals[i]),
                source.epsilon,
            ) else {
                continue;
            };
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
        if settings.motion_prior > 0.0 {
            // The prior: seven points of a rigid body around the source's centroid (at the
            // start), spread by its RMS radius, pulled back to where they started.
            let lambda = settings.motion_prior * inliers as f64 / 7.0;
            for (p, at) in prior_points.iter().zip(&prior_rest) {
                let q = t * at;
                let e = p - q;
                let s = skew(&q.coords);
                hrr += s.transpose() * s * lambda;
                hrt -= s.transpose() * lambda;
                htt += Matrix3::identity() * lambda;
                gr += s.transpose() * e * lambda;
                gt -= e * lambda;
            }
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
        info.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&irt.transpose());
        info.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * inliers as f64));
        // The step, solved on H's eigenvectors, leaving out the directions H does not
        // constrain: a symmetric object (a bottle, a can) leaves its spin free, and solving
        // along that null space would turn it at random (the step keeps the initial spin).
        let eig = SymmetricEigen::new(h);
        let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
        if !(top > 0.0) {
            return Err(GicpError::Degenerate(inliers));
        }
        let mut delta = Vector6::<f64>::zeros();
        for i in 0..6 {
            let l = eig.eigenvalues[i];
            if l > settings.null_space * top {
                let v = eig.eigenvectors.column(i);
                delta -= v * (v.dot(&g) / l);
            }
        }
        let (w, v) = (
            Vector3::new(delta[0], delta[1], delta[2]),
            Vector3::new(delta[3], delta[4], delta[5]),
        );
        t = Isometry3::new(v, w) * t;
        walk = v.norm() < WALK_TRANSLATION_M && w.norm() < WALK_ROTATION_RAD;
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
pub fn register_coarse_to_fine(
    source: &GicpCloud,
    target: &GicpCloud,
    init: &Isometry3<f64>,
    distances: &[f64],
    settings: &GicpSettings,
) -> Result<Registration, GicpError> {
    let mut t = *init;
    let mut out = None::<Registration>;
    let mut nearest = Vec::new();
    let mut prior = prior_body(source, init);
    for (i, &d) in distances.iter().enumerate() {
        // Coarse stages only need to bring the clouds into the fine stage's basin: they stop
        // at 10× the tolerances.
        let loose;
        let stage = if i + 1 < distances.len() {
            loose = GicpSettings {
                translation_eps: settings.translation_eps * 10.0,
                rotation_eps: settings.rotation_eps * 10.0,
                ..settings.clone()
            };
            &loose
        } else {
            settings
        };
        let mut r = register_stage(source, target, &t, d, stage, &prior, &mut nearest)?;
        t = r.transform;
        // A finer stage is held where the coarser one moved the centroid (still unturned):
        // the prior's pull no longer biases the translation the data fix (a guess 1–2 cm off
        // left 0.3 mm), and a turn still has to be shown by the data.
        prior = prior_body(source, &t);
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
                    [
                        -0.06 - 0.03 + 0.03 * th.cos(),
                        b * 0.10,
                        -0.03 * th.sin().abs() - 0.01,
                    ]
                }
            };
            let noise: f32 = (rng.random::<f32>() + rng.random::<f32>() + rng.random::<f32>()
                - 1.5)
                * 0.002
                * 2.0;
            pts.push([p[0], p[1], p[2] + 0.7 + noise]);
        }
        pts
    }

    #[test]
    fn recovers_a_known_rigid_motion_of_a_noisy_cloud() {
        let settings = GicpSettings::default();
        let truth = Isometry3::new(
            Vector3::new(0.012, -0.008, 0.006),
            Vector3::new(0.05, -0.08, 0.1),
        );
        let centre = Point3::new(0.0, 0.0, 0.7);
        // The motion about the object's centre: x ↦ R (x − c) + c + t.
        let truth_c = Isometry3::from_parts(
            (centre.coords - truth.rotation * centre.coords + truth.translation.vector).into(),
            truth.rotation,
        );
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
        let r =
            register_coarse_to_fine(&src, &tgt, &Isometry3::identity(), &[0.08, 0.02], &settings)
                .unwrap();
        let centre_error = (r.transform * centre - truth_c * centre).norm();
        let angle = (r.transform.rotation.inverse() * truth_c.rotation).angle();
        assert!(centre_error < 1.5e-3, "centre error {centre_error} m");
        assert!(angle < 0.01, "rotation error {angle} rad");
        assert!(r.fitness > 0.9 && r.inlier_rmse < 0.01, "{r:?}");
    }

    #[test]
    fn closed_form_normals_match_the_iterative_decomposition() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        for _ in 0..500 {
            let v: [f32; 6] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            // A = MᵀM is symmetric positive semi-definite, like a covariance.
            let m = Matrix3::new(
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5],
                0.3 * v[0],
                0.1,
                0.02 * v[5],
            )
            .cast::<f64>();
            let a = m.transpose() * m;
            let c = [
                a[(0, 0)],
                a[(0, 1)],
                a[(0, 2)],
                a[(1, 1)],
                a[(1, 2)],
                a[(2, 2)],
            ]
            .map(|x| x as f32);
            let n = smallest_eigenvector(&c);
            let e = SymmetricEigen::new(a);
            let i = (0..3)
                .min_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]))
                .unwrap();
            let want = e.eigenvectors.column(i);
            let dot = (n[0] as f64 * want[0] + n[1] as f64 * want[1] + n[2] as f64 * want[2]).abs();
            let mut sorted = e.eigenvalues.as_slice().to_vec();
            sorted.sort_by(f64::total_cmp);
            // Where the two smallest eigenvalues are close, the eigenvector is ill-defined.
            if sorted[1] - sorted[0] > 1e-3 * sorted[2] {
                assert!(dot > 0.999, "{n:?} vs {want:?}: {sorted:?}");
            }
        }
    }

    #[test]
    fn the_closed_form_information_is_the_inverse_of_the_summed_planes() {
        let plane =
            |n: &Vector3<f64>, eps: f64| Matrix3::identity() - (1.0 - eps) * n * n.transpose();
        let mut checked = 0;
        for i in 0..200 {
            let t = i as f64 * 0.37;
            let u = Vector3::new(t.sin(), (1.3 * t).cos(), 0.4).normalize();
            // Angles from parallel to opposite, including exactly parallel.
            let v = if i % 50 == 0 {
                u
            } else {
                Vector3::new((0.7 * t).cos(), 0.2, (2.1 * t).sin()).normalize()
            };
            for (et, es) in [(1e-3, 1e-3), (1e-2, 1e-3), (0.3, 0.05)] {
                let want = (plane(&u, et) + plane(&v, es)).try_inverse().unwrap();
                let got = plane_pair_information(&u, et, &v, es).unwrap();
                assert!((got - want).norm() <= 1e-9 * want.norm(), "{got} vs {want}");
                checked += 1;
            }
        }
        assert_eq!(checked, 600);
        // ε = 0 and parallel normals: the sum is singular.
        let n = Vector3::z();
        assert!(plane_pair_information(&n, 0.0, &n, 0.0).is_none());
    }

    #[test]
    fn filtering_and_preparing_in_one_pass_equals_doing_them_in_turn() {
        let s = GicpSettings::default();
        let mut raw = noisy_object(5, 3000);
        raw.extend([[0.3, 0.3, 0.9], [-0.2, 0.1, 0.5], [0.0, 0.25, 0.75]]);
        let kept = crate::outlier::remove_statistical_outliers(&raw, 30, 2.0);
        let two = GicpCloud::new(kept, &s).unwrap();
        let one = GicpCloud::new_filtered(&raw, 30, 2.0, 500, &s).unwrap();
        assert_eq!(one.points, two.points);
        for (a, b) in one.normals.iter().zip(&two.normals) {
            assert!((a - b).norm() < 1e-4, "{a} vs {b}");
        }
        assert_eq!(
            GicpCloud::new_filtered(&raw[..400], 30, 2.0, 500, &s).err(),
            Some(GicpError::TooFewPoints(400))
        );
    }

    #[test]
    fn too_few_points_and_no_overlap_are_errors() {
        let s = GicpSettings::default();
        assert_eq!(
            GicpCloud::new(vec![[0.0; 3]; 3], &s).err(),
            Some(GicpError::TooFewPoints(3))
        );
        let a = GicpCloud::new(noisy_object(3, 200), &s).unwrap();
        let far: Vec<Point> = noisy_object(4, 200)
            .iter()
            .map(|p| [p[0] + 1.0, p[1], p[2]])
            .collect();
        let b = GicpCloud::new(far, &s).unwrap();
        assert_eq!(
            register(&a, &b, &Isometry3::identity(), 0.02, &s).err(),
            Some(GicpError::NoCorrespondences(0.02))
        );
    }
}
