//! The renderer against geometry computed independently: analytic plane depth, ray-cast masks.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use psi_capture::{DepthNoise, Material, Mesh, Object, Pinhole, Renderer};

fn grey() -> Material {
    Material::Solid([200, 200, 200])
}

#[test]
fn a_tilted_plane_has_the_analytic_depth() {
    let k = Pinhole::d455(640, 480);
    let r = Renderer::new(k);
    let plane = Mesh::plane(2.0, 2.0, 8);
    // Facing the camera (its +z towards the camera), tilted 30° about x and 20° about y,
    // through (0.05, -0.02, 0.8).
    let rot = UnitQuaternion::from_euler_angles(std::f32::consts::PI + 0.52, 0.35, 0.1);
    let pose = Isometry3::from_parts(Translation3::new(0.05, -0.02, 0.8), rot);
    let f = r.render(&[Object {
        mesh: &plane,
        pose,
        material: grey(),
        label: 1,
    }]);
    let n = rot * Vector3::z();
    let d = n.dot(&Vector3::new(0.05, -0.02, 0.8));
    let mut checked = 0;
    let mut mm = Vec::new();
    DepthNoise::off().apply(&f.depth, 640, 0, &mut mm);
    for v in 0..480u32 {
        for u in 0..640u32 {
            let i = (v * 640 + u) as usize;
            if f.label[i] == 0 {
                continue;
            }
            let ray = Vector3::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
            let z = d / n.dot(&ray);
            assert!(
                (f.depth[i] - z).abs() < 2e-5 * z,
                "pixel ({u},{v}): {} vs {z}",
                f.depth[i]
            );
            assert!(
                (mm[i] as f32 - z * 1000.0).abs() <= 0.5 + 0.05,
                "quantised to mm"
            );
            checked += 1;
        }
    }
    assert!(
        checked > 200_000,
        "the plane fills most of the image: {checked}"
    );
}

/// Möller–Trumbore: the distance along `dir` from the origin to the triangle, if hit.
fn ray_hits(dir: Vector3<f32>, a: Point3<f32>, b: Point3<f32>, c: Point3<f32>) -> Option<f32> {
    let (e1, e2) = (b - a, c - a);
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-12 {
        return None;
    }
    let t = -a.coords;
    let u = t.dot(&p) / det;
    let q = t.cross(&e1);
    let v = dir.dot(&q) / det;
    let s = e2.dot(&q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && s > 0.0).then_some(s)
}

#[test]
fn an_objects_mask_is_the_projection_of_its_mesh_and_occlusion_is_resolved() {
    let k = Pinhole::d455(200, 150);
    let r = Renderer::new(k);
    let bottle = Mesh::cylinder(0.035, 0.22, 32);
    let cube = Mesh::cuboid(Vector3::new(0.04, 0.03, 0.05));
    let bottle_pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.08, 0.6),
        UnitQuaternion::from_euler_angles(1.9, 0.2, 0.0),
    );
    // The cube partly in front of the bottle.
    let cube_pose = Isometry3::from_parts(
        Translation3::new(0.03, 0.0, 0.5),
        UnitQuaternion::from_euler_angles(0.4, 0.7, 0.2),
    );
    let f = r.render(&[
        Object {
            mesh: &bottle,
            pose: bottle_pose,
            material: grey(),
            label: 1,
        },
        Object {
            mesh: &cube,
            pose: cube_pose,
            material: Material::Solid([200, 40, 40]),
            label: 2,
        },
    ]);
    let tris = |m: &Mesh, pose: &Isometry3<f32>| -> Vec<[Point3<f32>; 3]> {
        m.triangles
            .iter()
            .map(|t| {
                [
                    pose * m.vertices[t[0] as usize],
                    pose * m.vertices[t[1] as usize],
                    pose * m.vertices[t[2] as usize],
                ]
            })
            .collect()
    };
    let scene = [
        (1u16, tris(&bottle, &bottle_pose)),
        (2u16, tris(&cube, &cube_pose)),
    ];
    let (mut differ, mut bottle_px, mut cube_px) = (0, 0, 0);
    for v in 0..150u32 {
        for u in 0..200u32 {
            let dir = Vector3::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
            let mut best = (f32::INFINITY, 0u16);
            for (label, ts) in &scene {
                for t in ts {
                    if let Some(s) = ray_hits(dir, t[0], t[1], t[2])
                        && s < best.0
                    {
                        best = (s, *label);
                    }
                }
            }
            let got = f.label[(v * 200 + u) as usize];
            differ += usize::from(got != best.1);
            bottle_px += usize::from(best.1 == 1);
            cube_px += usize::from(best.1 == 2);
        }
    }
    assert!(
        bottle_px > 400 && cube_px > 400,
        "both visible: {bottle_px}, {cube_px}"
    );
    // Only pixels whose centre lies on a silhouette edge may disagree.
    assert!(
        differ * 100 < bottle_px + cube_px,
        "{differ} pixels differ of {}",
        bottle_px + cube_px
    );
}

