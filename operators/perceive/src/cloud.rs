//! Object point clouds from depth and masks, and the object centre u.
//!
//! Points are in the camera frame, metres, `[f32; 3]` (what the k-d trees index). A mask is
//! one byte per pixel, non-zero on the object.

use image::GrayImage;
use imageproc::distance_transform::Norm;
use nalgebra::Point3;
use psi_geometry::Pinhole;

/// A 3D point, camera frame, metres.
pub type Point = [f32; 3];

/// The mask shrunk by `radius` pixels with a square kernel (radius 1 = 3×3, 2 = 5×5): border
/// pixels, where depth mixes object and background, are dropped.
pub fn erode(mask: &[u8], width: u32, height: u32, radius: u8) -> Vec<u8> {
    let binary = |m: u8| if m != 0 { 255 } else { 0 };
    if radius == 0 {
        return mask.iter().map(|&m| binary(m)).collect();
    }
    // Erode only the mask's bounding box (plus a margin): objects cover a few percent of
    // the image.
    let (w, h) = (width as usize, height as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for (i, &m) in mask.iter().enumerate() {
        if m != 0 {
            let (x, y) = (i % w, i / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    let mut out = vec![0u8; w * h];
    if x1 < x0 {
        return out;
    }
    let r = radius as usize + 1;
    let (bx0, by0, bx1, by1) = (
        x0.saturating_sub(r),
        y0.saturating_sub(r),
        (x1 + r).min(w - 1),
        (y1 + r).min(h - 1),
    );
    let (bw, bh) = (bx1 - bx0 + 1, by1 - by0 + 1);
    let img = GrayImage::from_fn(bw as u32, bh as u32, |x, y| {
        image::Luma([binary(mask[(by0 + y as usize) * w + bx0 + x as usize])])
    });
    let eroded = imageproc::morphology::erode(&img, Norm::LInf, radius);
    // The margin keeps the crop's edges off the mask except where they are the image's
    // own edges, which the crop's erosion then treats as the whole image's does.
    for y in 0..bh {
        out[(by0 + y) * w + bx0..(by0 + y) * w + bx0 + bw]
            .copy_from_slice(&eroded.as_raw()[y * bw..(y + 1) * bw]);
    }
    out
}

/// The masked pixels' 3D points (pixels without depth are skipped).
pub fn masked_points(depth_mm: &[u16], mask: &[u8], camera: &Pinhole) -> Vec<Point> {
    let w = camera.width as usize;
    let mut out = Vec::new();
    for (i, (&d, &m)) in depth_mm.iter().zip(mask).enumerate() {
        if m != 0 && d != 0 {
            out.push(camera.pixel_point((i % w) as f32, (i / w) as f32, d as f32 * 1e-3));
        }
    }
    out
}

/// The object's points for tracking: the mask eroded by `erode_radius`, unprojected.
pub fn object_points(
    depth_mm: &[u16],
    mask: &[u8],
    camera: &Pinhole,
    erode_radius: u8,
) -> Vec<Point> {
    masked_points(
        depth_mm,
        &erode(mask, camera.width, camera.height, erode_radius),
        camera,
    )
}

/// At most `max` of `points`, spread evenly over their order (for masked points, the pixel
/// raster, so the kept ones cover the object evenly); `max` 0 keeps all. A large object at
/// 640×480 gives ~5,000 points where ~1,500 fix its pose as well; a thin one keeps all of
/// its few hundred.
pub fn subsample(points: Vec<Point>, max: usize) -> Vec<Point> {
    let n = points.len();
    if max == 0 || n <= max {
        return points;
    }
    // Point i is kept where ⌊i·max/n⌋ steps up: exactly `max` of them, evenly spaced.
    points
        .into_iter()
        .enumerate()
        .filter(|(i, _)| (i * max) % n < max)
        .map(|(_, p)| p)
        .collect()
}

/// The `q`-quantile (0..1) of sorted values, linearly interpolated (numpy's default).
pub fn quantile_sorted(sorted: &[f32], q: f64) -> f32 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let f = (pos - lo as f64) as f32;
    sorted[lo] * (1.0 - f) + sorted[hi] * f
}

/// The object centre u (paper, appendix "3D object center calculation"): erode the mask 3×3,
/// unproject, take the 5th–95th percentile box on each axis, return its centre. `None` when
/// no masked pixel has depth.
pub fn object_center(depth_mm: &[u16], mask: &[u8], camera: &Pinhole) -> Option<Point3<f32>> {
    center_of(&object_points(depth_mm, mask, camera, 1))
}

/// The centre of the 5th–95th percentile box of points.
pub fn center_of(points: &[Point]) -> Option<Point3<f32>> {
    if points.is_empty() {
        return None;
    }
    let mut c = [0.0f32; 3];
    let mut axis = Vec::with_capacity(points.len());
    for (k, ck) in c.iter_mut().enumerate() {
        axis.clear();
        axis.extend(points.iter().map(|p| p[k]));
        axis.sort_by(f32::total_cmp);
        *ck = 0.5 * (quantile_sorted(&axis, 0.05) + quantile_sorted(&axis, 0.95));
    }
    Some(Point3::from(c))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Pinhole {
        Pinhole {
            width: 64,
            height: 48,
            fx: 40.0,
            fy: 40.0,
            cx: 31.5,
            cy: 23.5,
        }
    }

    #[test]
    fn a_capped_cloud_keeps_exactly_the_cap_spread_evenly() {
        let points: Vec<Point> = (0..5000).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert_eq!(subsample(points.clone(), 0).len(), 5000);
        assert_eq!(subsample(points.clone(), 6000).len(), 5000);
        for cap in [1500, 1234, 2500, 4999] {
            let kept = subsample(points.clone(), cap);
            assert_eq!(kept.len(), cap);
            // Evenly: consecutive kept points are ⌊n/cap⌋ or ⌈n/cap⌉ apart.
            let (lo, hi) = (5000 / cap, 5000_usize.div_ceil(cap));
            for w in kept.windows(2) {
                let gap = (w[1][0] - w[0][0]) as usize;
                assert!(gap == lo || gap == hi, "cap {cap}: gap {gap}");
            }
        }
    }

    #[test]
    fn center_of_a_known_box_face() {
        // A fronto-parallel face of a box, 0.8 m away, pixels 20..44 × 14..34.
        let cam = camera();
        let mut depth = vec![0u16; 64 * 48];
        let mut mask = vec![0u8; 64 * 48];
        for v in 14..34 {
            for u in 20..44 {
                depth[v * 64 + u] = 800;
                mask[v * 64 + u] = 1;
            }
        }
        let c = object_center(&depth, &mask, &cam).unwrap();
        // Eroded 3×3 → pixels 21..43 × 15..33, centred on pixel coordinates (31.5, 23.5).
        let expect = cam.pixel_point(31.5, 23.5, 0.8);
        for k in 0..3 {
            assert!((c[k] - expect[k]).abs() < 1e-5, "{c:?} vs {expect:?}");
        }
        // Erosion dropped the border: a single-pixel-wide mask leaves nothing.
        let line: Vec<u8> = (0..64 * 48).map(|i| (i / 64 == 10) as u8).collect();
        assert!(object_center(&depth, &line, &cam).is_none());
    }

    #[test]
    fn cropped_erosion_matches_whole_image_erosion() {
        let (w, h) = (64u32, 48u32);
        let mask: Vec<u8> = (0..w * h)
            .map(|i| {
                ((i % w) as i32 - 30).pow(2) + ((i / w) as i32 - 20).pow(2) < 150
                    || (i % w < 6 && i / w > 30)
            })
            .map(|b| b as u8)
            .collect();
        for r in [1u8, 2] {
            let img = GrayImage::from_fn(w, h, |x, y| {
                image::Luma([if mask[(y * w + x) as usize] != 0 {
                    255
                } else {
                    0
                }])
            });
            let want = imageproc::morphology::erode(&img, Norm::LInf, r).into_raw();
            let got = erode(&mask, w, h, r);
            let differ = got.iter().zip(&want).filter(|(a, b)| a != b).count();
            assert!(
                differ == 0 && want.iter().any(|&p| p != 0),
                "radius {r}: {differ} pixels differ"
            );
        }
    }

    #[test]
    fn percentile_box_ignores_a_few_far_outliers() {
        let mut pts: Vec<Point> = (0..100)
            .map(|i| [(i % 10) as f32 * 0.01, (i / 10) as f32 * 0.01, 1.0])
            .collect();
        pts.push([5.0, 5.0, 9.0]);
        pts.push([-5.0, 5.0, 9.0]);
        let c = center_of(&pts).unwrap();
        assert!(
            (c.x - 0.045).abs() < 2e-3 && (c.y - 0.045).abs() < 2e-3 && (c.z - 1.0).abs() < 1e-6,
            "{c:?}"
        );
    }

    #[test]
    fn project_inverts_unproject() {
        let cam = camera();
        let p = cam.pixel_point(10.0, 7.0, 1.3);
        let (u, v) = cam.project(&Point3::new(p[0], p[1], p[2]));
        assert!((u - 10.0).abs() < 1e-4 && (v - 7.0).abs() < 1e-4);
    }
}
