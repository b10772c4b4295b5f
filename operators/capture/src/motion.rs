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
    let up = |p: &Isometry3<f32>, dz: f32| {
        Isometry3::from_parts(
            Translation3::from(p.translation.vector + Vector3::new(0.0, 0.0, dz)),
            p.rotation,
        )
    };
    let place = |x: f32, y: f32, z: f32, r: UnitQuaternion<f32>| {
        Isometry3::from_parts(Translation3::new(x, y, z), r)
    };
    let r0 = p0.rotation;
    let mut keys = vec![Key {
        pose: p0,
        duration_s: u(0.2, 0.4),
    }];
    let lift = up(&p0, u(0.10, 0.18));
    keys.push(Key {
        pose: lift,
        duration_s: u(0.5, 0.9),
    });
    match scene.task {
        Task::PickPlace => {
            let z = lift.translation.z;
            keys.push(Key {
                pose: place(target.x, target.y, z, r0),
                duration_s: pace * u(0.8, 1.8),
            });
            keys.push(Key {
                pose: place(target.x, target.y, 0.0, r0),
                duration_s: u(0.5, 0.9),
            });
            keys.push(Key {
                pose: place(target.x, target.y, 0.0, r0),
                duration_s: u(0.2, 0.5),
            });
        }
        Task::Pour => {
            // Beside the bowl (on the side the object comes from), above its rim, then tilt
            // 90–130° towards it about the horizontal axis across that direction.
            let from = (p0.translation.vector - target).xy().normalize();
            let side = Vector3::new(from.x, from.y, 0.0) * 0.11;
            let above = place(target.x + side.x, target.y + side.y, u(0.14, 0.2), r0);
            keys.push(Key {
                pose: above,
                duration_s: pace * u(0.8, 1.6),
            });
            let axis = Vector3::z().cross(&(-side)).normalize();
            let tilt = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                u(90f32, 130.0).to_radians(),
            );
            // A careful pour: the tilt takes over a second (a robot wrist can follow it).
            keys.push(Key {
                pose: Isometry3::from_parts(above.translation, tilt * r0),
                duration_s: u(1.1, 1.7),
            });
            keys.push(Key {
                pose: Isometry3::from_parts(above.translation, tilt * r0),
                duration_s: u(0.3, 0.5),
            });
            keys.push(Key {
                pose: above,
                duration_s: u(0.7, 1.0),
            });
        }
        Task::Stir => {
            let over = place(target.x, target.y, 0.22, r0);
            keys.push(Key {
                pose: over,
                duration_s: pace * u(0.8, 1.4),
            });
            let dip = 0.05;
            let radius = u(0.035, 0.06);
            let turns = u(1.0, 2.0);
            let steps = (turns * 8.0).ceil() as usize;
            let per = u(0.9, 1.4) / 8.0;
            keys.push(Key {
                pose: place(target.x + radius, target.y, dip, r0),
                duration_s: 0.6,
            });
            for k in 1..=steps {
                let a = k as f32 / 8.0 * std::f32::consts::TAU;
                keys.push(Key {
                    pose: place(
                        target.x + radius * a.cos(),
                        target.y + radius * a.sin(),
                        dip,
                        r0,
                    ),
                    duration_s: per,
                });
            }
            keys.push(Key {
                pose: over,
                duration_s: u(0.5, 0.8),
            });
        }
        Task::Draw => {
            // The whiteboard lies on the table (the paper's draw region is a flat cylinder, 5 cm
            // high). The marker stands writing end down (its frame's origin); the human holds
            // it tilted 5–15° towards themselves (+x), carries it over the board, touches the
            // surface and draws, then lifts it off.
            let board_top = scene.target.pose.translation.z * 2.0;
            let lean =
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), u(5f32, 15.0).to_radians())
                    * r0;
            let (x0, y0) = (target.x + u(-0.05, -0.01), target.y + u(-0.12, -0.08));
            keys.push(Key {
                pose: place(x0, y0, board_top + u(0.03, 0.05), lean),
                duration_s: pace * u(1.0, 1.6),
            });
            keys.push(Key {
                pose: place(x0, y0, board_top, lean),
                duration_s: u(0.3, 0.5),
            });
            // A zigzag of three strokes in contact: ~27 cm of ink (the criterion asks for 20)
            // within 11 cm of its middle (the criterion's board region has a 12 cm radius).
            let (dy, dx) = (u(0.06, 0.072), u(0.05, 0.07));
            for k in 1..=3 {
                let x = if k % 2 == 1 { x0 + dx } else { x0 };
                keys.push(Key {
                    pose: place(x, y0 + k as f32 * dy, board_top, lean),
                    duration_s: u(0.45, 0.7),
                });
            }
            keys.push(Key {
                pose: place(x0 + dx, y0 + 3.0 * dy, board_top + 0.06, lean),
                duration_s: u(0.3, 0.6),
            });
        }
    }
    let mut out = Vec::new();
    let mut prev = keys[0].pose;
    let hold = (keys[0].duration_s * FPS) as usize;
    out.extend(std::iter::repeat_n(prev, hold.max(1)));
    // A human moving further takes longer: a minimum-jerk segment peaks at 1.875× its mean
    // speed, and the object's centre stays under 0.55 m/s (1.8 cm per frame, inside the
    // trackers' 2 cm) unless the demonstration is hasty.
    let centre = nalgebra::Point3::new(0.0, 0.0, scene.object_height / 2.0);
    for k in &keys[1..] {
        let mut n = ((k.duration_s * FPS).round() as usize).max(1);
        if !fast {
            let d = (k.pose * centre - prev * centre).norm();
            n = n.max((1.875 * d / (0.55 / FPS)).ceil() as usize);
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Scene, Task};

    #[test]
    fn the_marker_starts_beside_the_board_then_draws_on_its_surface() {
        for seed in 0..20 {
            let scene = Scene::sample(Task::Draw, seed);
            let board = scene.target.pose.translation.vector;
            let top = 2.0 * board.z;
            let on_board = |p: &Isometry3<f32>| {
                (p.translation.x - board.x).abs() < 0.13 && (p.translation.y - board.y).abs() < 0.16
            };
            let poses = trajectory(&scene, seed, false);
            assert!(
                !on_board(&poses[0]),
                "seed {seed}: the marker starts on the board"
            );
            // The writing end (the marker's origin) never goes into the board, and draws more
            // than the criterion's 20 cm on its surface.
            let mut ink = 0.0;
            for w in poses.windows(2) {
                for p in w {
                    assert!(
                        !on_board(p) || p.translation.z > top - 1e-4,
                        "seed {seed}: the marker goes into the board"
                    );
                }
                if w.iter()
                    .all(|p| on_board(p) && p.translation.z < top + 1e-3)
                {
                    ink += (w[1].translation.vector - w[0].translation.vector).norm();
                }
            }
            assert!(ink > 0.22 && ink < 0.4, "seed {seed}: {ink} m of ink");
        }
    }

    #[test]
    fn humans_move_the_object_at_most_2_cm_per_frame_unless_hasty() {
        // The trackers reject faster steps (the paper's 2 cm); fast-motion hard cases exceed it.
        for task in Task::ALL {
            for seed in 0..10 {
                let scene = Scene::sample(task, seed);
                let top = |p: &Isometry3<f32>| {
                    p * nalgebra::Point3::new(0.0, 0.0, scene.object_height / 2.0)
                };
                let fastest = |fast| {
                    trajectory(&scene, seed, fast)
                        .windows(2)
                        .map(|w| (top(&w[1]) - top(&w[0])).norm())
                        .fold(0.0f32, f32::max)
                };
                assert!(
                    fastest(false) < 0.02,
                    "{} {seed}: {} m per frame",
                    task.name(),
                    fastest(false)
                );
                assert!(fastest(true) >= fastest(false));
                if task == Task::PickPlace {
                    assert!(fastest(true) > 0.02, "a hasty carry outruns the trackers");
                }
            }
        }
    }
}
