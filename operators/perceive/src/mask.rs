//! Object masks where the source gives none: from a prompt pixel in the first frame, and
//! carried from frame to frame by the tracked motion.
//!
//! - [`from_prompt`]: the table plane by RANSAC, then region growing from the prompt pixel
//!   over pixels above the plane whose depth is continuous with their neighbour's.
//! - [`propagate`]: the previous mask's points moved by the predicted motion and projected
//!   into the next frame (where the depth there agrees) seed a region grown by depth
//!   connectivity, kept inside the projected footprint dilated by two pixels and above the
//!   table plane (so it can follow the object's new outline but not run onto the table).
//!   Depth alone cannot part the object from the hand holding it; the paper uses a learned
//!   video segmenter (Cutie) for that, and masks from the source are preferred.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use psi_geometry::Pinhole;

/// Why no mask could be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MaskError {
    #[error("prompt pixel ({0}, {1}) is outside the {2}×{3} image")]
    Outside(u32, u32, u32, u32),
    #[error("prompt pixel ({0}, {1}) has no depth")]
    NoDepth(u32, u32),
    #[error("no table plane found (fewer than {0} points agree on one)")]
    NoPlane(usize),
    #[error("prompt pixel ({0}, {1}) is on the table plane, not on an object above it")]
    OnTable(u32, u32),
}

/// A plane n·x + d = 0 with n pointing towards the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub normal: Vector3<f32>,
    pub d: f32,
}

impl Plane {
    /// Signed height above the plane (positive on the camera's side).
    pub fn height(&self, p: &[f32; 3]) -> f32 {
        self.normal.dot(&Vector3::new(p[0], p[1], p[2])) + self.d
    }
}

fn point_at(depth_mm: &[u16], camera: &Pinhole, i: usize) -> Option<[f32; 3]> {
    let d = depth_mm[i];
    let w = camera.width as usize;
    (d != 0).then(|| camera.pixel_point((i % w) as f32, (i / w) as f32, d as f32 * 1e-3))
}

/// The dominant plane of the depth image (the table) by RANSAC over a pixel grid, refined by
/// least squares on its inliers; deterministic for a seed.
pub fn table_plane(
    depth_mm: &[u16],
    camera: &Pinhole,
    inlier_m: f32,
    seed: u64,
) -> Result<Plane, MaskError> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let pts: Vec<[f32; 3]> = (0..h)
        .step_by(4)
        .flat_map(|v| (0..w).step_by(4).map(move |u| v * w + u))
        .filter_map(|i| point_at(depth_mm, camera, i))
        .collect();
    let min_inliers = 100.min(pts.len() / 4).max(3);
    if pts.len() < 3 {
        return Err(MaskError::NoPlane(min_inliers));
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let v = |p: &[f32; 3]| Vector3::new(p[0], p[1], p[2]);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..300 {
        let (a, b, c) = (
            v(&pts[rng.random_range(0..pts.len())]),
            v(&pts[rng.random_range(0..pts.len())]),
            v(&pts[rng.random_range(0..pts.len())]),
        );
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-9 {
            continue;
        }
        let mut n = n.normalize();
        if n.dot(&a) > 0.0 {
            n = -n; // towards the camera at the origin
        }
        let plane = Plane {
            normal: n,
            d: -n.dot(&a),
        };
        let count = pts
            .iter()
            .filter(|p| plane.height(p).abs() < inlier_m)
            .count();
        if best.is_none_or(|(c, _)| count > c) {
            best = Some((count, plane));
        }
    }
    let Some((count, plane)) = best else {
        return Err(MaskError::NoPlane(min_inliers));
    };
    if count < min_inliers {
        return Err(MaskError::NoPlane(min_inliers));
    }
    // Least squares on the inliers: the normal is the covariance's smallest eigenvector.
    let inl: Vec<Vector3<f32>> = pts
        .iter()
        .filter(|p| plane.height(p).abs() < inlier_m)
        .map(v)
        .collect();
    let mean = inl.iter().sum::<Vector3<f32>>() / inl.len() as f32;
    let cov = inl
        .iter()
        .fold(nalgebra::Matrix3::<f32>::zeros(), |acc, p| {
            acc + (p - mean) * (p - mean).transpose()
        });
    let e = cov.symmetric_eigen();
    let imin = (0..3)
        .min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]))
        .unwrap_or(2);
    let mut n = e.eigenvectors.column(imin).into_owned().normalize();
    if n.dot(&plane.normal) < 0.0 {
        n = -n;
    }
    Ok(Plane {
        normal: n,
        d: -n.dot(&mean),
    })
}

/// Grow a region from `seeds` over 4-neighbours whose depth differs by less than
/// `continuity_m` and for which `allowed(pixel, point)` holds.
fn grow(
    depth_mm: &[u16],
    camera: &Pinhole,
    seeds: &[usize],
    continuity_m: f32,
    allowed: impl Fn(usize, &[f32; 3]) -> bool,
) -> Vec<u8> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut mask = vec![0u8; w * h];
    let mut queue: VecDeque<usize> = VecDeque::new();
    for &s in seeds {
        if mask[s] == 0 {
            mask[s] = 255;
            queue.push_back(s);
        }
    }
    let step = (continuity_m * 1000.0) as i32;
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % w, i / w);
        let d = depth_mm[i] as i32;
        let mut visit = |j: usize| {
            if mask[j] != 0 || depth_mm[j] == 0 || (depth_mm[j] as i32 - d).abs() > step {
                return;
            }
            if let Some(p) = point_at(depth_mm, camera, j)
                && allowed(j, &p)
            {
                mask[j] = 255;
                queue.push_back(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < w {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - w);
        }
        if y + 1 < h {
            visit(i + w);
        }
    }
    mask
}

