//! Collision checking with parry: the arm's links, the held object, the table and obstacles.
//!
//! This is the one place nalgebra meets parry's glam types. Link primitives are checked as
//! they are (cylinders as cylinders: a capsule's end caps would reach past a flange into the
//! object being grasped); the table is the half-space below z = 0 of
//! the base frame (the base stands on it). Every two links more than one joint apart on the
//! chain are tested against each other; a link and its neighbour are not (their shapes overlap
//! around the joint between them, which the real links clear by design).

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::details::{
    intersection_test_halfspace_support_map, intersection_test_support_map_support_map_with_params,
};
use parry3d::query::gjk::VoronoiSimplex;
use parry3d::shape::{Ball, Capsule, Cuboid, Cylinder, HalfSpace, SharedShape, SupportMap};
use psi_robot::{Robot, Shape};

use crate::hull::HullPoints;

fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.into_inner();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32)
            .normalize(),
    )
}

/// A parry shape for a primitive, and its pose in the primitive's frame (parry's cylinders
/// run along y, ours along z).
pub fn parry_shape(s: &Shape) -> (SharedShape, Isometry3<f64>) {
    match s {
        Shape::Cuboid(h) => (
            SharedShape::new(Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32))),
            Isometry3::identity(),
        ),
        Shape::Cylinder {
            radius,
            half_length,
        } => upright_cylinder(*radius, *half_length),
        Shape::Capsule {
            radius,
            half_length,
        } => (
            SharedShape::new(Capsule::new_z(*half_length as f32, *radius as f32)),
            Isometry3::identity(),
        ),
        Shape::Sphere(r) => (
            SharedShape::new(Ball::new(*r as f32)),
            Isometry3::identity(),
        ),
        Shape::ConvexHull(points) => {
            let p: Vec<Vector> = points
                .iter()
                .map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32))
                .collect();
            // psi-robot checked that the points span a volume; a hull parry still cannot build
            // becomes the ball around them.
            match SharedShape::convex_hull(&p) {
                Some(shape) => (shape, Isometry3::identity()),
                None => {
                    let n = points.len().max(1) as f64;
                    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
                    let r = points
                        .iter()
                        .map(|p| (p.coords - c).norm())
                        .fold(0.0, f64::max);
                    (
                        SharedShape::new(Ball::new(r as f32)),
                        Isometry3::translation(c.x, c.y, c.z),
                    )
                }
            }
        }
    }
}

/// An upright cylinder (an object of the scene) as a parry shape: parry's cylinders run
/// along y, ours along z.
pub fn upright_cylinder(radius: f64, half_height: f64) -> (SharedShape, Isometry3<f64>) {
    (
        SharedShape::new(Cylinder::new(half_height as f32, radius as f32)),
        Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
    )
}

/// Something the arm must not touch.
#[derive(Clone)]
pub struct Obstacle {
    pub name: String,
    pub pose: Isometry3<f64>,
    pub shape: SharedShape,
    /// The task's target: the held object may touch it, the arm may not.
    pub held_may_touch: bool,
}

impl Obstacle {
    /// A scene obstacle as capture's ground truth describes it (a box in the base frame).
    pub fn from_scene(o: &psi_msgs::SceneObstacle) -> Obstacle {
        let r =
            nalgebra::Rotation3::from_matrix(&nalgebra::Matrix3::from_row_slice(&o.pose.rotation));
        let t = o.pose.translation;
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(t[0], t[1], t[2]),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        );
        let h = o.half_extents_m;
        Obstacle {
            name: o.name.clone(),
            pose,
            shape: SharedShape::new(Cuboid::new(Vector::new(
                h[0] as f32,
                h[1] as f32,
                h[2] as f32,
            ))),
            held_may_touch: o.target,
        }
    }
}

/// What collided.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Contact {
    /// The robot link, or `held object`.
    pub link: String,
    /// `table`, an obstacle's name, or another link.
    pub with: String,
}