#[test]
fn depth_noise_grows_with_depth_squared_and_is_deterministic() {
    let k = Pinhole::d455(320, 240);
    let r = Renderer::new(k);
    let plane = Mesh::plane(4.0, 4.0, 4);
    let facing = UnitQuaternion::from_euler_angles(std::f32::consts::PI, 0.0, 0.0);
    let noise = DepthNoise {
        dropout: 0.0,
        ..DepthNoise::default()
    };
    let mut sigmas = Vec::new();
    for z in [0.7f32, 1.4] {
        let f = r.render(&[Object {
            mesh: &plane,
            pose: Isometry3::from_parts(Translation3::new(0.0, 0.0, z), facing),
            material: grey(),
            label: 1,
        }]);
        let mut a = Vec::new();
        noise.apply(&f.depth, 320, 7, &mut a);
        let mut b = Vec::new();
        noise.apply(&f.depth, 320, 7, &mut b);
        assert_eq!(a, b, "same seed, same noise");
        noise.apply(&f.depth, 320, 8, &mut b);
        assert_ne!(a, b, "another seed, other noise");
        let err: Vec<f32> = a
            .iter()
            .zip(&f.depth)
            .filter(|(m, _)| **m > 0)
            .map(|(m, d)| *m as f32 / 1000.0 - d)
            .collect();
        let mean = err.iter().sum::<f32>() / err.len() as f32;
        let sd = (err.iter().map(|e| (e - mean).powi(2)).sum::<f32>() / err.len() as f32).sqrt();
        assert!(mean.abs() < 3e-4, "unbiased: {mean}");
        sigmas.push(sd);
    }
    // σ(0.7) ≈ 2 mm (quantisation adds ~0.3 mm), σ(1.4) ≈ 8 mm.
    assert!((sigmas[0] - 0.002).abs() < 0.0003, "{sigmas:?}");
    assert!((sigmas[1] / sigmas[0] - 4.0).abs() < 0.4, "{sigmas:?}");
}

#[test]
fn silhouettes_get_holes_and_flying_pixels() {
    let k = Pinhole::d455(320, 240);
    let r = Renderer::new(k);
    let wall = Mesh::plane(4.0, 4.0, 4);
    let cube = Mesh::cuboid(Vector3::new(0.1, 0.1, 0.1));
    let facing = UnitQuaternion::from_euler_angles(std::f32::consts::PI, 0.0, 0.0);
    let f = r.render(&[
        Object {
            mesh: &wall,
            pose: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.2), facing),
            material: grey(),
            label: 1,
        },
        Object {
            mesh: &cube,
            pose: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.7),
                UnitQuaternion::identity(),
            ),
            material: grey(),
            label: 2,
        },
    ]);
    let mut mm = Vec::new();
    DepthNoise::default().apply(&f.depth, 320, 1, &mut mm);
    let (mut holes, mut flying) = (0, 0);
    for (i, (&m, &z)) in mm.iter().zip(&f.depth).enumerate() {
        let (x, y) = (i % 320, i / 320);
        if x == 0 || y == 0 || x == 319 || y == 239 {
            continue;
        }
        let near_edge = [i - 1, i + 1, i - 320, i + 320]
            .iter()
            .any(|&j| (f.depth[j] - z).abs() > 0.03);
        if near_edge && m == 0 {
            holes += 1;
        }
        if near_edge && m > 0 && (m as f32 / 1000.0 - z).abs() > 0.1 {
            flying += 1;
        }
        if !near_edge && z > 0.0 {
            assert!(
                m == 0 || (m as f32 / 1000.0 - z).abs() < 0.05,
                "away from edges only small noise"
            );
        }
    }
    assert!(holes > 20 && flying > 10, "holes {holes}, flying {flying}");
}

