//! Pose-graph optimisation on SE(3): odometry edges between consecutive tracked frames and
//! registration ("loop") edges between frames further apart, solved by Levenberg–Marquardt.
//!
//! Conventions. A node's pose X maps the object's points at the reference frame to where
//! they are at the node's frame (camera coordinates). An edge (a, b) measures Z ≈ X_b X_a⁻¹
//! with an information matrix over left perturbations in b's coordinates, rotation first
//! (what [`crate::gicp::Registration::information`] gives). Its residual is
//! r = Log(Z X_a X_b⁻¹) ∈ ℝ⁶.
//!
//! Loop edges are uncertain: a robust (Cauchy) weight makes a wrong one cost little, and
//! one still weighing less than `prune_weight` after convergence is dropped and the graph
//! solved again, as Open3D's line process prunes edges below its threshold.
//!
//! Why LM and not Gauss–Newton: with a drifting odometry chain and stiff registration edges
//! Gauss–Newton's first step can overshoot; LM's damping keeps each step inside the region
//! where the linearisation holds.
//!
//! Two solvers sit behind [`PoseGraphSolver`]: [`SparseLevenbergMarquardt`] (factrs: sparse
//! Cholesky, ~15× faster than dense on an episode's graph; the tracker's default) and
//! [`DenseLevenbergMarquardt`] (plain nalgebra, kept as the reference the sparse one is
//! tested against).

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// One constraint between two nodes.
#[derive(Clone, Debug)]
pub struct Edge {
    pub from: usize,
    pub to: usize,
    /// Z ≈ X_to X_from⁻¹.
    pub measurement: Isometry3<f64>,
    pub information: Matrix6<f64>,
    /// Loop edges are uncertain (robust weight, prunable); odometry edges are not.
    pub uncertain: bool,
}

/// Nodes (their initial poses) and edges. Node 0 is held fixed.
#[derive(Clone, Debug, Default)]
pub struct PoseGraph {
    pub nodes: Vec<Isometry3<f64>>,
    pub edges: Vec<Edge>,
}

/// The solver's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraphSettings {
    pub max_iterations: usize,
    /// Cauchy scale on an uncertain edge's √χ².
    pub robust_scale: f64,
    /// An uncertain edge whose final weight is below this is dropped (Open3D: 0.25).
    pub prune_weight: f64,
    /// Stop when the relative cost decrease falls below this.
    pub relative_tolerance: f64,
}

impl Default for PoseGraphSettings {
    fn default() -> PoseGraphSettings {
        PoseGraphSettings {
            max_iterations: 60,
            robust_scale: 1.0,
            prune_weight: 0.25,
            relative_tolerance: 1e-9,
        }
    }
}

/// What the optimisation did.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraphSummary {
    pub iterations: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Uncertain edges dropped as outliers.
    pub pruned_edges: usize,
}

/// A pose-graph solver.
pub trait PoseGraphSolver {
    /// Optimise the nodes in place (node 0 fixed).
    fn optimize(&self, graph: &mut PoseGraph, settings: &PoseGraphSettings) -> PoseGraphSummary;
}

/// SE(3) logarithm as (ω, v), rotation first: first-order, exact for ω and the translation
/// taken as is (the edges' residuals are small; what matters is a consistent zero).
pub fn log(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// The increment exp(δ) for δ = (ω, v).
pub fn exp(d: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(d[3], d[4], d[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2])),
    )
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The adjoint of T for rotation-first twists: [[R, 0], [[t]× R, R]].
fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    a.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(skew(&t.translation.vector) * r));
    a
}

fn residual(e: &Edge, nodes: &[Isometry3<f64>]) -> (Vector6<f64>, Isometry3<f64>) {
    let err = e.measurement * nodes[e.from] * nodes[e.to].inverse();
    (log(&err), err)
}

/// Dense Levenberg–Marquardt on the normal equations (nalgebra's Cholesky): 6(N−1) unknowns,
/// a few hundred nodes per episode at most.
#[derive(Clone, Copy, Debug, Default)]
pub struct DenseLevenbergMarquardt;

impl DenseLevenbergMarquardt {
    fn weights(graph: &PoseGraph, active: &[bool], scale: f64) -> Vec<f64> {
        graph
            .edges
            .iter()
            .zip(active)
            .map(|(e, &on)| {
                if !on {
                    return 0.0;
                }
                if !e.uncertain {
                    return 1.0;
                }
                let (r, _) = residual(e, &graph.nodes);
                let chi2 = (r.transpose() * e.information * r)[0];
                1.0 / (1.0 + chi2 / (scale * scale))
            })
            .collect()
    }