/// The collision model of one robot in one scene.
#[derive(Clone)]
pub struct CollisionWorld {
    links: Vec<(usize, String, Vec<(Isometry3<f64>, SharedShape)>)>,
    /// Link index pairs tested for self-collision.
    self_pairs: Vec<(usize, usize)>,
    /// Links that may touch the held object (and the object standing on the table).
    touch: Vec<bool>,
    /// Links on the base (not tested against the table they stand on).
    on_base: Vec<bool>,
    pub obstacles: Vec<Obstacle>,
    /// How deep the held object may sink into the table (it starts and ends resting on it).
    pub table_tolerance_m: f64,
    /// How deep an arm link may graze the object, standing or held, before it counts as a
    /// collision: 2 mm. The link polytopes reach up to ~1.5 % of a part's radius (under 1 mm on
    /// the arms' widest links) past the vendor's hull, and a free object is nudged by a grazing
    /// link, as in MuJoCo, rather than struck; a held one shifts in the fingers.
    pub graze_m: f64,
    /// The table top's height in the robot base frame (0: the base stands on the table).
    pub table_z_m: f64,
    /// The half-space below the table top (built once: `check` runs per tick).
    table: SharedShape,
    /// Each link's bounding sphere in its frame (centre, radius): the broad phase that spares
    /// most exact tests.
    spheres: Vec<(Vector3<f64>, f64)>,
    /// Each link shape that is a convex hull (the vendor link meshes), laid out for the
    /// link meshes), beside `links`' shapes.
    hulls: Vec<Vec<Option<Arc<HullPoints>>>>,
    /// Where each self pair's separating axes start in a [`SeparatingAxes`] (one slot per
    /// shape pair), and how many slots the self pairs take.
    pair_slots: Vec<usize>,
    self_slots: usize,
    /// Each link's first shape among all link shapes, and their count.
    shape_base: Vec<usize>,
    shape_count: usize,
}

/// The separating axis GJK last found for each pair of shapes a rollout tests, to start the
/// next test from: the arm moves millimetres between checks, so yesterday's axis still
/// separates and the test ends after one support query per shape. Only where GJK starts
/// changes, not what it answers (a pair is disjoint exactly when some axis separates it).
#[derive(Clone, Debug, Default)]
pub struct SeparatingAxes {
    axes: Vec<Vector>,
}

impl SeparatingAxes {
    fn slot(&mut self, i: usize, len: usize) -> &mut Vector {
        if self.axes.len() != len {
            self.axes = vec![Vector::ZERO; len];
        }
        &mut self.axes[i]
    }
}

/// How far apart along a separating axis two shapes must be for the axis to count: 1 µm,
/// above the f32 rounding of the support dot products at arm scale.
const GAP_M: f32 = 1e-6;

/// GJK between a hull and any support-mapped shape, started from (and updating) `axis`.
fn hull_meets(
    p1: &Pose,
    h1: &HullPoints,
    p2: &Pose,
    s2: &dyn SupportMap,
    axis: &mut Vector,
) -> bool {
    let pos12 = p1.inv_mul(p2);
    if *axis != Vector::ZERO {
        // Last time's axis still separates (every point of shape 1 below every point of
        // shape 2 along it): disjoint, for two support queries. This is a proof where GJK's
        // own answer is not: within ~2 mm of a box, parry's GJK can call a hull intersecting
        // that its distance query puts 1.6 mm away.
        let top1 = h1.local_support_point(*axis).dot(*axis);
        let bottom2 = s2.support_point(&pos12, -*axis).dot(*axis);
        if top1 + GAP_M * axis.length() < bottom2 {
            return false;
        }
    }
    let init = (*axis != Vector::ZERO).then_some(*axis);
    let (hit, dir) = intersection_test_support_map_support_map_with_params(
        &pos12,
        h1,
        s2,
        &mut VoronoiSimplex::new(),
        init,
    );
    *axis = dir;
    hit
}

/// The bounding sphere (centre, radius) of `shape` at `pose`, with a margin that covers the
/// f32 shapes' rounding.
fn ball(shape: &SharedShape, pose: &Isometry3<f64>) -> (Vector3<f64>, f64) {
    let b = shape.compute_bounding_sphere(&to_pose(pose));
    let c = b.center();
    (
        Vector3::new(c.x as f64, c.y as f64, c.z as f64),
        b.radius() as f64 + 1e-4,
    )
}

