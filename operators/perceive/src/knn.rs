//! Exact k-nearest-neighbour sets for the dense, even clouds a depth camera gives, on a
//! uniform grid of cells rather than a k-d tree.
//!
//! Each query gathers the points within a radius expected to hold a few more than k of them
//! and selects the k nearest; with fewer than k inside, the radius grows and the query runs
//! again. The result is the exact k-NN set (any point outside the radius is farther than the
//! k found inside it). The radius follows the cloud: points from a depth image come in scan
//! order, so each query's radius is the previous point's k-th distance, grown by a margin —
//! density varies too much over a slanted surface for one radius to suit all points.
//!
//! Why a grid: a k-d tree's radius query descends through branches to reach the few leaves a
//! 5 mm ball touches; a grid whose cells are about one radius wide finds them by arithmetic.
//! Points are stored cell by cell, and cells in x order, so the cells a query covers along x
//! are one contiguous run: 9 slices of memory per query (3 × 3 in y and z), each scanned
//! without a branch per candidate (every candidate is written, the count moves on for those
//! inside the radius). Against kiddo's unsorted radius query, statistical outlier removal of a
//! 4,905-point cloud (k = 30) takes a little over half the time (`psi perceive bench`; figures
//! in docs/benchmarks.md).

use std::num::NonZero;

use crate::cloud::Point;

/// The next radius² over the last k-th distance²: area ×1.3, so ~1.3 k points inside.
const MARGIN: f32 = 1.3;

/// At most this many cells: a cloud with far strays gets wider cells, not a huge grid.
const MAX_CELLS: usize = 1 << 21;

/// Points binned into cubic cells of side `h` over their bounding box.
struct Grid {
    origin: [f32; 3],
    inv_h: f32,
    dims: [usize; 3],
    /// Points of cell `c` (x fastest): `binned[start[c]..start[c + 1]]`, with their index.
    start: Vec<u32>,
    binned: Vec<(Point, u32)>,
}

