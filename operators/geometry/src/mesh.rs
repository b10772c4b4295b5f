//! Triangle meshes of the scene's objects, built procedurally (in metres, object frame).

use nalgebra::{Point3, Vector3};

/// An indexed triangle mesh; triangles wind counter-clockwise seen from outside.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub vertices: Vec<Point3<f32>>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn push_quad(&mut self, a: Point3<f32>, b: Point3<f32>, c: Point3<f32>, d: Point3<f32>) {
        let i = self.vertices.len() as u32;
        self.vertices.extend([a, b, c, d]);
        self.triangles.push([i, i + 1, i + 2]);
        self.triangles.push([i, i + 2, i + 3]);
    }

    /// A box centred on the origin with the given half extents.
    pub fn cuboid(half: Vector3<f32>) -> Mesh {
        let mut m = Mesh::default();
        let p = |x: f32, y: f32, z: f32| Point3::new(x * half.x, y * half.y, z * half.z);
        // +x, -x, +y, -y, +z, -z faces, counter-clockwise from outside.
        m.push_quad(
            p(1., -1., -1.),
            p(1., 1., -1.),
            p(1., 1., 1.),
            p(1., -1., 1.),
        );
        m.push_quad(
            p(-1., 1., -1.),
            p(-1., -1., -1.),
            p(-1., -1., 1.),
            p(-1., 1., 1.),
        );
        m.push_quad(
            p(1., 1., -1.),
            p(-1., 1., -1.),
            p(-1., 1., 1.),
            p(1., 1., 1.),
        );
        m.push_quad(
            p(-1., -1., -1.),
            p(1., -1., -1.),
            p(1., -1., 1.),
            p(-1., -1., 1.),
        );
        m.push_quad(
            p(-1., -1., 1.),
            p(1., -1., 1.),
            p(1., 1., 1.),
            p(-1., 1., 1.),
        );
        m.push_quad(
            p(-1., 1., -1.),
            p(1., 1., -1.),
            p(1., -1., -1.),
            p(-1., -1., -1.),
        );
        m
    }

    /// A closed cylinder along z, from z = 0 to z = `height` (objects stand on their base).
    pub fn cylinder(radius: f32, height: f32, segments: usize) -> Mesh {
        let n = segments.max(3);
        let mut m = Mesh::default();
        let ring = |k: usize, z: f32| {
            let a = k as f32 / n as f32 * std::f32::consts::TAU;
            Point3::new(radius * a.cos(), radius * a.sin(), z)
        };
        for k in 0..n {
            m.push_quad(
                ring(k, 0.0),
                ring(k + 1, 0.0),
                ring(k + 1, height),
                ring(k, height),
            );
        }
        let (bottom, top) = (m.vertices.len() as u32, m.vertices.len() as u32 + 1);
        m.vertices.push(Point3::new(0.0, 0.0, 0.0));
        m.vertices.push(Point3::new(0.0, 0.0, height));
        for k in 0..n {
            let i = m.vertices.len() as u32;
            m.vertices.extend([
                ring(k, 0.0),
                ring(k + 1, 0.0),
                ring(k, height),
                ring(k + 1, height),
            ]);
            m.triangles.push([bottom, i + 1, i]);
            m.triangles.push([top, i + 2, i + 3]);
        }
        m
    }

    /// The mesh moved so that it stands on z = 0, its bounding box centred on the z axis (the
    /// object frame every scene body uses).
    pub fn standing(mut self) -> Mesh {
        let (lo, hi) = self.bounds();
        let shift = Vector3::new(-(lo.x + hi.x) / 2.0, -(lo.y + hi.y) / 2.0, -lo.z);
        for v in &mut self.vertices {
            *v += shift;
        }
        self
    }

    /// The axis-aligned bounding box (zero for an empty mesh).
    pub fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        let mut it = self.vertices.iter();
        let Some(first) = it.next() else {
            return (Point3::origin(), Point3::origin());
        };
        it.fold((*first, *first), |(lo, hi), v| (lo.inf(v), hi.sup(v)))
    }

    /// Extent along z.
    pub fn height(&self) -> f32 {
        let (lo, hi) = self.bounds();
        hi.z - lo.z
    }

    /// A flat rectangle in the z = 0 plane facing +z, split into `cells`² tiles (so the part of
    /// a large table near or behind the camera can be dropped tile by tile).
    pub fn plane(size_x: f32, size_y: f32, cells: usize) -> Mesh {
        let n = cells.max(1);
        let mut m = Mesh::default();
        for i in 0..n {
            for j in 0..n {
                let x0 = -size_x / 2.0 + size_x * i as f32 / n as f32;
                let x1 = -size_x / 2.0 + size_x * (i + 1) as f32 / n as f32;
                let y0 = -size_y / 2.0 + size_y * j as f32 / n as f32;
                let y1 = -size_y / 2.0 + size_y * (j + 1) as f32 / n as f32;
                m.push_quad(
                    Point3::new(x0, y0, 0.0),
                    Point3::new(x1, y0, 0.0),
                    Point3::new(x1, y1, 0.0),
                    Point3::new(x0, y1, 0.0),
                );
            }
        }
        m
    }
}