/// The object under a prompt pixel: the connected region above the table plane (by more than
/// 1.5 cm, depth continuous within 1 cm between neighbours).
pub fn from_prompt(
    depth_mm: &[u16],
    camera: &Pinhole,
    pixel: (u32, u32),
    seed: u64,
) -> Result<Vec<u8>, MaskError> {
    let (u, v) = pixel;
    if u >= camera.width || v >= camera.height {
        return Err(MaskError::Outside(u, v, camera.width, camera.height));
    }
    let i = (v * camera.width + u) as usize;
    let p = point_at(depth_mm, camera, i).ok_or(MaskError::NoDepth(u, v))?;
    let plane = table_plane(depth_mm, camera, 0.01, seed)?;
    if plane.height(&p) < 0.015 {
        return Err(MaskError::OnTable(u, v));
    }
    Ok(grow(depth_mm, camera, &[i], 0.01, |_, q| {
        plane.height(q) > 0.015
    }))
}

/// The region grown from `seeds` over depth-continuous pixels more than `min_height_m` above
/// the plane (the object together with the hand holding it).
pub fn grow_above(
    depth_mm: &[u16],
    camera: &Pinhole,
    seeds: &[usize],
    plane: &Plane,
    min_height_m: f32,
    continuity_m: f32,
) -> Vec<u8> {
    grow(depth_mm, camera, seeds, continuity_m, |_, q| {
        plane.height(q) > min_height_m
    })
}

/// The previous frame's mask carried into the next frame by `step` (the object's predicted
/// motion between the two frames, camera frame).
pub fn propagate(
    prev_mask: &[u8],
    prev_depth_mm: &[u16],
    depth_mm: &[u16],
    step: &Isometry3<f64>,
    camera: &Pinhole,
    table: Option<&Plane>,
) -> Vec<u8> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut footprint = vec![false; w * h];
    let mut seeds = Vec::new();
    for i in 0..w * h {
        if prev_mask[i] == 0 {
            continue;
        }
        let Some(p) = point_at(prev_depth_mm, camera, i) else {
            continue;
        };
        let q = step * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let (x, y) = camera.project(&Point3::new(q.x as f32, q.y as f32, q.z as f32));
        let (x, y) = (x.round() as isize, y.round() as isize);
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            continue;
        }
        let j = y as usize * w + x as usize;
        footprint[j] = true;
        if depth_mm[j] != 0 && ((depth_mm[j] as f64 * 1e-3) - q.z).abs() < 0.03 {
            seeds.push(j);
        }
    }
    // The footprint dilated by 2 pixels bounds the growth (the object's outline may move
    // that far from the prediction; more would let the region creep along the hand frame
    // after frame).
    let r = 2isize;
    let mut allowed = vec![false; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            if !footprint[y as usize * w + x as usize] {
                continue;
            }
            for yy in (y - r).max(0)..=(y + r).min(h as isize - 1) {
                for xx in (x - r).max(0)..=(x + r).min(w as isize - 1) {
                    allowed[yy as usize * w + xx as usize] = true;
                }
            }
        }
    }
    grow(depth_mm, camera, &seeds, 0.008, |j, q| {
        allowed[j] && table.is_none_or(|t| t.height(q) > 0.01)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table plane (z rising with v: a tilted view) and a box standing on it.
    fn scene(box_u: std::ops::Range<usize>) -> (Vec<u16>, Vec<u8>, Pinhole) {
        let cam = Pinhole {
            width: 80,
            height: 60,
            fx: 60.0,
            fy: 60.0,
            cx: 40.0,
            cy: 30.0,
        };
        let mut depth = vec![0u16; 80 * 60];
        let mut truth = vec![0u8; 80 * 60];
        for v in 0..60 {
            for u in 0..80 {
                depth[v * 80 + u] = (900.0 - 4.0 * v as f32) as u16;
                if box_u.contains(&u) && (15..35).contains(&v) {
                    depth[v * 80 + u] = 700;
                    truth[v * 80 + u] = 255;
                }
            }
        }
        (depth, truth, cam)
    }

    #[test]
    fn a_prompt_pixel_on_the_box_gives_the_box() {
        let (depth, truth, cam) = scene(30..50);
        let m = from_prompt(&depth, &cam, (40, 25), 1).unwrap();
        assert_eq!(m, truth);
        assert_eq!(
            from_prompt(&depth, &cam, (5, 55), 1),
            Err(MaskError::OnTable(5, 55))
        );
        assert_eq!(
            from_prompt(&depth, &cam, (90, 5), 1),
            Err(MaskError::Outside(90, 5, 80, 60))
        );
    }

    #[test]
    fn a_mask_follows_the_object_it_was_moved_with() {
        let (d0, m0, cam) = scene(30..50);
        let (d1, m1, _) = scene(34..54);
        // The box moved 4 px right at 0.7 m: 4 / 60 × 0.7 m along x.
        let step = Isometry3::translation(4.0 / 60.0 * 0.7, 0.0, 0.0);
        let m = propagate(&m0, &d0, &d1, &step, &cam, None);
        assert_eq!(m, m1);
    }
}
