//! A z-buffer rasterizer for RGB-D frames: shaded, textured color, metric depth, and a label
//! per pixel (which object is visible there: the visible masks).
//!
//! Perspective-correct (depth from interpolated 1/z, texture coordinates divided likewise),
//! flat Lambert shading, back faces culled, triangles reaching closer than `near` dropped
//! (scenes are meshes in front of a fixed camera; large surfaces are tiled).
//!
//! The camera does not move, so what does not move either is drawn once into a [`Layer`]
//! ([`Renderer::layer`]) and each frame draws only what moves over it
//! ([`Renderer::render_over`]): a demonstration's table, target and distractors cover most of
//! the image, the object and the hand a tenth of it.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::mesh::Mesh;

/// The camera model the renderer uses: the shared pinhole (its pixel convention is stated
/// in `psi_geometry::camera`).
pub use psi_geometry::Pinhole;

/// The camera's pose in the world (robot base) frame: at `eye`, looking at `target`, image
/// y pointing down (world z up).
pub fn look_at(eye: Point3<f32>, target: Point3<f32>) -> Isometry3<f32> {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// How a surface looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    Solid([u8; 3]),
    /// Squares of `cell_m` metres in the object's x/y, alternating `a` and `b` (a table
    /// top's pattern gives images visual structure).
    Checker {
        a: [u8; 3],
        b: [u8; 3],
        cell_m: f32,
    },
}

/// A mesh placed in the camera frame.
#[derive(Clone, Copy, Debug)]
pub struct Object<'a> {
    pub mesh: &'a Mesh,
    /// Object frame → camera frame.
    pub pose: Isometry3<f32>,
    pub material: Material,
    /// Written to the label image where this object is visible (0 means nothing).
    pub label: u16,
}

/// One rendered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Row-major RGB, 8 bits per channel.
    pub color: Vec<u8>,
    /// Metres along the optical axis; 0 where nothing was hit.
    pub depth: Vec<f32>,
    /// The label of the visible object per pixel (0: none).
    pub label: Vec<u16>,
}

impl Frame {
    pub fn new(width: u32, height: u32) -> Frame {
        let n = (u64::from(width) * u64::from(height)) as usize;
        Frame {
            width,
            height,
            color: vec![0; n * 3],
            depth: vec![0.0; n],
            label: vec![0; n],
        }
    }
}

/// Renders objects seen by one camera.
#[derive(Clone, Debug)]
pub struct Renderer {
    pub intrinsics: Pinhole,
    /// Direction the light travels, in the camera frame.
    pub light: Vector3<f32>,
    pub ambient: f32,
    pub near: f32,
    pub background: [u8; 3],
}

impl Renderer {
    pub fn new(intrinsics: Pinhole) -> Renderer {
        Renderer {
            intrinsics,
            light: Vector3::new(0.3, 0.8, 0.6).normalize(),
            ambient: 0.35,
            near: 0.05,
            background: [24, 24, 28],
        }
    }

    /// Render into `frame` (its buffers are reused: no allocation per frame).
    pub fn render_into(&self, objects: &[Object], frame: &mut Frame) {
        let k = self.intrinsics;
        let w = k.width as usize;
        if frame.width != k.width || frame.height != k.height {
            *frame = Frame::new(k.width, k.height);
        }
        // Background: one row built once, then copied row by row (memcpy, not 3-byte stores).
        let row_bg: Vec<u8> = self
            .background
            .iter()
            .copied()
            .cycle()
            .take(w * 3)
            .collect();
        for row in frame.color.chunks_exact_mut(w * 3) {
            row.copy_from_slice(&row_bg);
        }
        // The z-buffer holds 1/z while drawing (0 = empty): the test needs no division, and
        // 1/z is what interpolates linearly in screen space.
        frame.depth.fill(0.0);
        frame.label.fill(0);
        let cam = self.to_camera(objects);
        self.rasterise(objects, &cam, frame);
        for d in frame.depth.iter_mut() {
            *d = metric(*d);
        }
    }

    /// Draw the part of a scene that does not move, once, to draw what moves over it with
    /// [`Renderer::render_over`]: the camera is fixed, so a demonstration's table, target
    /// and distractors look the same in every frame, and they cover most of the image.
    pub fn layer(&self, objects: &[Object]) -> Layer {
        let mut frame = Frame::new(self.intrinsics.width, self.intrinsics.height);
        frame
            .color
            .chunks_exact_mut(3)
            .for_each(|c| c.copy_from_slice(&self.background));
        let cam = self.to_camera(objects);
        self.rasterise(objects, &cam, &mut frame);
        // The z-buffer's own 1/z is kept for drawing over; the frame holds metres.
        let inverse = frame.depth.clone();
        frame.depth.iter_mut().for_each(|d| *d = metric(*d));
        Layer { frame, inverse }
    }