/// A sphere holding every shape (each at its pose in a common frame).
fn bounding_sphere(shapes: &[(Isometry3<f64>, SharedShape)]) -> (Vector3<f64>, f64) {
    let balls: Vec<(Vector3<f64>, f64)> = shapes.iter().map(|(p, s)| ball(s, p)).collect();
    let centre = balls.iter().map(|(c, _)| c).sum::<Vector3<f64>>() / balls.len().max(1) as f64;
    let radius = balls
        .iter()
        .map(|(c, r)| (c - centre).norm() + r)
        .fold(0.0, f64::max);
    (centre, radius)
}

fn intersects(p1: &Pose, s1: &SharedShape, p2: &Pose, s2: &SharedShape) -> bool {
    parry3d::query::intersection_test(p1, s1.as_ref(), p2, s2.as_ref())
        .map(|r| r.intersecting)
        .unwrap_or(false)
}

impl CollisionWorld {
    pub fn new(robot: &Robot, obstacles: Vec<Obstacle>) -> CollisionWorld {
        let links: Vec<(usize, String, Vec<(Isometry3<f64>, SharedShape)>)> = robot
            .links
            .iter()
            .enumerate()
            .filter(|(_, l)| !l.shapes.is_empty())
            .map(|(i, l)| {
                let shapes = l.shapes.iter().map(|(p, s)| {
                    let (shape, local) = parry_shape(s);
                    (p * local, shape)
                });
                (i, l.name.clone(), shapes.collect())
            })
            .collect();
        let touch = links
            .iter()
            .map(|(_, n, _)| robot.config.touch_links.contains(n))
            .collect();
        let on_base = links
            .iter()
            .map(|(i, _, _)| robot.links[*i].joint.is_none_or(|j| j == 0))
            .collect();
        let mut world = CollisionWorld {
            links,
            self_pairs: Vec::new(),
            touch,
            on_base,
            obstacles,
            table_tolerance_m: 0.005,
            graze_m: 0.002,
            table_z_m: 0.0,
            table: SharedShape::new(HalfSpace::new(Vector::Z)),
            spheres: Vec::new(),
            hulls: Vec::new(),
            pair_slots: Vec::new(),
            self_slots: 0,
            shape_base: Vec::new(),
            shape_count: 0,
        };
        world.hulls = world
            .links
            .iter()
            .map(|(_, _, shapes)| {
                shapes
                    .iter()
                    .map(|(_, s)| {
                        s.as_convex_polyhedron()
                            .map(|p| Arc::new(HullPoints::new(p)))
                    })
                    .collect()
            })
            .collect();
        for (_, _, shapes) in &world.links {
            world.shape_base.push(world.shape_count);
            world.shape_count += shapes.len();
        }
        world.spheres = world
            .links
            .iter()
            .map(|(_, _, s)| bounding_sphere(s))
            .collect();
        // Self-collision pairs: every two links more than one joint apart on the chain (a
        // link and its neighbour meet at the joint between them, which the real links clear
        // by design).
        let n = world.links.len();
        let pairs = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .filter(|&(a, b)| (world.chain(robot, a) - world.chain(robot, b)).abs() > 1)
            .collect();
        world.self_pairs = pairs;
        for &(a, b) in &world.self_pairs {
            world.pair_slots.push(world.self_slots);
            world.self_slots += world.links[a].2.len() * world.links[b].2.len();
        }
        world
    }

    /// The movable joint a link rides on (-1: the base).
    fn chain(&self, robot: &Robot, i: usize) -> i64 {
        robot.links[self.links[i].0].joint.map_or(-1, |j| j as i64)
    }

    /// Every pair of the arm's links that overlaps at posture `q` among those tested for
    /// self-collision (more than one joint apart): none at the home posture and the anchors'
    /// pre-grasps on the shipped arms.
    pub fn self_contacts(&self, robot: &Robot, q: &[f64]) -> Vec<(String, String)> {
        let poses = self.link_shape_poses(robot, q);
        self.self_pairs
            .iter()
            .filter(|&&(a, b)| {
                poses[a]
                    .iter()
                    .any(|(pa, sa)| poses[b].iter().any(|(pb, sb)| intersects(pa, sa, pb, sb)))
            })
            .map(|&(a, b)| (self.links[a].1.clone(), self.links[b].1.clone()))
            .collect()
    }

