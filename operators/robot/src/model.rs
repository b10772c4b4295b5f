//! A robot arm as PSI simulates it: the serial chain from the base link to the TCP, read from
//! a URDF (`urdf-rs`), its collision primitives, and the facts of `robot.yaml` beside it.
//!
//! Fixed joints are folded into the transforms of the movable ones, so forward kinematics is
//! one multiply per movable joint. Links that hang off the chain by fixed joints (a gripper's
//! fingers) ride on the last movable joint before them. Only revolute and continuous joints
//! move; a movable joint off the chain to the TCP (a gripper's own finger joints, say) is an
//! error, because a rigid grasp does not use it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Deserialize;

/// What is wrong with a robot description; names the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read `{path}`: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("`{path}`: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("unknown robot `{name}` (known: {known})")]
    Unknown { name: String, known: String },
}

/// A collision shape, in its link's frame at `pose`.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Half extents.
    Cuboid(Vector3<f64>),
    /// Along the local z axis, centred.
    Cylinder {
        radius: f64,
        half_length: f64,
    },
    Capsule {
        radius: f64,
        half_length: f64,
    },
    Sphere(f64),
    /// The convex hull of these points (a URDF `<mesh>`: the vertices of its OBJ file).
    ConvexHull(std::sync::Arc<[Point3<f64>]>),
}

/// One movable joint of the chain.
#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    /// The joint frame in the previous movable joint's frame (fixed joints folded in).
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    /// Position limits (±∞ for a continuous joint).
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s.
    pub velocity: f64,
}

/// A link with collision shapes, attached to the chain.
#[derive(Clone, Debug)]
pub struct Link {
    pub name: String,
    /// The movable joint it moves with (`None`: fixed to the base).
    pub joint: Option<usize>,
    /// Its pose in that joint's frame.
    pub offset: Isometry3<f64>,
    pub shapes: Vec<(Isometry3<f64>, Shape)>,
}

/// A frame on the chain (flange, TCP).
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub joint: Option<usize>,
    pub offset: Isometry3<f64>,
}

/// `robot.yaml`: what the URDF does not say.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// One line for `psi robot list`.
    pub title: String,
    /// The URDF link of the tool centre point (between the fingertips, z = approach).
    pub tcp: String,
    /// The URDF link of the tool flange.
    pub flange: String,
    /// The home configuration, rad (the posture the null-space pull goes back to).
    pub home: Vec<f64>,
    /// Fingers' opening, metres (a grasp needs the object to fit).
    pub gripper_opening: f64,
    /// Links allowed to touch the held object.
    pub touch_links: Vec<String>,
}

/// A loaded robot.
#[derive(Clone, Debug)]
pub struct Robot {
    pub name: String,
    pub config: RobotConfig,
    pub base_link: String,
    pub joints: Vec<Joint>,
    pub links: Vec<Link>,
    pub flange: Frame,
    pub tcp: Frame,
    pub urdf: PathBuf,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let (r, pi, y) = (p.rpy[0], p.rpy[1], p.rpy[2]);
    // URDF: fixed axes X, Y, Z: R = Rz(yaw) Ry(pitch) Rx(roll) — nalgebra's from_euler_angles.
    Isometry3::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        UnitQuaternion::from_euler_angles(r, pi, y),
    )
}

/// A collision element's shape; `mesh` reads a `<mesh>`'s file (as the URDF names it) to text.
fn shape(
    g: &urdf_rs::Geometry,
    mesh: &dyn Fn(&str) -> Result<String, String>,
) -> Result<Shape, String> {
    Ok(match g {
        urdf_rs::Geometry::Box { size } => {
            Shape::Cuboid(Vector3::new(size[0], size[1], size[2]) / 2.0)
        }
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius: *radius,
            half_length: length / 2.0,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius: *radius,
            half_length: length / 2.0,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere(*radius),
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let scale = scale.map_or(Vector3::repeat(1.0), |s| Vector3::new(s[0], s[1], s[2]));
            let text = mesh(filename)?;
            Shape::ConvexHull(
                hull_points(&text, &scale).map_err(|e| format!("mesh `{filename}`: {e}"))?,
            )
        }
    })
}

