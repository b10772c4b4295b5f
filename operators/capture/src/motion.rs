//! Human-like object motion per task: minimum-jerk segments between keyframes, with durations
//! and places varied per episode, sampled at 30 fps.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::scene::{Scene, Task};

pub const FPS: f32 = 30.0;

/// Minimum-jerk time scaling: 0 → 1 with zero velocity and acceleration at both ends.
pub fn min_jerk(s: f32) -> f32 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// A keyframe: where the object is, reached after `duration_s` from the previous one.
#[derive(Clone, Copy, Debug)]
struct Key {
    pose: Isometry3<f32>,
    duration_s: f32,
}

fn interpolate(a: &Isometry3<f32>, b: &Isometry3<f32>, s: f32) -> Isometry3<f32> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let r = a.rotation.slerp(&b.rotation, s);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// The object's pose (world frame) in every frame of the demonstration of `scene`. With
/// `fast`, the main transport segment (carry, move to the bowl, the pot or the board) takes
/// a quarter of its usual time: a hasty human, whose motion blurs the camera's images.
pub fn trajectory(scene: &Scene, seed: u64, fast: bool) -> Vec<Isometry3<f32>> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x0d3);
    let mut u = |a: f32, b: f32| a + (b - a) * rng.random::<f32>();
    let pace = if fast { 0.25 } else { 1.0 };
    let p0 = scene.object.pose;
    let target = scene.target.pose.translation.vector;
    let up = |p: &Isometry3<f32>, dz: f32| Isometry3::from_parts(Translation3::from(p.translation.vector + Vector3::new(0.0, 0.0, dz)), p.rotation);
    let place = |x: f32, y: f32, z: f32, r: UnitQuaternion<f32>| Isometry3::from_parts(Translation3::new(x, y, z), r);
    let r0 = p0.rotation;
    let mut keys = vec![Key { pose: p0, duration_s: u(0.2, 0.4) }];
    let lift = up(&p0, u(0.10, 0.18));
    keys.push(Key { pose: lift, duration_s: u(0.5, 0.9) });
    match scene.task {
        Task::PickPlace => {
            let z = lift.translation.z;
            keys.push(Key { pose: place(target.x, target.y, z, r0), duration_s: pace * u(0.8, 1.8) });
            keys.push(Key { pose: place(target.x, target.y, 0.0, r0), duration_s: u(0.5, 0.9) });
            keys.push(Key { pose: place(target.x, target.y, 0.0, r0), duration_s: u(0.2, 0.5) });
        }
        Task::Pour => {
            // Beside the bowl (on the side the object comes from), above its rim, then tilt
            // 90–130° towards it about the horizontal axis across that direction.
            let from = (p0.translation.vector - target).xy().normalize();
            let side = Vector3::new(from.x, from.y, 0.0) * 0.11;
            let above = place(target.x + side.x, target.y + side.y, u(0.14, 0.2), r0);
            keys.push(Key { pose: above, duration_s: pace * u(0.8, 1.6) });
            let axis = Vector3::z().cross(&(-side)).normalize();
            let tilt = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), u(90f32, 130.0).to_radians());
            // A careful pour: the tilt takes over a second (a robot wrist can follow it).
            keys.push(Key { pose: Isometry3::from_parts(above.translation, tilt * r0), duration_s: u(1.1, 1.7) });
            keys.push(Key { pose: Isometry3::from_parts(above.translation, tilt * r0), duration_s: u(0.3, 0.5) });
            keys.push(Key { pose: above, duration_s: u(0.7, 1.0) });
        }
        Task::Stir => {
            let over = place(target.x, target.y, 0.22, r0);
            keys.push(Key { pose: over, duration_s: pace * u(0.8, 1.4) });
            let dip = 0.05;
            let radius = u(0.035, 0.06);
            let turns = u(1.0, 2.0);
            let steps = (turns * 8.0).ceil() as usize;
            let per = u(0.9, 1.4) / 8.0;
            keys.push(Key { pose: place(target.x + radius, target.y, dip, r0), duration_s: 0.6 });
            for k in 1..=steps {
                let a = k as f32 / 8.0 * std::f32::consts::TAU;
                keys.push(Key { pose: place(target.x + radius * a.cos(), target.y + radius * a.sin(), dip, r0), duration_s: per });
            }
            keys.push(Key { pose: over, duration_s: u(0.5, 0.8) });
        }
        Task::Draw => {
            // The marker stands on its cap, writing end down (its frame's origin); turned so that
            // end points at the board (+x), it touches the board, then draws a stroke.
            let board_x = target.x - 0.01;
            let point = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f32::consts::FRAC_PI_2) * r0;
            let (y0, z0) = (target.y + u(-0.12, -0.04), u(0.10, 0.18));
            // Turning the marker a quarter turn takes a human a second or two.
            keys.push(Key { pose: place(board_x - 0.05, y0, z0, point), duration_s: pace * u(1.2, 2.0) });
            keys.push(Key { pose: place(board_x, y0, z0, point), duration_s: u(0.3, 0.5) });
            // A zigzag of three strokes in contact: ~27 cm of ink (the criterion asks for 20)
            // within 11 cm of its middle (the criterion's board region has a 12 cm radius).
            let (dy, dz) = (u(0.06, 0.072), u(0.05, 0.07));
            for k in 1..=3 {
                let z = if k % 2 == 1 { z0 + dz } else { z0 };
                keys.push(Key { pose: place(board_x, y0 + k as f32 * dy, z, point), duration_s: u(0.45, 0.7) });
            }
            keys.push(Key { pose: place(board_x - 0.06, y0 + 3.0 * dy, z0 + dz, point), duration_s: u(0.3, 0.6) });
        }
    }
    let mut out = Vec::new();
    let mut prev = keys[0].pose;
    let hold = (keys[0].duration_s * FPS) as usize;
    out.extend(std::iter::repeat_n(prev, hold.max(1)));
    for k in &keys[1..] {
        let n = ((k.duration_s * FPS).round() as usize).max(1);
        for i in 1..=n {
            out.push(interpolate(&prev, &k.pose, min_jerk(i as f32 / n as f32)));
        }
        prev = k.pose;
    }
    // A hasty demonstration still lasts 3 s: the human holds still at the end.
    let min = (3.0 * FPS) as usize;
    if out.len() < min {
        out.resize(min, prev);
    }
    out
}