    /// The same robot in a scene with these obstacles (the self-collision pairs are kept).
    pub fn with_obstacles(&self, obstacles: Vec<Obstacle>) -> CollisionWorld {
        CollisionWorld {
            obstacles,
            ..self.clone()
        }
    }

    fn link_shape_poses(&self, robot: &Robot, q: &[f64]) -> Vec<Vec<(Pose, SharedShape)>> {
        let k = robot.forward(q);
        let all = robot.link_poses(&k);
        self.links
            .iter()
            .map(|(i, _, shapes)| {
                shapes
                    .iter()
                    .map(|(p, s)| (to_pose(&(all[*i] * p)), s.clone()))
                    .collect()
            })
            .collect()
    }

    /// The first link (other than those allowed to touch it) that sinks more than
    /// [`graze_m`](Self::graze_m) into the object standing on the table (`shape` at `pose` in
    /// the base frame) at posture `q`, with its depth.
    pub fn standing_contact(
        &self,
        robot: &Robot,
        q: &[f64],
        shape: &SharedShape,
        pose: &Isometry3<f64>,
    ) -> Option<(Contact, f64)> {
        self.standing_contact_links(&robot.link_poses(&robot.forward(q)), shape, pose)
    }

    /// [`standing_contact`](Self::standing_contact) with the robot's link poses at the
    /// posture.
    pub fn standing_contact_links(
        &self,
        all: &[Isometry3<f64>],
        shape: &SharedShape,
        pose: &Isometry3<f64>,
    ) -> Option<(Contact, f64)> {
        let object = ball(shape, pose);
        let object_pose = to_pose(pose);
        for (li, (i, name, shapes)) in self.links.iter().enumerate() {
            let (c, r) = &self.spheres[li];
            let centre = (all[*i] * nalgebra::Point3::from(*c)).coords;
            if self.touch[li] || (centre - object.0).norm() > r + object.1 {
                continue;
            }
            for (p, s) in shapes {
                if let Some(depth) = self.sinks(&to_pose(&(all[*i] * p)), s, &object_pose, shape) {
                    let with = "held object".to_string();
                    return Some((
                        Contact {
                            link: name.clone(),
                            with,
                        },
                        depth,
                    ));
                }
            }
        }
        None
    }

    /// How deep a link's shape sinks into the object, where deeper than the graze allowed.
    fn sinks(&self, p: &Pose, s: &SharedShape, op: &Pose, os: &SharedShape) -> Option<f64> {
        let depth = match parry3d::query::contact(p, s.as_ref(), op, os.as_ref(), 0.0) {
            Ok(Some(c)) => -c.dist as f64,
            Ok(None) => return None,
            // A pair parry has no contact query for: any overlap counts.
            Err(_) if intersects(p, s, op, os) => f64::INFINITY,
            Err(_) => return None,
        };
        (depth > self.graze_m).then_some(depth)
    }

    /// The first contact at configuration `q`, holding `held` (its shape and pose in the base
    /// frame), if any.
    pub fn check(
        &self,
        robot: &Robot,
        q: &[f64],
        held: Option<(&SharedShape, &Isometry3<f64>)>,
    ) -> Option<Contact> {
        self.check_from(robot, q, held, &mut SeparatingAxes::default())
    }

    /// [`check`](Self::check), starting each exact test from the axis that separated the same
    /// two shapes last time (`axes`: one per rollout, passed to every check along it).
    pub fn check_from(
        &self,
        robot: &Robot,
        q: &[f64],
        held: Option<(&SharedShape, &Isometry3<f64>)>,
        axes: &mut SeparatingAxes,
    ) -> Option<Contact> {
        self.check_links(&robot.link_poses(&robot.forward(q)), held, axes)
    }