/// The vertices an OBJ text's faces use, scaled: at least four, finite, within 10 m, spanning a
/// volume.
fn hull_points(text: &str, scale: &Vector3<f64>) -> Result<std::sync::Arc<[Point3<f64>]>, String> {
    let options = tobj::LoadOptions {
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(
        &mut std::io::BufReader::new(text.as_bytes()),
        &options,
        |_| Err(tobj::LoadError::OpenFileFailed),
    )
    .map_err(|e| format!("not a readable OBJ: {e}"))?;
    let points: Vec<Point3<f64>> = models
        .iter()
        .flat_map(|m| m.mesh.positions.chunks_exact(3))
        .map(|v| {
            Point3::new(
                v[0] as f64 * scale.x,
                v[1] as f64 * scale.y,
                v[2] as f64 * scale.z,
            )
        })
        .collect();
    if points.len() < 4 {
        return Err(format!("{} vertices (a convex hull needs 4)", points.len()));
    }
    if !points
        .iter()
        .all(|p| p.coords.iter().all(|c| c.is_finite() && c.abs() <= 10.0))
    {
        return Err("a vertex is not finite or lies beyond 10 m".into());
    }
    let centre = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let spread = points.iter().fold(nalgebra::Matrix3::zeros(), |m, p| {
        let d = p.coords - centre;
        m + d * d.transpose()
    });
    if spread.symmetric_eigenvalues().min() < 1e-12 {
        return Err("its vertices span no volume (they lie in a plane)".into());
    }
    Ok(points.into())
}

/// The robots shipped in `robots/`.
pub const ROBOTS: [&str; 4] = ["xarm7", "panda", "gen3", "ur5e"];

/// The shipped robots' `robot.urdf` and `robot.yaml`, built into the binary: a `psi` copied
/// to another machine (a simulation worker, the robot PC) has its arms without the source
/// tree.
const SHIPPED: [(&str, &str, &str); 4] = [
    (
        "xarm7",
        include_str!("../../../robots/xarm7/robot.urdf"),
        include_str!("../../../robots/xarm7/robot.yaml"),
    ),
    (
        "panda",
        include_str!("../../../robots/panda/robot.urdf"),
        include_str!("../../../robots/panda/robot.yaml"),
    ),
    (
        "gen3",
        include_str!("../../../robots/gen3/robot.urdf"),
        include_str!("../../../robots/gen3/robot.yaml"),
    ),
    (
        "ur5e",
        include_str!("../../../robots/ur5e/robot.urdf"),
        include_str!("../../../robots/ur5e/robot.yaml"),
    ),
];

/// A folder holding `<name>/robot.urdf` and `robot.yaml` that replaces the built-in robots
/// (`PSI_ROBOTS`), if set.
pub fn robots_dir() -> Option<PathBuf> {
    std::env::var_os("PSI_ROBOTS").map(PathBuf::from)
}

impl Robot {
    /// Load a shipped robot by name (`xarm7`, `panda`, `gen3`, `ur5e`), or any folder with
    /// `robot.urdf` and `robot.yaml`.
    pub fn load(name_or_dir: &str) -> Result<Robot, RobotError> {
        let as_dir = Path::new(name_or_dir);
        let dir = if as_dir.join("robot.urdf").exists() {
            as_dir.to_path_buf()
        } else if let Some(dir) = robots_dir().filter(|_| ROBOTS.contains(&name_or_dir)) {
            dir.join(name_or_dir)
        } else if let Some((name, urdf, yaml)) = SHIPPED.iter().find(|(n, ..)| *n == name_or_dir) {
            return Robot::from_shipped_texts(name, urdf, yaml);
        } else {
            return Err(RobotError::Unknown {
                name: name_or_dir.into(),
                known: ROBOTS.join(", "),
            });
        };
        let yaml_path = dir.join("robot.yaml");
        let text = std::fs::read_to_string(&yaml_path).map_err(|e| RobotError::Read {
            path: yaml_path.clone(),
            reason: e.to_string(),
        })?;
        let config: RobotConfig =
            serde_saphyr::from_str(&text).map_err(|e| RobotError::Invalid {
                path: yaml_path.clone(),
                reason: e.to_string(),
            })?;
        let urdf = dir.join("robot.urdf");
        let text = std::fs::read_to_string(&urdf).map_err(|e| RobotError::Read {
            path: urdf.clone(),
            reason: e.to_string(),
        })?;
        Robot::from_urdf_str(&text, &urdf, config)
    }

    /// A shipped robot from its built-in texts (named as its repository folder's files).
    fn from_shipped_texts(name: &str, urdf: &str, yaml: &str) -> Result<Robot, RobotError> {
        let dir = Path::new("robots").join(name);
        let yaml_path = dir.join("robot.yaml");
        let config: RobotConfig =
            serde_saphyr::from_str(yaml).map_err(|e| RobotError::Invalid {
                path: yaml_path,
                reason: e.to_string(),
            })?;
        let mesh = |file: &str| {
            crate::shipped_meshes::SHIPPED_MESHES
                .iter()
                .find(|(robot, path, _)| *robot == name && *path == file)
                .map(|(.., text)| text.to_string())
                .ok_or_else(|| format!("no mesh `{file}` is built in for `{name}`"))
        };
        Robot::from_urdf_with(urdf, &dir.join("robot.urdf"), config, &mesh)
    }

    /// Build from URDF text (`path` names it in errors; `<mesh>` files resolve against its
    /// folder).
    pub fn from_urdf_str(
        text: &str,
        path: &Path,
        config: RobotConfig,
    ) -> Result<Robot, RobotError> {
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mesh = move |file: &str| {
            use std::io::Read;
            let p = dir.join(file.strip_prefix("file://").unwrap_or(file));
            let cannot = |e: std::io::Error| format!("cannot read `{}`: {e}", p.display());
            let f = std::fs::File::open(&p).map_err(cannot)?;
            if !f.metadata().map_err(cannot)?.is_file() {
                return Err(format!("`{}` is not a file", p.display()));
            }
            // At most 64 MiB: a mesh larger than that is not a link's collision shape.
            let mut text = String::new();
            f.take((64 << 20) + 1)
                .read_to_string(&mut text)
                .map_err(cannot)?;
            if text.len() > 64 << 20 {
                return Err(format!("`{}` is larger than 64 MiB", p.display()));
            }
            Ok(text)
        };
        Robot::from_urdf_with(text, path, config, &mesh)
    }

    fn from_urdf_with(
        text: &str,
        path: &Path,
        config: RobotConfig,
        mesh: &dyn Fn(&str) -> Result<String, String>,
    ) -> Result<Robot, RobotError> {
        let bad = |reason: String| RobotError::Invalid {
            path: path.to_path_buf(),
            reason,
        };
        let urdf = urdf_rs::read_from_string(text)
            .map_err(|e| bad(format!("not a readable URDF: {e}")))?;
        let links: BTreeMap<&str, &urdf_rs::Link> =
            urdf.links.iter().map(|l| (l.name.as_str(), l)).collect();
        if links.len() != urdf.links.len() {
            return Err(bad("two links have the same name".into()));
        }
        // Every number the model is built from is finite: a `nan` origin or axis parses, and
        // would turn every pose after it into NaN.
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for j in &urdf.joints {
            if !(finite(&j.origin.xyz[..]) && finite(&j.origin.rpy[..]) && finite(&j.axis.xyz[..]))
            {
                return Err(bad(format!(
                    "joint `{}` has a non-finite origin or axis",
                    j.name
                )));
            }
        }
        for l in &urdf.links {
            for c in &l.collision {
                let sizes: Vec<f64> = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => size.to_vec(),
                    urdf_rs::Geometry::Cylinder { radius, length }
                    | urdf_rs::Geometry::Capsule { radius, length } => vec![*radius, *length],
                    urdf_rs::Geometry::Sphere { radius } => vec![*radius],
                    urdf_rs::Geometry::Mesh { .. } => vec![],
                };
                if !(finite(&c.origin.xyz[..]) && finite(&c.origin.rpy[..]))
                    || sizes.iter().any(|v| !(v.is_finite() && *v >= 0.0))
                {
                    return Err(bad(format!(
                        "link `{}` has a collision shape with a non-finite or negative size or origin",
                        l.name
                    )));
                }
            }
        }
        let mut parent_of: BTreeMap<&str, &urdf_rs::Joint> = BTreeMap::new();
        for j in &urdf.joints {
            for end in [&j.parent.link, &j.child.link] {
                if !links.contains_key(end.as_str()) {
                    return Err(bad(format!(
                        "joint `{}` refers to link `{end}`, which is not defined",
                        j.name
                    )));
                }
            }
            if parent_of.insert(j.child.link.as_str(), j).is_some() {
                return Err(bad(format!(
                    "link `{}` is the child of two joints",
                    j.child.link
                )));
            }
        }
        let roots: Vec<&str> = links
            .keys()
            .copied()
            .filter(|l| !parent_of.contains_key(l))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(bad(format!(
                "a robot has one root link, this one has {}: {}",
                roots.len(),
                roots.join(", ")
            )));
        };
        for frame in [&config.tcp, &config.flange] {
            if !links.contains_key(frame.as_str()) {
                return Err(bad(format!(
                    "robot.yaml names link `{frame}`, which the URDF does not define"
                )));
            }
        }
        // The chain: from the TCP up to the root.
        let mut chain: Vec<&urdf_rs::Joint> = Vec::new();
        let mut at = config.tcp.as_str();
        while let Some(j) = parent_of.get(at) {
            if chain.len() > urdf.joints.len() {
                return Err(bad("the joints form a cycle".into()));
            }
            chain.push(j);
            at = j.parent.link.as_str();
        }
        if at != *root {
            return Err(bad(format!(
                "no chain of joints from the root `{root}` to the TCP `{}`",
                config.tcp
            )));
        }
        chain.reverse();
        let on_chain: Vec<&str> = chain.iter().map(|j| j.name.as_str()).collect();
        // Walk every link from the root: its attachment (last movable joint) and offset.
        let mut joints: Vec<Joint> = Vec::new();
        let mut attach: BTreeMap<&str, (Option<usize>, Isometry3<f64>)> = BTreeMap::new();
        attach.insert(root, (None, Isometry3::identity()));
        // Chain joints first, in order, so joint indices follow the chain.
        for j in &chain {
            let (parent_joint, offset) = attach[j.parent.link.as_str()];
            let origin = offset * pose(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => {
                    attach.insert(j.child.link.as_str(), (parent_joint, origin));
                }
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                    let axis = Unit::try_new(axis, 1e-9)
                        .ok_or_else(|| bad(format!("joint `{}` has a zero axis", j.name)))?;
                    let continuous = matches!(j.joint_type, urdf_rs::JointType::Continuous);
                    let (lower, upper) = if continuous {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (j.limit.lower, j.limit.upper)
                    };
                    if !continuous && !(lower < upper) {
                        return Err(bad(format!(
                            "joint `{}`: limit lower {lower} is not below upper {upper}",
                            j.name
                        )));
                    }
                    if !(j.limit.velocity > 0.0) {
                        return Err(bad(format!(
                            "joint `{}`: velocity limit must be positive, not {}",
                            j.name, j.limit.velocity
                        )));
                    }
                    joints.push(Joint {
                        name: j.name.clone(),
                        origin,
                        axis,
                        lower,
                        upper,
                        velocity: j.limit.velocity,
                    });
                    attach.insert(
                        j.child.link.as_str(),
                        (Some(joints.len() - 1), Isometry3::identity()),
                    );
                }
                ref other => {
                    return Err(bad(format!(
                        "joint `{}` is {other:?}: only revolute, continuous and fixed joints are supported",
                        j.name
                    )));
                }
            }
        }
        // Then everything hanging off the chain, which must be fixed.
        let mut pending: Vec<&urdf_rs::Joint> = urdf
            .joints
            .iter()
            .filter(|j| !on_chain.contains(&j.name.as_str()))
            .collect();
        while !pending.is_empty() {
            let before = pending.len();
            pending.retain(|j| {
                let Some(&(pj, offset)) = attach.get(j.parent.link.as_str()) else {
                    return true;
                };
                if matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                    attach.insert(j.child.link.as_str(), (pj, offset * pose(&j.origin)));
                }
                false
            });
            if pending.len() == before {
                break;
            }
        }
        if let Some(j) = urdf.joints.iter().find(|j| {
            !on_chain.contains(&j.name.as_str())
                && !matches!(j.joint_type, urdf_rs::JointType::Fixed)
        }) {
            return Err(bad(format!(
                "joint `{}` moves but is not on the chain to the TCP `{}` (grippers are rigid here: make it fixed)",
                j.name, config.tcp
            )));
        }
        let mut out_links = Vec::new();
        for l in &urdf.links {
            let Some(&(joint, offset)) = attach.get(l.name.as_str()) else {
                continue;
            };
            let shapes = l
                .collision
                .iter()
                .map(|c| shape(&c.geometry, mesh).map(|s| (pose(&c.origin), s)))
                .collect::<Result<Vec<_>, String>>()
                .map_err(|e| bad(format!("link `{}`: {e}", l.name)))?;
            out_links.push(Link {
                name: l.name.clone(),
                joint,
                offset,
                shapes,
            });
        }
        if config.home.len() != joints.len() {
            return Err(RobotError::Invalid {
                path: path.with_file_name("robot.yaml"),
                reason: format!(
                    "`home` has {} values, the robot has {} joints",
                    config.home.len(),
                    joints.len()
                ),
            });
        }
        for (j, q) in joints.iter().zip(&config.home) {
            if !(j.lower..=j.upper).contains(q) {
                return Err(RobotError::Invalid {
                    path: path.with_file_name("robot.yaml"),
                    reason: format!(
                        "`home` puts `{}` at {q}, outside [{}, {}]",
                        j.name, j.lower, j.upper
                    ),
                });
            }
        }
        for l in &config.touch_links {
            if !attach.contains_key(l.as_str()) {
                return Err(RobotError::Invalid {
                    path: path.with_file_name("robot.yaml"),
                    reason: format!("`touch_links` names `{l}`, which is not a link of the robot"),
                });
            }
        }
        // A link that hangs off nothing connected to the root (a cycle of fixed joints) has
        // no pose.
        let frame = |name: &str| {
            attach
                .get(name)
                .map(|&(joint, offset)| Frame { joint, offset })
                .ok_or_else(|| {
                    bad(format!(
                        "link `{name}` is not connected to the root `{root}` by joints"
                    ))
                })
        };
        let (flange, tcp) = (frame(&config.flange)?, frame(&config.tcp)?);
        let opening = config.gripper_opening;
        if !(config.home.iter().all(|q| q.is_finite()) && opening.is_finite() && opening > 0.0) {
            return Err(RobotError::Invalid {
                path: path.with_file_name("robot.yaml"),
                reason: "`home` and `gripper_opening` must be finite (and the opening positive)"
                    .into(),
            });
        }
        Ok(Robot {
            name: urdf.name.clone(),
            base_link: root.to_string(),
            flange,
            tcp,
            config,
            joints,
            links: out_links,
            urdf: path.to_path_buf(),
        })
    }

    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn home(&self) -> &[f64] {
        &self.config.home
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_robots_are_built_into_the_binary() {
        // Not read from the source tree: a binary copied to another machine has them.
        for name in ROBOTS {
            let r = Robot::load(name).unwrap();
            assert_eq!(
                r.urdf,
                Path::new("robots").join(name).join("robot.urdf"),
                "{name}"
            );
            assert!(r.dof() >= 6, "{name}");
        }
    }

    fn config() -> RobotConfig {
        RobotConfig {
            title: "t".into(),
            tcp: "tcp".into(),
            flange: "b".into(),
            home: vec![0.0],
            gripper_opening: 0.08,
            touch_links: vec![],
        }
    }

    fn load(urdf: &str) -> Result<Robot, RobotError> {
        Robot::from_urdf_str(urdf, Path::new("/robots/x/robot.urdf"), config())
    }

    const GOOD: &str = r#"<robot name="x"><link name="a"/><link name="b"/><link name="tcp"/>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
        <joint name="t" type="fixed"><parent link="b"/><child link="tcp"/><origin xyz="0 0 0.1"/></joint></robot>"#;

    #[test]
    fn a_minimal_arm_loads() {
        let r = load(GOOD).unwrap();
        assert_eq!(r.dof(), 1);
        assert!((r.tcp_pose(&[0.3]).translation.z - 0.1).abs() < 1e-12);
    }

    #[test]
    fn malformed_descriptions_are_errors_naming_the_file_and_element() {
        let cases = [
            (
                GOOD.replace(r#"<child link="b"/>"#, r#"<child link="c"/>"#),
                "link `c`, which is not defined",
            ),
            (
                GOOD.replace(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#),
                "joint `j` has a zero axis",
            ),
            (
                GOOD.replace(r#"lower="-1" upper="1""#, r#"lower="1" upper="-1""#),
                "joint `j`: limit lower 1 is not below upper -1",
            ),
            (
                GOOD.replace(r#"type="revolute""#, r#"type="prismatic""#),
                "joint `j` is Prismatic",
            ),
            (
                GOOD.replace(
                    r#"<parent link="b"/><child link="tcp"/>"#,
                    r#"<parent link="tcp"/><child link="tcp"/>"#,
                ),
                "the joints form a cycle",
            ),
            (GOOD.replace("<robot", "<robbot"), "not a readable URDF"),
            (
                GOOD.replace(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 nan 1"/>"#),
                "joint `j` has a non-finite origin or axis",
            ),
            (
                GOOD.replace(r#"<origin xyz="0 0 0.1"/>"#, r#"<origin xyz="0 0 inf"/>"#),
                "joint `t` has a non-finite origin or axis",
            ),
            // The flange (`b` in `config()`) hanging off a cycle of fixed joints, not the root.
            (
                GOOD.replace(r#"<link name="b"/>"#, r#"<link name="b"/><link name="c"/>"#)
                    .replace(r#"<parent link="a"/><child link="b"/>"#, r#"<parent link="a"/><child link="c"/>"#)
                    .replace("</robot>", r#"<joint name="u" type="fixed"><parent link="b"/><child link="d"/></joint><joint name="v" type="fixed"><parent link="d"/><child link="b"/></joint><link name="d"/></robot>"#)
                    .replace(r#"<parent link="b"/><child link="tcp"/>"#, r#"<parent link="c"/><child link="tcp"/>"#),
                "link `b` is not connected to the root `a`",
            ),
            (
                GOOD.replace(r#"<link name="tcp"/>"#, ""),
                "link `tcp`, which is not defined",
            ),
        ];
        for (urdf, want) in cases {
            let e = load(&urdf).unwrap_err().to_string();
            assert!(
                e.contains("/robots/x/robot.urdf") && e.contains(want),
                "{e}\n(wanted `{want}`)"
            );
        }
        // Collision meshes: missing, a directory, not an OBJ, too few or flat vertices.
        let dir = tempfile::tempdir().unwrap();
        let urdf_path = dir.path().join("robot.urdf");
        std::fs::write(
            dir.path().join("flat.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("three.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("cube.obj"),
            // A cube's corners, two faces using all eight (tobj keeps the vertices faces use).
            (0..8)
                .map(|i| format!("v {} {} {}\n", i & 1, (i >> 1) & 1, i >> 2))
                .chain(["f 1 2 4 3\nf 5 6 8 7\n".to_string()])
                .collect::<String>(),
        )
        .unwrap();
        std::fs::create_dir(dir.path().join("dir.obj")).unwrap();
        let with_mesh = |file: &str| {
            GOOD.replace(
                r#"<link name="b"/>"#,
                &format!(r#"<link name="b"><collision><geometry><mesh filename="{file}"/></geometry></collision></link>"#),
            )
        };
        for (file, want) in [
            ("missing.obj", "cannot read"),
            ("dir.obj", "not a file"),
            ("three.obj", "3 vertices"),
            ("flat.obj", "span no volume"),
        ] {
            let e = Robot::from_urdf_str(&with_mesh(file), &urdf_path, config())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("link `b`") && e.contains(file) && e.contains(want),
                "{e}\n(wanted `{want}`)"
            );
        }
        let cube = Robot::from_urdf_str(&with_mesh("cube.obj"), &urdf_path, config()).unwrap();
        let b = cube.links.iter().find(|l| l.name == "b").unwrap();
        assert!(matches!(&b.shapes[0].1, Shape::ConvexHull(p) if p.len() == 8));
        // The TCP on a branch the chain does not reach.
        let split = GOOD.replace(r#"<joint name="t" type="fixed"><parent link="b"/><child link="tcp"/><origin xyz="0 0 0.1"/></joint>"#, "");
        let e = load(&split).unwrap_err().to_string();
        assert!(e.contains("one root link") || e.contains("no chain"), "{e}");
        let mut c = config();
        c.home = vec![0.0, 1.0];
        let e = Robot::from_urdf_str(GOOD, Path::new("/robots/x/robot.urdf"), c)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robot.yaml") && e.contains("`home` has 2 values"),
            "{e}"
        );
    }

    /// robots/<name>/shapes.json: what derive_shapes.py read off the vendor's gripper.
    fn vendor_gripper(name: &str) -> serde_json::Value {
        let path = format!(
            "{}/../../robots/{name}/shapes.json",
            env!("CARGO_MANIFEST_DIR")
        );
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn the_fingers_close_along_the_vendors_axis_at_the_vendors_tcp() {
        for name in ROBOTS {
            let r = Robot::load(name).unwrap();
            let v = vendor_gripper(name);
            let axis = |k: usize| v["tcp"]["closing_axis"][k].as_f64().unwrap();
            let closing = Vector3::new(axis(0), axis(1), axis(2)).normalize();
            let q = r.home().to_vec();
            let tcp_in_flange = r.flange_pose(&q).inverse() * r.tcp_pose(&q);
            // The TCP's y is the closing axis (either sign: the fingers are symmetric), its z
            // the flange's.
            let y = tcp_in_flange.rotation * Vector3::y();
            let z = tcp_in_flange.rotation * Vector3::z();
            assert!(
                y.dot(&closing).abs() > 1.0 - 1e-6,
                "{name}: y {y} vs {closing}"
            );
            assert!(z.z > 1.0 - 1e-9, "{name}: approach {z}");
            let depth = v["tcp"]["xyz"][2].as_f64().unwrap();
            assert!(
                (tcp_in_flange.translation.z - depth).abs() < 1e-6,
                "{name}: TCP {} m past the flange, the pads' centre {depth}",
                tcp_in_flange.translation.z
            );
            // And the fingers' shapes sit on either side of the TCP along that axis.
            let poses = r.link_poses(&r.forward(&q));
            let centre = |link: &str| {
                let i = r.links.iter().position(|l| l.name == link).unwrap();
                let (l, pose) = (&r.links[i], poses[i]);
                // Each shape's centre: a polytope's vertex mean, a primitive's origin.
                let c: Vector3<f64> = l
                    .shapes
                    .iter()
                    .map(|(p, s)| {
                        let local = match s {
                            Shape::ConvexHull(v) => {
                                v.iter().map(|x| x.coords).sum::<Vector3<f64>>() / v.len() as f64
                            }
                            _ => Vector3::zeros(),
                        };
                        (pose * p * Point3::from(local)).coords
                    })
                    .sum::<Vector3<f64>>()
                    / l.shapes.len() as f64;
                r.tcp_pose(&q)
                    .inverse_transform_vector(&(c - r.tcp_pose(&q).translation.vector))
            };
            let (left, right) = (centre("left_finger"), centre("right_finger"));
            let across = (right - left).normalize();
            assert!(
                across.y.abs() > 0.95,
                "{name}: the fingers face each other along the TCP's {across}"
            );
        }
    }

    #[test]
    fn the_shipped_robots_have_their_tcp_beyond_the_flange_and_fingers_on_the_chain() {
        for name in ROBOTS {
            let r = Robot::load(name).unwrap();
            let q = r.home().to_vec();
            let (f, t) = (r.flange_pose(&q), r.tcp_pose(&q));
            let depth = (f.inverse() * t).translation.vector;
            assert!(
                depth.z > 0.09 && depth.z < 0.25 && depth.xy().norm() < 1e-9,
                "{name}: TCP at {depth} in the flange"
            );
            for l in ["gripper", "left_finger", "right_finger"] {
                assert!(
                    r.links.iter().any(|k| k.name == l && !k.shapes.is_empty()),
                    "{name}: {l}"
                );
            }
        }
    }
}
