//! A link's convex hull laid out for GJK's support queries.
//!
//! GJK asks each shape for its support point `s(d) = argmax_{v ∈ V} v·d` a few times per test,
//! and parry's `ConvexPolyhedron` answers by a branchy scan over its ~188 vertices stored as
//! `[x, y, z]` triples. [`HullPoints`] keeps the same vertices as three coordinate arrays
//! (structure of arrays) so the scan is a vector loop: first the maximum of `v·d` over eight
//! lanes at a time, then the first vertex that attains it. The dot product is summed in
//! glam's order, `(x·dx + y·dy) + z·dz`, and ties go to the lowest index as in parry's scan,
//! so the answer is parry's vertex, bit for bit.
//!
//! (A greedy walk over the hull's edges would touch ~15 vertices instead of 188, but parry's
//! f32 hulls are convex only to rounding and a walk stalls on their near-flat patches.)

use parry3d::math::Vector;
use parry3d::shape::{ConvexPolyhedron, SupportMap};

/// Lanes of the vector loop.
const LANES: usize = 8;

/// A convex hull's vertices, coordinate by coordinate, padded to a multiple of [`LANES`] with
/// copies of the first vertex (which never win a tie against it).
#[derive(Debug)]
pub struct HullPoints {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// Vertices before the padding.
    len: usize,
}

impl HullPoints {
    /// The vertices of parry's polyhedron.
    pub fn new(poly: &ConvexPolyhedron) -> HullPoints {
        let points = poly.points();
        let first = points.first().copied().unwrap_or(Vector::ZERO);
        let padded = points.len().div_ceil(LANES).max(1) * LANES;
        let at = |i: usize| points.get(i).copied().unwrap_or(first);
        HullPoints {
            xs: (0..padded).map(|i| at(i).x).collect(),
            ys: (0..padded).map(|i| at(i).y).collect(),
            zs: (0..padded).map(|i| at(i).z).collect(),
            len: points.len(),
        }
    }

    /// The index of the first vertex maximising `v·d` (parry's choice).
    pub fn support_index(&self, d: Vector) -> usize {
        // Each lane keeps its best value and the first index that reached it (strictly
        // greater replaces); of the lanes at the top, the lowest index is the first vertex.
        let mut top = [f32::NEG_INFINITY; LANES];
        let mut first = [0u32; LANES];
        for (c, ((x, y), z)) in self
            .xs
            .chunks_exact(LANES)
            .zip(self.ys.chunks_exact(LANES))
            .zip(self.zs.chunks_exact(LANES))
            .enumerate()
        {
            let (x, y, z): (&[f32; LANES], &[f32; LANES], &[f32; LANES]) =
                match (x.try_into(), y.try_into(), z.try_into()) {
                    (Ok(x), Ok(y), Ok(z)) => (x, y, z),
                    _ => continue,
                };
            for l in 0..LANES {
                let v = x[l] * d.x + y[l] * d.y + z[l] * d.z;
                let better = v > top[l];
                top[l] = if better { v } else { top[l] };
                first[l] = if better {
                    (c * LANES + l) as u32
                } else {
                    first[l]
                };
            }
        }
        let best = top.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        (0..LANES)
            .filter(|&l| top[l] == best)
            .map(|l| first[l] as usize)
            .min()
            .filter(|&i| i < self.len)
            .unwrap_or(0)
    }
}

impl SupportMap for HullPoints {
    #[inline]
    fn local_support_point(&self, dir: Vector) -> Vector {
        if self.len == 0 {
            return Vector::ZERO;
        }
        let i = self.support_index(dir);
        Vector::new(self.xs[i], self.ys[i], self.zs[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same vertex as parry's own scan in every direction, on every shipped robot's link
    /// hulls.
    #[test]
    fn the_support_vertex_is_parrys_on_every_shipped_hull() {
        let mut hulls = 0;
        for name in psi_robot::ROBOTS {
            let robot = psi_robot::Robot::load(name).unwrap();
            for link in &robot.links {
                for (_, shape) in &link.shapes {
                    let (shared, _) = crate::collision::parry_shape(shape);
                    let Some(poly) = shared.as_convex_polyhedron() else {
                        continue;
                    };
                    hulls += 1;
                    let hull = HullPoints::new(poly);
                    // Directions on a Fibonacci sphere, short and long, the axes, and ties:
                    // a direction square to a coordinate plane meets whole faces at once.
                    let mut dirs: Vec<Vector> = (0..2000)
                        .map(|i| {
                            let z = 1.0 - (i as f32 + 0.5) / 1000.0;
                            let r = (1.0 - z * z).max(0.0).sqrt();
                            let phi = i as f32 * 2.399_963;
                            Vector::new(r * phi.cos(), r * phi.sin(), z) * (0.01 + i as f32)
                        })
                        .collect();
                    dirs.extend([
                        Vector::X,
                        -Vector::Y,
                        Vector::Z,
                        -Vector::Z,
                        Vector::new(1.0, 1.0, 0.0),
                    ]);
                    for d in dirs {
                        assert_eq!(
                            hull.local_support_point(d),
                            poly.local_support_point(d),
                            "{name} {} along {d:?}",
                            link.name
                        );
                    }
                }
            }
        }
        assert!(hulls >= 30, "{hulls} hulls");
    }
}