    /// [`check_from`](Self::check_from) with the robot's link poses (`Robot::link_poses`) at
    /// the posture.
    pub fn check_links(
        &self,
        all: &[Isometry3<f64>],
        held: Option<(&SharedShape, &Isometry3<f64>)>,
        axes: &mut SeparatingAxes,
    ) -> Option<Contact> {
        type Placed<'a> = (Pose, &'a SharedShape, Option<&'a HullPoints>);
        let poses: Vec<Vec<Placed>> = self
            .links
            .iter()
            .zip(&self.hulls)
            .map(|((i, _, shapes), hulls)| {
                shapes
                    .iter()
                    .zip(hulls)
                    .map(|((p, s), h)| (to_pose(&(all[*i] * p)), s, h.as_deref()))
                    .collect()
            })
            .collect();
        // Broad phase: the links' spheres in the base frame, and the obstacles' and held
        // object's. Only where two spheres meet are the shapes tested.
        let spheres: Vec<(Vector3<f64>, f64)> = self
            .links
            .iter()
            .zip(&self.spheres)
            .map(|((i, _, _), (c, r))| ((all[*i] * nalgebra::Point3::from(*c)).coords, *r))
            .collect();
        let near =
            |a: &(Vector3<f64>, f64), b: &(Vector3<f64>, f64)| (a.0 - b.0).norm() <= a.1 + b.1;
        let obstacle_balls: Vec<(Vector3<f64>, f64)> = self
            .obstacles
            .iter()
            .map(|o| ball(&o.shape, &o.pose))
            .collect();
        let held_ball = held.map(|(hs, hp)| ball(hs, hp));
        let table = &self.table;
        let ground = Pose::from_parts(
            Vector::new(0.0, 0.0, self.table_z_m as f32),
            parry3d::math::Rotation::IDENTITY,
        );
        let half_space = HalfSpace::new(Vector::Z);
        let contact = |link: &str, with: &str| {
            Some(Contact {
                link: link.into(),
                with: with.into(),
            })
        };
        let slots = self.self_slots + self.shape_count * self.obstacles.len();
        for (li, shapes) in poses.iter().enumerate() {
            let name = &self.links[li].1;
            let sphere = &spheres[li];
            let above_table = sphere.0.z - sphere.1 > self.table_z_m;
            for (si, (p, s, h)) in shapes.iter().enumerate() {
                if !self.on_base[li] && !above_table {
                    // parry's own test (support point of the link along −z below the top),
                    // with the hull laid out for the scan where the link has one.
                    let hit = match h {
                        Some(h) => intersection_test_halfspace_support_map(
                            &ground.inv_mul(p),
                            &half_space,
                            *h,
                        ),
                        None => intersects(p, s, &ground, table),
                    };
                    if hit {
                        return contact(name, "table");
                    }
                }
                for (oi, (o, ob)) in self.obstacles.iter().zip(&obstacle_balls).enumerate() {
                    if !near(sphere, ob) {
                        continue;
                    }
                    let op = to_pose(&o.pose);
                    let hit = match (h, o.shape.as_support_map()) {
                        (Some(h), Some(os)) => {
                            let slot = self.self_slots
                                + (self.shape_base[li] + si) * self.obstacles.len()
                                + oi;
                            hull_meets(p, h, &op, os, axes.slot(slot, slots))
                        }
                        _ => intersects(p, s, &op, &o.shape),
                    };
                    if hit {
                        return contact(name, &o.name);
                    }
                }
                if let Some((hs, hp)) = held
                    && !self.touch[li]
                    && held_ball.as_ref().is_some_and(|hb| near(sphere, hb))
                    && self.sinks(p, s, &to_pose(hp), hs).is_some()
                {
                    return contact(name, "held object");
                }
            }
        }
        for (pi, &(a, b)) in self.self_pairs.iter().enumerate() {
            if !near(&spheres[a], &spheres[b]) {
                continue;
            }
            let nb = poses[b].len();
            for (ia, (pa, sa, ha)) in poses[a].iter().enumerate() {
                for (ib, (pb, sb, hb)) in poses[b].iter().enumerate() {
                    let hit = match (ha, hb) {
                        (Some(ha), Some(hb)) => {
                            let slot = self.pair_slots[pi] + ia * nb + ib;
                            hull_meets(pa, ha, pb, *hb, axes.slot(slot, slots))
                        }
                        _ => intersects(pa, sa, pb, sb),
                    };
                    if hit {
                        return contact(&self.links[a].1, &self.links[b].1);
                    }
                }
            }
        }
        if let Some((hs, hp)) = held {
            // The object may rest on the table, not sink into it.
            let raised = Isometry3::translation(0.0, 0.0, self.table_tolerance_m) * hp;
            if intersects(&to_pose(&raised), hs, &ground, table) {
                return contact("held object", "table");
            }
            for o in self.obstacles.iter().filter(|o| !o.held_may_touch) {
                if intersects(&to_pose(hp), hs, &to_pose(&o.pose), &o.shape) {
                    return contact("held object", &o.name);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::anchors::AnchorGrid;
    use nalgebra::Point3;
    use psi_robot::ik::{self, StepStats};

    impl CollisionWorld {
        /// parry's distance between link `a` and link or obstacle `b` at `q`.
        fn distance(&self, robot: &Robot, q: &[f64], a: &str, b: &str) -> f32 {
            let poses = self.link_shape_poses(robot, q);
            let shapes = |n: &str| -> Vec<(Pose, SharedShape)> {
                match self.links.iter().position(|l| l.1 == n) {
                    Some(li) => poses[li].clone(),
                    None => self
                        .obstacles
                        .iter()
                        .filter(|o| o.name == n)
                        .map(|o| (to_pose(&o.pose), o.shape.clone()))
                        .collect(),
                }
            };
            let (sa, sb) = (shapes(a), shapes(b));
            assert!(!sa.is_empty() && !sb.is_empty(), "{a} {b}");
            sa.iter()
                .flat_map(|(pa, a)| {
                    sb.iter().map(move |(pb, b)| {
                        parry3d::query::distance(pa, a.as_ref(), pb, b.as_ref())
                            .unwrap()
                            .distance
                    })
                })
                .fold(f32::INFINITY, f32::min)
        }
    }

    #[test]
    fn no_two_links_touch_at_home_or_at_the_anchors_pre_grasps() {
        // An object where the demonstrations start (capture's scenes: x 0.40–0.55 m, y
        // −0.20–0.05 m), mid-height of a bottle.
        let u = Point3::new(0.475, -0.075, 0.08);
        for name in psi_robot::ROBOTS {
            let robot = Robot::load(name).unwrap();
            let world = CollisionWorld::new(&robot, Vec::new());
            assert!(
                world.self_pairs.len() >= 10,
                "{name}: {}",
                world.self_pairs.len()
            );
            let home = world.self_contacts(&robot, robot.home());
            assert!(home.is_empty(), "{name} at home: {home:?}");
            let mut reached = 0;
            for a in AnchorGrid::default().grasps(&u) {
                let Ok(q) = ik::solve(&robot, &a.pregrasp, None, &mut StepStats::default()) else {
                    continue;
                };
                reached += 1;
                let c = world.self_contacts(&robot, &q);
                if (name, a.index) == ("ur5e", 2) {
                    // Reaching back over its own base at 10°, IK's UR5e posture folds the
                    // forearm onto the base: a real collision, which the label must report.
                    assert!(c.contains(&("base".into(), "forearm_link".into())), "{c:?}");
                    continue;
                }
                assert!(
                    c.is_empty(),
                    "{name} at anchor {}'s pre-grasp: {c:?}",
                    a.index
                );
            }
            assert!(reached >= 4, "{name}: {reached} pre-grasps reached");
        }
    }

    /// Warm-started checks along a motion answer as cold ones do: from home to each
    /// anchor's pre-grasp, past a box in the arm's way, and into the UR5e's folded posture
    /// whose forearm meets its base.
    #[test]
    fn checks_started_from_last_times_axes_answer_as_cold_checks() {
        let u = Point3::new(0.475, -0.075, 0.08);
        let (mut contacts, mut false_positives) = (0, 0);
        for name in psi_robot::ROBOTS {
            let robot = Robot::load(name).unwrap();
            let box_in_the_way = Obstacle {
                name: "box".into(),
                pose: Isometry3::translation(0.35, -0.1, 0.25),
                shape: SharedShape::cuboid(0.05, 0.05, 0.05),
                held_may_touch: false,
            };
            let world = CollisionWorld::new(&robot, vec![box_in_the_way]);
            for a in AnchorGrid::default().grasps(&u) {
                let Ok(goal) = ik::solve(&robot, &a.pregrasp, None, &mut StepStats::default())
                else {
                    continue;
                };
                let mut axes = SeparatingAxes::default();
                for k in 0..=60 {
                    let s = k as f64 / 60.0;
                    let q: Vec<f64> = robot
                        .home()
                        .iter()
                        .zip(&goal)
                        .map(|(h, g)| h + (g - h) * s)
                        .collect();
                    let cold = world.check(&robot, &q, None);
                    let warm = world.check_from(&robot, &q, None, &mut axes);
                    assert_eq!(
                        warm.is_some(),
                        cold.is_some(),
                        "{name}, anchor {}, step {k}",
                        a.index
                    );
                    if warm != cold {
                        // Where the two name different links, the cold answer is GJK's false
                        // positive: parry's distance query puts that pair apart, and the warm
                        // answer's pair in contact.
                        let gap = |c: &Contact| world.distance(&robot, &q, &c.link, &c.with);
                        let (w, c) = (warm.as_ref().unwrap(), cold.as_ref().unwrap());
                        assert!(gap(c) > 0.0 && gap(w) == 0.0, "{name} {k}: {w:?} {c:?}");
                        false_positives += 1;
                    }
                    contacts += usize::from(cold.is_some());
                }
            }
        }
        // The motions do meet things (the box, the UR5e's base), so both answers were tested.
        assert!(contacts > 0);
        assert!(
            false_positives < contacts,
            "{false_positives} of {contacts}"
        );
    }

    #[test]
    fn a_link_may_graze_the_standing_object_but_not_sink_into_it() {
        let robot = Robot::load("panda").unwrap();
        let world = CollisionWorld::new(&robot, Vec::new());
        let q = robot.home().to_vec();
        let all = robot.link_poses(&robot.forward(&q));
        // A link the object may not touch, and the point on its shape nearest a point 5 cm
        // above it: a ball of radius ρ placed along that normal sinks `depth` into the link
        // (the first link where a ball 1 mm clear of it touches nothing else).
        let rho = 0.02;
        let object = SharedShape::ball(rho);
        let place = |li: usize, depth: f64| {
            let (i, _, shapes) = &world.links[li];
            let (p, shape) = &shapes[0];
            let pose = to_pose(&(all[*i] * p));
            let centre = all[*i] * Point3::from(world.spheres[li].0);
            let above = centre + Vector3::new(0.0, 0.0, world.spheres[li].1 + 0.05);
            let above = Vector::new(above.x as f32, above.y as f32, above.z as f32);
            let surface = shape.project_point(&pose, above, true).point;
            let c = surface + (above - surface).normalize() * (rho - depth as f32);
            Isometry3::translation(c.x as f64, c.y as f64, c.z as f64)
        };
        let strict = CollisionWorld {
            graze_m: 0.0,
            ..world.clone()
        };
        let li = (0..world.links.len())
            .find(|&li| {
                !world.touch[li]
                    && !world.on_base[li]
                    && strict
                        .standing_contact(&robot, &q, &object, &place(li, -0.001))
                        .is_none()
            })
            .expect("a link with room above it");
        let name = &world.links[li].1;
        let at = |depth: f64| place(li, depth);
        for depth in [0.0005, 0.0015] {
            let c = world.standing_contact(&robot, &q, &object, &at(depth));
            assert!(c.is_none(), "{name}, {depth} m deep: {c:?}");
        }
        let (c, depth) = world
            .standing_contact(&robot, &q, &object, &at(0.004))
            .expect("4 mm deep is a collision");
        assert_eq!(
            (c.link.as_str(), c.with.as_str()),
            (name.as_str(), "held object")
        );
        // Parry's depth is the shortest way out, at most how far the ball was pushed in.
        assert!(depth > 0.002 && depth < 0.0045, "{depth}");
        // The held object obeys the same graze.
        let held = |depth: f64| world.check(&robot, &q, Some((&object, &at(depth))));
        assert!(held(0.0015).is_none());
        assert!(held(0.004).is_some());
        // With no graze allowed, any overlap is one.
        assert!(
            strict
                .standing_contact(&robot, &q, &object, &at(0.0005))
                .is_some()
        );
    }
}