impl Grid {
    fn new(points: &[Point], h: f32) -> Grid {
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if points.is_empty() {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        let extent = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        let mut h = if h.is_finite() && h > 0.0 {
            h
        } else {
            extent.iter().copied().fold(0.0, f32::max).max(1e-6)
        };
        let dims_for = |h: f32| extent.map(|e| ((e / h) as usize).saturating_add(1).min(1 << 20));
        while dims_for(h).iter().product::<usize>() > MAX_CELLS {
            h *= 2.0;
        }
        let dims = dims_for(h);
        let inv_h = 1.0 / h;
        let cell_of = |p: &Point| {
            let c = |a: usize| (((p[a] - lo[a]) * inv_h) as usize).min(dims[a] - 1);
            (c(2) * dims[1] + c(1)) * dims[0] + c(0)
        };
        // Counting sort by cell.
        let cells = dims.iter().product::<usize>();
        let mut start = vec![0u32; cells + 1];
        let ids: Vec<usize> = points.iter().map(cell_of).collect();
        for &c in &ids {
            start[c + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut binned = vec![([0.0f32; 3], 0u32); points.len()];
        for (i, (p, &c)) in points.iter().zip(&ids).enumerate() {
            binned[fill[c] as usize] = (*p, i as u32);
            fill[c] += 1;
        }
        Grid {
            origin: lo,
            inv_h,
            dims,
            start,
            binned,
        }
    }

    /// The squared distance from `p` to the grid box's farthest corner: a ball that large
    /// holds every point.
    fn far2(&self, p: &Point) -> f32 {
        (0..3)
            .map(|a| {
                let (lo, hi) = (
                    self.origin[a],
                    self.origin[a] + self.dims[a] as f32 / self.inv_h,
                );
                (p[a] - lo).abs().max((p[a] - hi).abs()).powi(2)
            })
            .sum::<f32>()
            * 1.01
            + f32::MIN_POSITIVE
    }

    /// Writes (squared distance, index) of every point within `r2` (squared) of `p` to
    /// `out[*len..]`, advancing `*len` (`out` grows as needed and never shrinks, so its
    /// entries are not cleared for every query).
    fn gather(&self, p: &Point, r2: f32, out: &mut Vec<(f32, u32)>, len: &mut usize) {
        let r = r2.sqrt();
        let span = |a: usize| {
            let lo = ((p[a] - r - self.origin[a]) * self.inv_h).floor();
            let hi = ((p[a] + r - self.origin[a]) * self.inv_h).floor();
            let top = (self.dims[a] - 1) as f32;
            if hi < 0.0 || lo > top {
                None
            } else {
                Some((lo.max(0.0) as usize, hi.min(top) as usize))
            }
        };
        let (Some((x0, x1)), Some((y0, y1)), Some((z0, z1))) = (span(0), span(1), span(2)) else {
            return;
        };
        for z in z0..=z1 {
            for y in y0..=y1 {
                let row = (z * self.dims[1] + y) * self.dims[0];
                let run =
                    &self.binned[self.start[row + x0] as usize..self.start[row + x1 + 1] as usize];
                // Every candidate is written and the length moves on only for those inside:
                // a third of them are, in no pattern a branch predictor could learn.
                if out.len() < *len + run.len() {
                    out.resize(*len + run.len(), (0.0, 0));
                }
                let dst = &mut out[*len..*len + run.len()];
                let mut n = 0;
                for &(q, i) in run {
                    let d = (q[0] - p[0]) * (q[0] - p[0])
                        + (q[1] - p[1]) * (q[1] - p[1])
                        + (q[2] - p[2]) * (q[2] - p[2]);
                    dst[n] = (d, i);
                    n += usize::from(d <= r2);
                }
                *len += n;
            }
        }
    }
}

/// Runs k-NN queries over one cloud.
pub struct Knn {
    grid: Grid,
    k: NonZero<usize>,
    /// Squared search radius of the next query.
    radius2: f32,
    scratch: Vec<(f32, u32)>,
}

impl Knn {
    /// Prepare k-NN queries on `points`: the cell size and first radius come from the
    /// k-th distances of a sample of 32 points.
    pub fn new(points: &[Point], k: usize) -> Knn {
        let k = NonZero::new(k.clamp(1, points.len().max(1))).unwrap_or(NonZero::<usize>::MIN);
        // A first grid sized for a surface over the two largest extents of the box (only
        // the speed of the sample's queries depends on it), then the real one.
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let mut extent = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        extent.sort_by(|a, b| b.total_cmp(a));
        let spacing = (extent[0] * extent[1] / points.len().max(1) as f32).sqrt();
        let guess = spacing * (k.get() as f32 * MARGIN / std::f32::consts::PI).sqrt();
        let mut sample = Knn {
            grid: Grid::new(points, guess),
            k,
            radius2: guess * guess,
            scratch: Vec::new(),
        };
        let step = (points.len() / 32).max(1);
        let mut kth: Vec<f32> = points
            .iter()
            .step_by(step)
            .map(|p| sample.query(p).iter().fold(0.0, |m, n| n.0.max(m)))
            .collect();
        kth.sort_by(f32::total_cmp);
        // Start from the median point's k-th distance; each query then sets the next one's.
        let radius2 = kth.get(kth.len() / 2).copied().unwrap_or(0.0) * MARGIN;
        Knn {
            grid: Grid::new(points, radius2.sqrt()),
            k,
            radius2,
            scratch: Vec::new(),
        }
    }

    /// The k nearest neighbours of `p` (itself included when it is in the cloud), as
    /// (squared distance, index), in no particular order.
    pub fn query(&mut self, p: &Point) -> &[(f32, u32)] {
        let k = self.k.get();
        let mut r2 = if self.radius2 > 0.0 {
            self.radius2
        } else {
            // A run of duplicates left a zero radius: start from one cell.
            (1.0 / self.grid.inv_h).powi(2)
        };
        let mut all2 = None;
        let found = loop {
            let mut found = 0;
            self.grid.gather(p, r2, &mut self.scratch, &mut found);
            let far2 = *all2.get_or_insert_with(|| self.grid.far2(p));
            if found >= k || r2 >= far2 {
                break found;
            }
            r2 = (r2 * 4.0).min(far2);
        };
        let near = &mut self.scratch[..found];
        let (kth, found) = if found > k {
            // Squared distances are ≥ 0, where an f32's bits order as its value does.
            near.select_nth_unstable_by_key(k - 1, |a| a.0.to_bits());
            (near[k - 1].0, k)
        } else {
            (near.iter().fold(0.0, |m, n| n.0.max(m)), found)
        };
        self.radius2 = kth * MARGIN;
        &self.scratch[..found]
    }
}

#[cfg(test)]
mod tests {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};

    use super::*;

    /// The grid's k nearest of each query (as sorted distances) are kiddo's sorted k-NN.
    fn assert_exact(pts: &[Point], queries: &[Point], k: usize) {
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(pts).unwrap();
        let mut knn = Knn::new(pts, k);
        for p in queries {
            let mut got: Vec<f32> = knn.query(p).iter().map(|n| n.0).collect();
            got.sort_by(f32::total_cmp);
            let want: Vec<f32> = tree
                .query(p)
                .nearest_n::<SquaredEuclidean<f32>>(NonZero::new(k).unwrap())
                .execute()
                .iter()
                .map(|n| n.distance)
                .collect();
            assert_eq!(got, want, "{p:?}");
        }
    }

    #[test]
    fn the_radius_shortcut_finds_exactly_the_k_nearest() {
        // An uneven cloud: a dense patch and sparse strays.
        let mut pts: Vec<Point> = (0..900)
            .map(|i| [(i % 30) as f32 * 0.002, (i / 30) as f32 * 0.002, 0.0])
            .collect();
        pts.extend((0..40).map(|i| [0.2 + i as f32 * 0.03, 0.1, (i % 3) as f32 * 0.01]));
        assert_exact(&pts, &pts, 20);
    }

    /// Duplicates, a stray kilometres off (the grid widens its cells) and queries from points
    /// outside the cloud still get the exact k nearest.
    #[test]
    fn duplicates_far_strays_and_outside_queries_get_the_exact_k_nearest() {
        let mut pts: Vec<Point> = (0..400)
            .map(|i| [(i % 20) as f32 * 0.003, (i / 20) as f32 * 0.003, 0.01])
            .collect();
        pts.extend(std::iter::repeat_n([0.03, 0.03, 0.01], 30));
        pts.push([2000.0, -1500.0, 30.0]);
        let mut queries = pts.clone();
        queries.extend([[0.5, 0.5, 0.5], [-3.0, 0.0, 0.0], [0.01, 0.01, -0.2]]);
        assert_exact(&pts, &queries, 12);
        // An empty cloud answers with no neighbours.
        assert!(Knn::new(&[], 3).query(&[0.0; 3]).is_empty());
    }
}