    /// Render `objects` over a static `layer` drawn by [`Renderer::layer`] (with these
    /// intrinsics): the same pixels as rendering the layer's objects and these together,
    /// except where two surfaces are exactly as far (there the layer wins). Returns the
    /// rectangle `objects` may have drawn into; outside it, `frame` is the layer.
    pub fn render_over(&self, layer: &Layer, objects: &[Object], frame: &mut Frame) -> Rect {
        let k = self.intrinsics;
        let w = k.width as usize;
        assert_eq!(
            (layer.frame.width, layer.frame.height),
            (k.width, k.height),
            "a layer drawn at another size"
        );
        if frame.width != k.width || frame.height != k.height {
            *frame = Frame::new(k.width, k.height);
        }
        frame.color.copy_from_slice(&layer.frame.color);
        frame.label.copy_from_slice(&layer.frame.label);
        frame.depth.copy_from_slice(&layer.frame.depth);
        let cam = self.to_camera(objects);
        let rect = self.bounds(&cam);
        // Inside the rectangle the z-buffer goes back to 1/z for drawing, then to metres.
        for y in rect.y0..rect.y1 {
            let span = y * w + rect.x0..y * w + rect.x1;
            frame.depth[span.clone()].copy_from_slice(&layer.inverse[span]);
        }
        self.rasterise(objects, &cam, frame);
        for y in rect.y0..rect.y1 {
            for d in &mut frame.depth[y * w + rect.x0..y * w + rect.x1] {
                *d = metric(*d);
            }
        }
        rect
    }

    /// Each object's vertices in the camera frame.
    fn to_camera(&self, objects: &[Object]) -> Vec<Vec<Point3<f32>>> {
        objects
            .iter()
            .map(|o| o.mesh.vertices.iter().map(|v| o.pose * v).collect())
            .collect()
    }