#[test]
fn a_checker_texture_alternates_per_cell_in_the_objects_frame() {
    let k = Pinhole::d455(320, 240);
    let r = Renderer::new(k);
    let plane = Mesh::plane(2.0, 2.0, 8);
    let facing = UnitQuaternion::from_euler_angles(std::f32::consts::PI, 0.0, 0.0);
    let material = Material::Checker {
        a: [200, 200, 200],
        b: [40, 40, 40],
        cell_m: 0.1,
    };
    let f = r.render(&[Object {
        mesh: &plane,
        pose: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), facing),
        material,
        label: 1,
    }]);
    let at = |x: f32, y: f32| {
        let (u, v) = k.project(&Point3::new(x, y, 1.0));
        let i = (v as usize * 320 + u as usize) * 3;
        f.color[i]
    };
    // Cells of 10 cm: neighbours differ, diagonal neighbours match.
    assert_ne!(at(0.05, 0.05), at(0.15, 0.05));
    assert_ne!(at(0.05, 0.05), at(0.05, 0.15));
    assert_eq!(at(0.05, 0.05), at(0.15, 0.15));
    assert_eq!(at(-0.05, -0.05), at(0.05, 0.05));
    // The edges are at whole cells: 2 cm and 8 cm are in one cell, 12 cm in the next.
    assert_eq!(at(0.02, 0.05), at(0.08, 0.05));
    assert_ne!(at(0.08, 0.05), at(0.12, 0.05));
    assert_eq!(at(0.05, -0.08), at(0.05, -0.02));
    assert_ne!(at(0.05, -0.02), at(0.05, 0.02));
}

#[test]
fn drawing_over_a_still_layer_gives_the_pixels_of_drawing_everything() {
    let k = Pinhole::d455(320, 240);
    let r = Renderer::new(k);
    let table = Mesh::plane(2.0, 2.0, 8);
    let pot = Mesh::cylinder(0.1, 0.12, 32);
    let bottle = Mesh::cylinder(0.035, 0.22, 32);
    let hand = Mesh::cuboid(Vector3::new(0.04, 0.02, 0.08));
    let world_to_cam =
        psi_capture::render::look_at(Point3::new(0.0, -0.6, 0.5), Point3::new(0.0, 0.1, 0.0))
            .inverse();
    let at = |x: f32, y: f32, z: f32| world_to_cam * Isometry3::translation(x, y, z);
    let still = [
        Object {
            mesh: &table,
            pose: at(0.0, 0.2, 0.0),
            material: Material::Checker {
                a: [180, 140, 90],
                b: [150, 110, 70],
                cell_m: 0.06,
            },
            label: 1,
        },
        Object {
            mesh: &pot,
            pose: at(0.1, 0.15, 0.0),
            material: grey(),
            label: 4,
        },
    ];
    let layer = r.layer(&still);
    let mut over = psi_capture::Frame::new(320, 240);
    // The bottle behind the pot, then in the open, then in front of it: occlusion both ways.
    for (x, y) in [(0.1f32, 0.35f32), (-0.2, 0.1), (0.1, -0.05)] {
        let moving = [
            Object {
                mesh: &bottle,
                pose: at(x, y, 0.02),
                material: Material::Solid([40, 110, 190]),
                label: 2,
            },
            Object {
                mesh: &hand,
                pose: at(x + 0.05, y, 0.12) * UnitQuaternion::from_euler_angles(0.2, 0.5, 0.1),
                material: Material::Solid([222, 170, 138]),
                label: 3,
            },
        ];
        let rect = r.render_over(&layer, &moving, &mut over);
        let all: Vec<Object> = still.iter().chain(&moving).copied().collect();
        let whole = r.render(&all);
        assert!(
            over.label.contains(&2) && over.label.contains(&4),
            "both in view"
        );
        assert_eq!(over, whole, "bottle at ({x}, {y})");
        // Outside the returned rectangle nothing moving was drawn.
        for (i, &l) in over.label.iter().enumerate() {
            let (u, v) = (i % 320, i / 320);
            if l == 2 || l == 3 {
                assert!(
                    (rect.x0..rect.x1).contains(&u) && (rect.y0..rect.y1).contains(&v),
                    "({u},{v}) outside {rect:?}"
                );
            }
        }
    }
}
