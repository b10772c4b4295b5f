//! Statistical outlier removal with Open3D's semantics (`remove_statistical_outlier`).
//!
//! For each point: the mean distance to its `neighbours` nearest points, the point itself
//! among them (distance 0), as Open3D's k-d tree returns it. Over all points: the mean m and
//! the Bessel-corrected standard deviation s of those means. A point is kept when its mean
//! distance is > 0 and < m + `std_ratio`·s.

use crate::cloud::Point;
use crate::knn::Knn;

/// The indices of the points kept, in order.
pub fn statistical_inliers(points: &[Point], neighbours: usize, std_ratio: f64) -> Vec<usize> {
    if points.len() < 2 || neighbours == 0 {
        return (0..points.len()).collect();
    }
    let mut knn = Knn::new(points, neighbours.min(points.len()));
    let means: Vec<f64> = points
        .iter()
        .map(|p| {
            let nn = knn.query(p);
            nn.iter().map(|n| (n.0 as f64).sqrt()).sum::<f64>() / nn.len().max(1) as f64
        })
        .collect();
    let keep = keep_by_mean_distance(&means, std_ratio);
    (0..points.len()).filter(|&i| keep[i]).collect()
}

/// Open3D's rule over per-point mean neighbour distances: keep 0 < d < m + ratio·s (s
/// Bessel-corrected).
pub fn keep_by_mean_distance(means: &[f64], std_ratio: f64) -> Vec<bool> {
    let n = means.len() as f64;
    let mean = means.iter().sum::<f64>() / n;
    let var = means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let threshold = mean + std_ratio * var.sqrt();
    means.iter().map(|m| *m > 0.0 && *m < threshold).collect()
}

/// The points kept by [`statistical_inliers`].
pub fn remove_statistical_outliers(
    points: &[Point],
    neighbours: usize,
    std_ratio: f64,
) -> Vec<Point> {
    statistical_inliers(points, neighbours, std_ratio)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dense_grid_keeps_its_points_and_drops_far_strays() {
        // A 20×20 grid at 1 cm, plus three strays 10–30 cm away.
        let mut pts: Vec<Point> = (0..400)
            .map(|i| [(i % 20) as f32 * 0.01, (i / 20) as f32 * 0.01, 0.7])
            .collect();
        pts.push([0.1, 0.1, 0.9]);
        pts.push([0.5, 0.1, 0.7]);
        pts.push([-0.2, -0.2, 0.8]);
        let kept = statistical_inliers(&pts, 30, 2.0);
        assert!(
            !kept.contains(&400) && !kept.contains(&401) && !kept.contains(&402),
            "strays kept"
        );
        // The grid's interior is all kept (corners have larger mean distances but stay
        // within two standard deviations).
        for i in 0..400 {
            let (x, y) = (i % 20, i / 20);
            if (3..17).contains(&x) && (3..17).contains(&y) {
                assert!(kept.contains(&i), "interior point {i} dropped");
            }
        }
    }

    #[test]
    fn matches_hand_computed_statistics_on_a_tiny_cloud() {
        // Five points on a line at 0, 1, 2, 3 and 10 (neighbours = 2: the point itself and its
        // nearest). Mean distances 0.5, 0.5, 0.5, 0.5, 3.5 → m = 1.1, s = √1.8 = 1.342;
        // threshold with ratio 1.0 = 2.44: the point at 10 goes; with ratio 3.0 (5.1) it stays.
        let pts: Vec<Point> = [0.0, 1.0, 2.0, 3.0, 10.0]
            .iter()
            .map(|&x| [x, 0.0, 0.0])
            .collect();
        let means = [0.5, 0.5, 0.5, 0.5, 3.5];
        let m = means.iter().sum::<f64>() / 5.0;
        let s = (means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!(3.5 > m + s && 0.5 < m + s);
        assert_eq!(statistical_inliers(&pts, 2, 1.0), vec![0, 1, 2, 3]);
        // With a looser ratio every point stays.
        assert_eq!(statistical_inliers(&pts, 2, 3.0), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn duplicate_points_are_dropped_as_open3d_does() {
        // Open3D keeps only points with a mean distance > 0: a point whose neighbours all
        // coincide with it is removed.
        let mut pts: Vec<Point> = (0..50).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        pts.extend([[1.0, 1.0, 1.0]; 3]);
        let kept = statistical_inliers(&pts, 3, 2.0);
        assert!(kept.iter().all(|&i| i < 50), "{kept:?}");
    }
}
