//! `psi bench capture`: frames per second of the renderer and of the depth noise, separately,
//! on a table-top scene like the demonstrations' (textured table, a bottle carried by a hand,
//! distractors), one core: the whole scene every frame, and the moving objects over a layer of
//! the still ones (what the demonstrations do).

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::render::look_at;
use crate::{DepthNoise, Frame, Material, Mesh, Object, Pinhole, Renderer};

#[derive(Clone, Debug, Serialize)]
pub struct CaptureBench {
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub triangles: usize,
    /// The whole scene drawn every frame.
    pub render_fps: f64,
    /// The table, target and distractors drawn once into a layer, the bottle and the hand
    /// over it each frame (how the demonstrations are rendered).
    pub render_over_fps: f64,
    pub noise_fps: f64,
    /// Rendering over the layer, and the noise.
    pub total_fps: f64,
    /// Whole synthetic episodes of the four tasks in memory (the scenes, hand, motion blur and
    /// noise of `capture.synthetic`), frames per second.
    pub episode_fps: f64,
    pub episode_frames: usize,
}

/// Frames per second of [`SyntheticEpisode::render`] over one episode of each task.
fn episodes(width: u32, height: u32) -> (f64, usize) {
    let options = crate::synth::EpisodeOptions {
        width,
        height,
        hard_rate: 0.0,
        ..Default::default()
    };
    let mut frame = crate::synth::RgbdFrame::default();
    let (mut n, t) = (0, Instant::now());
    for (i, task) in crate::scene::Task::ALL.into_iter().enumerate() {
        let mut e = crate::synth::SyntheticEpisode::new(task, 100 + i as u64, &options);
        for f in 0..e.frames() {
            e.render(f, &mut frame);
        }
        n += e.frames();
    }
    (n as f64 / t.elapsed().as_secs_f64(), n)
}

pub fn run(
    width: u32,
    height: u32,
    frames: usize,
    preview: Option<&std::path::Path>,
) -> Result<CaptureBench, String> {
    let renderer = Renderer::new(Pinhole::d455(width, height));
    let world_to_cam = look_at(Point3::new(0.0, -0.6, 0.5), Point3::new(0.0, 0.1, 0.0)).inverse();
    let table = Mesh::plane(1.4, 1.0, 10);
    let bottle = Mesh::cylinder(0.035, 0.22, 48);
    let hand = Mesh::cuboid(Vector3::new(0.045, 0.02, 0.09));
    let forearm = Mesh::cylinder(0.035, 0.3, 24);
    let distractors = [
        Mesh::cuboid(Vector3::new(0.05, 0.04, 0.06)),
        Mesh::cylinder(0.04, 0.1, 32),
        Mesh::cuboid(Vector3::new(0.03, 0.08, 0.02)),
    ];
    let triangles = table.triangles.len()
        + bottle.triangles.len()
        + hand.triangles.len()
        + forearm.triangles.len()
        + distractors.iter().map(|d| d.triangles.len()).sum::<usize>();
    let mut frame = Frame::new(width, height);
    let mut depth = Vec::new();
    let noise = DepthNoise::default();
    let (mut render_s, mut over_s, mut noise_s) = (0.0, 0.0, 0.0);
    let mut still = None;
    for f in 0..frames {
        // A minimum-jerk carry from left to right, lifted 15 cm in the middle.
        let s = f as f32 / frames.max(1) as f32;
        let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let at = Vector3::new(
            -0.25 + 0.5 * mj,
            0.1,
            0.15 * (std::f32::consts::PI * mj).sin(),
        );
        let world = |t: Vector3<f32>, r: UnitQuaternion<f32>| {
            world_to_cam * Isometry3::from_parts(Translation3::from(t), r)
        };
        let upright = UnitQuaternion::identity();
        let mut objects = vec![
            Object {
                mesh: &table,
                pose: world(Vector3::new(0.0, 0.2, 0.0), upright),
                material: Material::Checker {
                    a: [182, 140, 92],
                    b: [150, 110, 70],
                    cell_m: 0.05,
                },
                label: 1,
            },
            Object {
                mesh: &bottle,
                pose: world(at, upright),
                material: Material::Solid([40, 120, 200]),
                label: 2,
            },
            Object {
                mesh: &hand,
                pose: world(at + Vector3::new(0.0, 0.05, 0.11), upright),
                material: Material::Solid([224, 172, 140]),
                label: 3,
            },
            Object {
                mesh: &forearm,
                pose: world(
                    at + Vector3::new(0.0, 0.07, 0.2),
                    UnitQuaternion::from_euler_angles(-1.2, 0.0, 0.0),
                ),
                material: Material::Solid([214, 160, 128]),
                label: 3,
            },
        ];
        for (i, d) in distractors.iter().enumerate() {
            objects.push(Object {
                mesh: d,
                pose: world(
                    Vector3::new(-0.3 + 0.3 * i as f32, 0.35, 0.06),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4 * i as f32),
                ),
                material: Material::Solid([90 + 50 * i as u8, 160, 90]),
                label: 4 + i as u16,
            });
        }
        let t = Instant::now();
        renderer.render_into(&objects, &mut frame);
        render_s += t.elapsed().as_secs_f64();
        // The same frame again, the table and distractors (all but the bottle and the hand)
        // from a layer drawn at the first frame.
        let still = still.get_or_insert_with(|| {
            let fixed: Vec<Object> = objects
                .iter()
                .filter(|o| o.label == 1 || o.label >= 4)
                .copied()
                .collect();
            renderer.layer(&fixed)
        });
        let moving: Vec<Object> = objects
            .iter()
            .filter(|o| (2..4).contains(&o.label))
            .copied()
            .collect();
        let t = Instant::now();
        renderer.render_over(still, &moving, &mut frame);
        over_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        noise.apply(&frame.depth, width as usize, f as u64, &mut depth);
        noise_s += t.elapsed().as_secs_f64();
        if let Some(p) = preview
            && f == frames / 2
        {
            crate::preview::save_rgbd(&frame, &depth, p).map_err(|e| e.to_string())?;
        }
    }
    let n = frames as f64;
    let (episode_fps, episode_frames) = episodes(width, height);
    Ok(CaptureBench {
        width,
        height,
        frames,
        triangles,
        render_fps: n / render_s,
        render_over_fps: n / over_s,
        noise_fps: n / noise_s,
        total_fps: n / (over_s + noise_s),
        episode_fps,
        episode_frames,
    })
}