    fn cost(graph: &PoseGraph, nodes: &[Isometry3<f64>], active: &[bool], scale: f64) -> f64 {
        graph
            .edges
            .iter()
            .zip(active)
            .filter(|(_, on)| **on)
            .map(|(e, _)| {
                let (r, _) = residual(e, nodes);
                let chi2 = (r.transpose() * e.information * r)[0];
                if e.uncertain {
                    scale * scale * (1.0 + chi2 / (scale * scale)).ln()
                } else {
                    chi2
                }
            })
            .sum()
    }

    fn solve(
        graph: &mut PoseGraph,
        active: &[bool],
        s: &PoseGraphSettings,
        summary: &mut PoseGraphSummary,
    ) {
        let n = graph.nodes.len();
        if n < 2 {
            return;
        }
        let dim = 6 * (n - 1);
        let mut lambda = 1e-4;
        let mut cost = Self::cost(graph, &graph.nodes, active, s.robust_scale);
        for _ in 0..s.max_iterations {
            summary.iterations += 1;
            let w = Self::weights(graph, active, s.robust_scale);
            let mut h = DMatrix::<f64>::zeros(dim, dim);
            let mut g = DVector::<f64>::zeros(dim);
            for (e, &we) in graph.edges.iter().zip(&w) {
                if we == 0.0 {
                    continue;
                }
                let (r, err) = residual(e, &graph.nodes);
                let info = e.information * we;
                // r(δ_from, δ_to) ≈ r + Ad_Z δ_from − Ad_E δ_to.
                let blocks = [(e.from, adjoint(&e.measurement)), (e.to, -adjoint(&err))];
                for (i, ji) in &blocks {
                    if *i == 0 {
                        continue;
                    }
                    let oi = 6 * (i - 1);
                    let jti = ji.transpose() * info;
                    g.fixed_rows_mut::<6>(oi).add_assign(&(jti * r));
                    for (k, jk) in &blocks {
                        if *k == 0 {
                            continue;
                        }
                        let ok = 6 * (k - 1);
                        let mut blk = h.fixed_view_mut::<6, 6>(oi, ok);
                        blk += jti * jk;
                    }
                }
            }
            let mut improved = false;
            for _ in 0..10 {
                let mut hd = h.clone();
                for i in 0..dim {
                    hd[(i, i)] += lambda * h[(i, i)].max(1e-9);
                }
                let Some(chol) = hd.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let delta = -chol.solve(&g);
                let mut trial = graph.nodes.clone();
                for i in 1..n {
                    let d = delta.fixed_rows::<6>(6 * (i - 1)).into_owned();
                    trial[i] = exp(&d) * trial[i];
                }
                let c = Self::cost(graph, &trial, active, s.robust_scale);
                if c < cost {
                    let rel = (cost - c) / cost.max(1e-300);
                    graph.nodes = trial;
                    cost = c;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = rel > s.relative_tolerance;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        summary.final_cost = cost;
    }
}

use std::ops::AddAssign;

/// Switch off the uncertain edges the robust kernel has all but ignored (weight below
/// `prune_weight`); returns how many.
fn prune(graph: &PoseGraph, active: &mut [bool], s: &PoseGraphSettings) -> usize {
    let w = DenseLevenbergMarquardt::weights(graph, active, s.robust_scale);
    let mut pruned = 0;
    for (i, e) in graph.edges.iter().enumerate() {
        if e.uncertain && active[i] && w[i] < s.prune_weight {
            active[i] = false;
            pruned += 1;
        }
    }
    pruned
}

/// The sparse solver: factrs's Levenberg–Marquardt over SE(3) variables.
///
/// factrs's between factor on variables T measures z = T_i⁻¹ T_j; with T = X⁻¹ that is
/// X_i X_j⁻¹ = Z⁻¹ for an edge Z ≈ X_j X_i⁻¹, and factrs's SE(3) tangent is rotation first,
/// like ours. Node 0 is held by a stiff prior (factrs has no constant variables).
#[derive(Clone, Copy, Debug, Default)]
pub struct SparseLevenbergMarquardt;

mod sparse {
    use factrs::containers::{FactorBuilder, Graph, Values};
    use factrs::noise::GaussianNoise;
    use factrs::optimizers::{LevenMarquardt, LevenParams, OptError, Optimizer};
    use factrs::residuals::{BetweenResidual, PriorResidual};
    use factrs::robust::Cauchy;
    use factrs::variables::{SE3, SO3};
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

    use super::{Edge, PoseGraphSettings};

    use factrs::assign_symbols;
    assign_symbols!(X: SE3);

    fn to_se3(p: &Isometry3<f64>) -> SE3 {
        let q = p.rotation.quaternion();
        let t = p.translation.vector;
        SE3::from_rot_trans(
            SO3::from_xyzw(q.i, q.j, q.k, q.w),
            factrs::linalg::Vector3::new(t.x, t.y, t.z),
        )
    }

    fn from_se3(p: &SE3) -> Isometry3<f64> {
        let (r, t) = (p.rot(), p.xyz());
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(r.w(), r.x(), r.y(), r.z())),
        )
    }

    /// Optimise `nodes` under the active `edges`; `None` if factrs cannot (the caller keeps
    /// the nodes as they are).
    pub fn solve(
        nodes: &mut [Isometry3<f64>],
        edges: &[&Edge],
        s: &PoseGraphSettings,
    ) -> Option<()> {
        let mut graph = Graph::new();
        let mut values = Values::new();
        for (k, x) in nodes.iter().enumerate() {
            values.insert(X(k as u32), to_se3(&x.inverse()));
        }
        graph.add_factor(
            FactorBuilder::new1(PriorResidual::new(to_se3(&nodes[0].inverse())), X(0))
                .noise(GaussianNoise::<6>::from_scalar_sigma(1e-8))
                .build(),
        );
        for e in edges {
            let info = factrs::linalg::Matrix6::from_fn(|i, j| e.information[(i, j)]);
            let noise = GaussianNoise::<6>::from_matrix_inf(info.as_view())?;
            let b = FactorBuilder::new2(
                BetweenResidual::new(to_se3(&e.measurement.inverse())),
                X(e.from as u32),
                X(e.to as u32),
            )
            .noise(noise);
            graph.add_factor(if e.uncertain {
                b.robust(Cauchy::new(s.robust_scale)).build()
            } else {
                b.build()
            });
        }
        let mut params = LevenParams::default();
        params.base.max_iterations = s.max_iterations;
        params.base.error_tol_relative = s.relative_tolerance;
        let mut opt: LevenMarquardt = LevenMarquardt::new(params, graph);
        let result = match opt.optimize(values) {
            Ok(v) | Err(OptError::MaxIterations(v)) => v,
            Err(_) => return None,
        };
        for (k, x) in nodes.iter_mut().enumerate() {
            *x = from_se3(result.get::<_, SE3>(X(k as u32))?).inverse();
        }
        Some(())
    }
}

impl PoseGraphSolver for SparseLevenbergMarquardt {
    fn optimize(&self, graph: &mut PoseGraph, s: &PoseGraphSettings) -> PoseGraphSummary {
        let mut active = vec![true; graph.edges.len()];
        let initial_cost =
            DenseLevenbergMarquardt::cost(graph, &graph.nodes, &active, s.robust_scale);
        let mut summary = PoseGraphSummary {
            iterations: 0,
            initial_cost,
            final_cost: initial_cost,
            pruned_edges: 0,
        };
        if graph.nodes.len() < 2 {
            return summary;
        }
        let run = |graph: &mut PoseGraph, active: &[bool], summary: &mut PoseGraphSummary| {
            let edges: Vec<&Edge> = graph
                .edges
                .iter()
                .zip(active)
                .filter(|(_, on)| **on)
                .map(|(e, _)| e)
                .collect();
            let mut nodes = graph.nodes.clone();
            if sparse::solve(&mut nodes, &edges, s).is_some() {
                let c = DenseLevenbergMarquardt::cost(graph, &nodes, active, s.robust_scale);
                // Keep the result only if it is better (it always should be).
                if c <= summary.final_cost {
                    graph.nodes = nodes;
                    summary.final_cost = c;
                }
                summary.iterations += 1;
            }
        };
        run(graph, &active, &mut summary);
        let pruned = prune(graph, &mut active, s);
        if pruned > 0 {
            summary.pruned_edges = pruned;
            summary.final_cost =
                DenseLevenbergMarquardt::cost(graph, &graph.nodes, &active, s.robust_scale);
            run(graph, &active, &mut summary);
        }
        summary
    }
}

impl PoseGraphSolver for DenseLevenbergMarquardt {
    fn optimize(&self, graph: &mut PoseGraph, s: &PoseGraphSettings) -> PoseGraphSummary {
        let mut active = vec![true; graph.edges.len()];
        let initial_cost = Self::cost(graph, &graph.nodes, &active, s.robust_scale);
        let mut summary = PoseGraphSummary {
            iterations: 0,
            initial_cost,
            final_cost: initial_cost,
            pruned_edges: 0,
        };
        Self::solve(graph, &active, s, &mut summary);
        let pruned = prune(graph, &mut active, s);
        if pruned > 0 {
            summary.pruned_edges = pruned;
            Self::solve(graph, &active, s, &mut summary);
        }
        summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(i: usize) -> Isometry3<f64> {
        let s = i as f64 / 100.0;
        Isometry3::new(
            Vector3::new(0.3 * s, 0.1 * (3.0 * s).sin(), 0.05 * s),
            Vector3::new(0.0, 0.0, 1.5 * s),
        )
    }

    #[test]
    fn registration_edges_remove_the_drift_of_biased_odometry() {
        let n = 101;
        let bias = Isometry3::new(
            Vector3::new(0.0008, -0.0004, 0.0003),
            Vector3::new(0.002, 0.001, -0.002),
        );
        let info = Matrix6::identity() * 1e4;
        let mut graph = PoseGraph::default();
        graph.nodes.push(Isometry3::identity());
        for i in 1..n {
            let z = bias * truth(i) * truth(i - 1).inverse();
            let prev = graph.nodes[i - 1];
            graph.nodes.push(z * prev);
            graph.edges.push(Edge {
                from: i - 1,
                to: i,
                measurement: z,
                information: info,
                uncertain: false,
            });
        }
        for i in 0..n {
            for off in [32, 64] {
                if i + off < n {
                    let z = truth(i + off) * truth(i).inverse();
                    graph.edges.push(Edge {
                        from: i,
                        to: i + off,
                        measurement: z,
                        information: info,
                        uncertain: true,
                    });
                }
            }
        }
        // One wrong registration edge: it must be pruned, not followed.
        graph.edges.push(Edge {
            from: 10,
            to: 42,
            measurement: Isometry3::translation(0.2, 0.0, 0.0) * truth(42) * truth(10).inverse(),
            information: info,
            uncertain: true,
        });
        let drift = |nodes: &[Isometry3<f64>]| {
            (0..n)
                .map(|i| (nodes[i].translation.vector - truth(i).translation.vector).norm())
                .fold(0.0, f64::max)
        };
        let before = drift(&graph.nodes);
        assert!(before > 0.05, "the odometry should drift: {before}");
        let mut results = Vec::new();
        for solver in [
            &DenseLevenbergMarquardt as &dyn PoseGraphSolver,
            &SparseLevenbergMarquardt,
        ] {
            let mut g = graph.clone();
            let summary = solver.optimize(&mut g, &PoseGraphSettings::default());
            let after = drift(&g.nodes);
            assert!(
                after < 0.1 * before && after < 0.006,
                "drift {before} → {after} ({summary:?})"
            );
            assert!(
                summary.pruned_edges >= 1 && summary.final_cost < summary.initial_cost,
                "{summary:?}"
            );
            results.push(g.nodes);
        }
        // The two solvers agree on the optimum.
        for (a, b) in results[0].iter().zip(&results[1]) {
            assert!(
                (a.translation.vector - b.translation.vector).norm() < 5e-4,
                "{a} vs {b}"
            );
        }
    }

    #[test]
    fn a_consistent_graph_stays_put() {
        let mut graph = PoseGraph {
            nodes: (0..5).map(truth).collect(),
            edges: Vec::new(),
        };
        for i in 1..5 {
            graph.edges.push(Edge {
                from: i - 1,
                to: i,
                measurement: truth(i) * truth(i - 1).inverse(),
                information: Matrix6::identity(),
                uncertain: false,
            });
        }
        let before = graph.nodes.clone();
        DenseLevenbergMarquardt.optimize(&mut graph, &PoseGraphSettings::default());
        for (a, b) in before.iter().zip(&graph.nodes) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        }
    }
}