    /// The pixels that triangles with these vertices can cover: every drawn triangle lies in
    /// front of `near` and inside its vertices' bounding box.
    fn bounds(&self, cam: &[Vec<Point3<f32>>]) -> Rect {
        let k = self.intrinsics;
        let (w, h) = (k.width as f32, k.height as f32);
        let (mut lo, mut hi) = (
            (f32::INFINITY, f32::INFINITY),
            (f32::NEG_INFINITY, f32::NEG_INFINITY),
        );
        for p in cam.iter().flatten().filter(|p| p.z >= self.near) {
            let (u, v) = k.raster(p);
            lo = (lo.0.min(u), lo.1.min(v));
            hi = (hi.0.max(u), hi.1.max(v));
        }
        if lo.0 > hi.0 {
            return Rect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            };
        }
        let clamp = |v: f32, max: f32| v.clamp(0.0, max) as usize;
        Rect {
            x0: clamp(lo.0.floor(), w),
            y0: clamp(lo.1.floor(), h),
            x1: clamp(hi.0.ceil(), w),
            y1: clamp(hi.1.ceil(), h),
        }
    }

    /// Z-buffer `objects` (vertices `cam`) into `frame`, whose depth holds 1/z.
    fn rasterise(&self, objects: &[Object], cam: &[Vec<Point3<f32>>], frame: &mut Frame) {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        for (o, cam) in objects.iter().zip(cam) {
            for t in &o.mesh.triangles {
                let (i0, i1, i2) = (t[0] as usize, t[1] as usize, t[2] as usize);
                let (p0, p1, p2) = (cam[i0], cam[i1], cam[i2]);
                if p0.z < self.near || p1.z < self.near || p2.z < self.near {
                    continue;
                }
                let n = (p1 - p0).cross(&(p2 - p0));
                if n.dot(&p0.coords) >= 0.0 {
                    continue; // facing away from the camera
                }
                let n = n.normalize();
                let shade = self.ambient + (1.0 - self.ambient) * (-n.dot(&self.light)).max(0.0);
                let (s0, s1, s2) = (k.raster(&p0), k.raster(&p1), k.raster(&p2));
                let area = edge(s0, s1, s2);
                if area.abs() < 1e-9 {
                    continue;
                }
                let min_x = (s0.0.min(s1.0).min(s2.0).floor().max(0.0)) as usize;
                let max_x = (s0.0.max(s1.0).max(s2.0).ceil().min(w as f32)) as usize;
                let min_y = (s0.1.min(s1.1).min(s2.1).floor().max(0.0)) as usize;
                let max_y = (s0.1.max(s1.1).max(s2.1).ceil().min(h as f32)) as usize;
                if min_x >= max_x || min_y >= max_y {
                    continue;
                }
                let (iz0, iz1, iz2) = (1.0 / p0.z, 1.0 / p1.z, 1.0 / p2.z);
                let inv_area = 1.0 / area;
                // Object-space positions over z, for perspective-correct texture lookups.
                let (o0, o1, o2) = (
                    o.mesh.vertices[i0].coords * iz0,
                    o.mesh.vertices[i1].coords * iz1,
                    o.mesh.vertices[i2].coords * iz2,
                );
                // Barycentrics are affine in x: step them instead of re-evaluating.
                let (db0, db1) = ((s2.1 - s1.1) * -inv_area, (s0.1 - s2.1) * -inv_area);
                // Shaded colours, once per triangle (flat shading).
                let lit = |c: [u8; 3]| c.map(|v| (v as f32 * shade).min(255.0) as u8);
                let (solid, checker) = match o.material {
                    Material::Solid(c) => (Some(lit(c)), ([0; 3], [0; 3], 1.0)),
                    Material::Checker { a, b, cell_m } => (None, (lit(a), lit(b), 1.0 / cell_m)),
                };
                for y in min_y..max_y {
                    let py = y as f32 + 0.5; // raster coordinates: the pixel's centre
                    let row = y * w;
                    let p = (min_x as f32 + 0.5, py);
                    let b0s = edge(s1, s2, p) * inv_area;
                    let b1s = edge(s2, s0, p) * inv_area;
                    // The span of this row inside all three edges (±1 pixel; the per-pixel
                    // test below stays exact).
                    let (mut lo, mut hi) = (0.0f32, (max_x - min_x) as f32);
                    for (b, db) in [(b0s, db0), (b1s, db1), (1.0 - b0s - b1s, -db0 - db1)] {
                        if db > 0.0 {
                            lo = lo.max(-b / db);
                        } else if db < 0.0 {
                            hi = hi.min(b / -db);
                        } else if b < 0.0 {
                            hi = -1.0;
                        }
                    }
                    if hi < lo {
                        continue;
                    }
                    let x0 = min_x + (lo.floor().max(1.0) as usize - 1);
                    let x1 = (min_x + hi.ceil() as usize + 1).min(max_x);
                    let skip = (x0 - min_x) as f32;
                    let mut b0 = b0s + db0 * skip;
                    let mut b1 = b1s + db1 * skip;
                    // 1/z and the texture numerators are affine in x too: stepped, not evaluated.
                    let affine = |v0: f32, v1: f32, v2: f32| {
                        (
                            v2 + b0 * (v0 - v2) + b1 * (v1 - v2),
                            db0 * (v0 - v2) + db1 * (v1 - v2),
                        )
                    };
                    let (mut iz, diz) = affine(iz0, iz1, iz2);
                    let (mut nx, dnx) = affine(o0.x, o1.x, o2.x);
                    let (mut ny, dny) = affine(o0.y, o1.y, o2.y);
                    for x in x0..x1 {
                        let (c0, c1, z, tx, ty) = (b0, b1, iz, nx, ny);
                        b0 += db0;
                        b1 += db1;
                        iz += diz;
                        nx += dnx;
                        ny += dny;
                        let c2 = 1.0 - c0 - c1;
                        if c0 < 0.0 || c1 < 0.0 || c2 < 0.0 {
                            continue;
                        }
                        let iz = z;
                        let i = row + x;
                        if iz <= frame.depth[i] {
                            continue;
                        }
                        frame.depth[i] = iz;
                        frame.label[i] = o.label;
                        if let Some(c) = solid {
                            frame.color[i * 3..i * 3 + 3].copy_from_slice(&c);
                            continue;
                        }
                        // Texture coordinates in cells (x and y only), perspective-correct.
                        let (a, b, per_m) = checker;
                        let s = per_m / iz;
                        let (qx, qy) = (tx * s, ty * s);
                        // The parity of floor(qx) + floor(qy) without float-to-int conversions:
                        // adding 2²³ leaves round(v) in the mantissa's low bits, and rounding
                        // v − ½ is flooring v (offset by an even number of cells so v > 0; exact
                        // within ±4096 cells of the object's origin).
                        // (Two additions: 2²³ + 4095.5 itself is not an f32.)
                        let parity = |v: f32| ((v + 4095.5) + 8_388_608.0).to_bits();
                        let cell = parity(qx) ^ parity(qy);
                        frame.color[i * 3..i * 3 + 3].copy_from_slice(if cell & 1 == 0 {
                            &a
                        } else {
                            &b
                        });
                    }
                }
            }
        }
    }

    pub fn render(&self, objects: &[Object]) -> Frame {
        let mut f = Frame::new(self.intrinsics.width, self.intrinsics.height);
        self.render_into(objects, &mut f);
        f
    }
}

/// A pixel rectangle, columns `x0..x1` and rows `y0..y1` (empty when either range is).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Rect {
    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// The smallest rectangle holding both.
    pub fn union(self, o: Rect) -> Rect {
        if self.is_empty() {
            return o;
        }
        if o.is_empty() {
            return self;
        }
        Rect {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }
}

/// The static part of a scene, drawn once ([`Renderer::layer`]).
#[derive(Clone, Debug)]
pub struct Layer {
    frame: Frame,
    /// 1/z per pixel (0 where nothing is), what drawing over the layer tests against.
    inverse: Vec<f32>,
}

/// Metres from the z-buffer's 1/z, 0 where nothing was drawn; branch-free so it vectorises.
#[inline]
fn metric(iz: f32) -> f32 {
    let inv = 1.0 / iz.max(f32::MIN_POSITIVE);
    if iz > 0.0 { inv } else { 0.0 }
}

/// Twice the signed area of (a, b, p): which side of a→b the point p lies on.
#[inline]
fn edge(a: (f32, f32), b: (f32, f32), p: (f32, f32)) -> f32 {
    (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
}
