//! The registration benchmark: a rendered object seen twice, moved between the views, with
//! D455-like depth noise (the capture stage's renderer and noise model); the time of one
//! registration, coarse 8 cm → fine 2 cm, on one thread, and its centre error.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use psi_capture::{DepthNoise, Frame, Material, Mesh, Object, Pinhole, Renderer};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use psi_perceive::cloud::Point;
use psi_perceive::gicp::{self, GicpCloud, GicpSettings};
use psi_perceive::outlier;

/// Two views of one object and the motion between them.
pub struct CloudPair {
    pub source: Vec<Point>,
    pub target: Vec<Point>,
    /// Maps the source view's object points onto the target view's.
    pub truth: Isometry3<f64>,
    /// The object's centre in the source view (where the centre error is measured).
    pub center: Point3<f64>,
}

fn view(
    mesh: &Mesh,
    pose: Isometry3<f32>,
    renderer: &Renderer,
    noise: &DepthNoise,
    seed: u64,
) -> Vec<Point> {
    let k = renderer.intrinsics;
    let mut frame = Frame::new(k.width, k.height);
    renderer.render_into(
        &[Object {
            mesh,
            pose,
            material: Material::Solid([180, 120, 60]),
            label: 1,
        }],
        &mut frame,
    );
    let mut depth = Vec::new();
    noise.apply(&frame.depth, k.width as usize, seed, &mut depth);
    let cam = Pinhole {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let mask: Vec<u8> = frame.label.iter().map(|&l| (l == 1) as u8).collect();
    psi_perceive::cloud::masked_points(&depth, &mask, &cam)
}

/// A box about 0.7 m in front of a 640×480 D455 camera, turned to show three faces, sized to
/// give about `points` points; the target view moved by 1–2 cm and 3–6°.
pub fn cloud_pair(points: usize, seed: u64) -> CloudPair {
    let renderer = Renderer::new(Pinhole::d455(640, 480));
    let noise = DepthNoise::default();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let tilt = UnitQuaternion::from_euler_angles(0.5, 0.6, 0.2);
    let pose = Isometry3::from_parts(Vector3::new(0.0, 0.0, 0.7).into(), tilt);
    // Size the box: the visible area scales with its size squared.
    let mut half = Vector3::new(0.05f32, 0.04, 0.06);
    let n0 = view(&Mesh::cuboid(half), pose, &renderer, &DepthNoise::off(), 0)
        .len()
        .max(1);
    half *= (points as f32 / n0 as f32).sqrt();
    let mesh = Mesh::cuboid(half);
    let dir = Vector3::new(
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
    )
    .normalize();
    let axis = Vector3::new(
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
    )
    .normalize();
    let (dist, angle) = (
        0.01 + 0.01 * rng.random::<f64>(),
        (3.0 + 3.0 * rng.random::<f64>()).to_radians(),
    );
    let center = Point3::new(0.0, 0.0, 0.7);
    // The motion about the box's centre, camera frame.
    let rot = UnitQuaternion::from_scaled_axis(axis * angle);
    let truth = Isometry3::from_parts(
        (center.coords - rot * center.coords + dir * dist).into(),
        rot,
    );
    let moved: Isometry3<f32> =
        nalgebra::convert(truth * nalgebra::convert::<_, Isometry3<f64>>(pose));
    CloudPair {
        source: view(&mesh, pose, &renderer, &noise, seed * 2 + 1),
        target: view(&mesh, moved, &renderer, &noise, seed * 2 + 2),
        truth,
        center,
    }
}

/// One pair's measurements.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PairTiming {
    pub points: usize,
    /// Outlier removal of one cloud, ms.
    pub outlier_ms: f64,
    /// Tree and covariances of both clouds, ms.
    pub prepare_ms: f64,
    /// The two registration stages given prepared clouds, ms.
    pub register_ms: f64,
    pub iterations: usize,
    pub center_error_mm: f64,
    pub rotation_error_deg: f64,
}

/// Time `pairs` registrations of about `points` points each.
pub fn run(points: usize, pairs: usize, settings: &GicpSettings) -> Vec<PairTiming> {
    (0..pairs as u64)
        .map(|seed| {
            let pair = cloud_pair(points, seed + 1);
            let t = Instant::now();
            let _ = outlier::statistical_inliers(&pair.source, 30, 2.0);
            let outlier_ms = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let n = pair.source.len();
            let (Ok(src), Ok(tgt)) = (
                GicpCloud::new(pair.source, settings),
                GicpCloud::new(pair.target, settings),
            ) else {
                return PairTiming {
                    points: n,
                    outlier_ms,
                    prepare_ms: 0.0,
                    register_ms: 0.0,
                    iterations: 0,
                    center_error_mm: f64::NAN,
                    rotation_error_deg: f64::NAN,
                };
            };
            let prepare_ms = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let r = gicp::register_coarse_to_fine(
                &src,
                &tgt,
                &Isometry3::identity(),
                &[0.08, 0.02],
                settings,
            );
            let register_ms = t.elapsed().as_secs_f64() * 1e3;
            match r {
                Ok(r) => PairTiming {
                    points: n,
                    outlier_ms,
                    prepare_ms,
                    register_ms,
                    iterations: r.iterations,
                    center_error_mm: (r.transform * pair.center - pair.truth * pair.center).norm()
                        * 1e3,
                    rotation_error_deg: (r.transform.rotation.inverse() * pair.truth.rotation)
                        .angle()
                        .to_degrees(),
                },
                Err(_) => PairTiming {
                    points: n,
                    outlier_ms,
                    prepare_ms,
                    register_ms,
                    iterations: 0,
                    center_error_mm: f64::NAN,
                    rotation_error_deg: f64::NAN,
                },
            }
        })
        .collect()
}
