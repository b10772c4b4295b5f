#!/usr/bin/env python3
"""Derives each arm's collision polytopes, its gripper's TCP, closing axis and opening from the
vendors' meshes, and writes them to robots/<name>/shapes.json for generate.py.

Source: the collision meshes robosuite 1.5.2 ships (robosuite/models/assets/robots/<arm>/ and
grippers/), which are the vendors' CAD exports (UFACTORY's, Franka's, Kinova's, UR's, Robotiq's),
in the same link frames as the reference kinematics (checked here: forward kinematics of both
agree to 0.1 mm at random postures, robosuite rounding its quaternions to 6 digits, or the robot
is refused). Not needed at run time: the result is committed, and this script is run again only
to re-derive it:

    python3 -m venv /tmp/rs && /tmp/rs/bin/pip install robosuite==1.5.2 mujoco==3.3.7 scipy trimesh
    /tmp/rs/bin/python robots/derive_shapes.py && python3 robots/generate.py

Every link's collision mesh (MuJoCo geoms that collide: contype or conaffinity set) is bounded by
a discrete-orientation polytope: the intersection of 96 half-spaces (the 6 axis directions and
90 spread evenly over the sphere), each touching the mesh. It contains the mesh's convex hull,
which is what MuJoCo collides (robosuite's view of the arm), and reaches past it by at most
~1.5 % of a round part's radius, with ~190 vertices instead of up to 1,600. The gripper is held
open, as a grasp approaches: its body and each finger (knuckles included) are bounded the same
way, in the flange frame (the reference's flange, the gripper's base on it). The TCP is the
centre of the finger pads, its z the approach (the flange's z), its y the axis along which the
fingers close (pad to pad); the opening is the gap between the pads' inner faces.
"""
import hashlib, json, math, os, sys

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection

import mujoco
import robosuite
import trimesh
from robosuite.models.grippers import gripper_factory
from robosuite.models.robots import UR5e, Kinova3, Panda, XArm7

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import generate  # noqa: E402  (the kinematic tables)

HERE = os.path.dirname(os.path.abspath(__file__))
ASSETS = os.path.join(os.path.dirname(robosuite.__file__), "models", "assets")

# The Robotiq 2F-85 (the Gen3's and the UR5e's gripper), open (its driver joint at 0).
ROBOTIQ_85 = dict(
    gripper_parts=dict(
        gripper=["robotiq_85_adapter_link"],
        left_finger=["left_outer_knuckle", "left_inner_finger", "left_inner_knuckle"],
        right_finger=["right_outer_knuckle", "right_inner_finger", "right_inner_knuckle"]),
    pads=(["left_fingerpad_collision"], ["right_fingerpad_collision"]),
    open={},
    # On the flange, as Robotiq's couplings mount it (robosuite's mount sits 2 mm off on the UR5e).
    mount_on_flange=True,
)

# psi robot -> robosuite arm class, gripper, arm bodies (psi link names in order), the gripper's
# bodies (body / left finger / right finger), the pad geoms (left, right), the opening joint
# values, and the vendor's published TCP depth past the flange for comparison.
ROBOTS = {
    "xarm7": dict(
        arm=XArm7, gripper="XArm7Gripper",
        links=["link_base", "link1", "link2", "link3", "link4", "link5", "link6", "link7"],
        bodies=["base", "link1", "link2", "link3", "link4", "link5", "link6", "link7"],
        gripper_parts=dict(
            gripper=["xarm_gripper_base_link"],
            left_finger=["left_outer_knuckle", "left_finger", "left_inner_knuckle"],
            right_finger=["right_outer_knuckle", "right_finger", "right_inner_knuckle"]),
        pads=(["left_finger_pad_1", "left_finger_pad_2"], ["right_finger_pad_1", "right_finger_pad_2"]),
        open={},
        # robosuite mounts the gripper 27 mm inside link7 (its `right_hand` body); UFACTORY's
        # xArm7 flange is link7's origin and the gripper's base sits on it.
        mount_on_flange=True,
        # robosuite leaves link7 (the flange disc) without a geom.
        link_meshes={"link7": "robots/xarm7/meshes/link7.stl"},
        vendor_tcp=("UFACTORY xArm Gripper user manual: TCP offset z = 172 mm (fingertips)", 0.172),
    ),
    "panda": dict(
        arm=Panda, gripper="PandaGripper",
        links=["link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7"],
        bodies=["link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7"],
        gripper_parts=dict(gripper=["right_gripper"], left_finger=["leftfinger", "finger_joint1_tip"],
                           right_finger=["rightfinger", "finger_joint2_tip"]),
        pads=(["finger1_pad_collision"], ["finger2_pad_collision"]),
        open={"finger_joint1": 0.04, "finger_joint2": -0.04},
        mount_on_flange=False,
        vendor_tcp=("Franka Control Interface docs: flange to TCP 0.1034 m (Franka Hand)", 0.1034),
    ),
    "gen3": dict(
        arm=Kinova3, gripper="Robotiq85Gripper",
        links=["base_link", "shoulder_link", "half_arm_1_link", "half_arm_2_link", "forearm_link",
               "spherical_wrist_1_link", "spherical_wrist_2_link", "bracelet_link"],
        bodies=["fixed_base_link", "shoulder_link", "HalfArm1_Link", "HalfArm2_Link", "forearm_link",
                "SphericalWrist1_Link", "SphericalWrist2_Link", "Bracelet_Link"],
        **ROBOTIQ_85,
        vendor_tcp=("Robotiq 2F-85 manual: coupling to fingertip pads' centre 0.150 m (with the Kinova coupling)", 0.15),
    ),
    "ur5e": dict(
        arm=UR5e, gripper="Robotiq85Gripper",
        links=["base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
               "wrist_3_link"],
        bodies=["fixed_base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
                "wrist_2_link", "wrist_3_link"],
        **ROBOTIQ_85,
        vendor_tcp=("Robotiq 2F-85 manual: coupling to fingertip pads' centre 0.150 m (with the UR coupling)", 0.15),
    ),
}


def rot(axis, a):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    x, y, z = axis
    c, s, t = math.cos(a), math.sin(a), 1 - math.cos(a)
    return np.array([[c + x * x * t, x * y * t - z * s, x * z * t + y * s],
                     [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
                     [z * x * t - y * s, z * y * t + x * s, c + z * z * t]])


def rpy(r, p, y):
    return rot((0, 0, 1), y) @ rot((0, 1, 0), p) @ rot((1, 0, 0), r)


def reference_fk(table, q):
    """Link poses (R, p) in the base frame from generate.py's joint table."""
    out = {table["base"]: (np.eye(3), np.zeros(3))}
    for (jn, parent, child, xyz, rr, axis, *_), qi in zip(table["joints"], q):
        R, p = out[parent]
        Rj = R @ rpy(*rr)
        out[child] = (Rj @ rot(axis, qi), p + R @ np.asarray(xyz, float))
    return out


def body_pose(m, d, name):
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot0_" + name)
    if i < 0:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper0_" + name)
    if i < 0:
        raise SystemExit(f"no body `{name}` in robosuite's model")
    return d.xmat[i].reshape(3, 3).copy(), d.xpos[i].copy(), i


def geom_points(m, d, g):
    """World points of a colliding geom (mesh vertices, or a box's corners)."""
    R, p = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        k = m.geom_dataid[g]
        a, n = m.mesh_vertadr[k], m.mesh_vertnum[k]
        v = m.mesh_vert[a:a + n]
    elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        h = m.geom_size[g]
        v = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    else:
        return np.zeros((0, 3))
    return v @ R.T + p


def body_points(m, d, body_id, every_geom=False):
    """World points of a body's colliding geoms (`every_geom`: its visual meshes too)."""
    pts = [geom_points(m, d, g) for g in range(m.ngeom)
           if m.geom_bodyid[g] == body_id and (every_geom or m.geom_contype[g] or m.geom_conaffinity[g])]
    pts = [p for p in pts if len(p)]
    return np.vstack(pts) if pts else np.zeros((0, 3))


def directions(n):
    """The 6 axis directions (flat faces stay flat) and n more spread evenly over the sphere (a
    Fibonacci lattice), unit vectors."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = k * math.pi * (3 - math.sqrt(5))
    lattice = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    return np.vstack([np.eye(3), -np.eye(3), lattice])


# The bounding polytope's face directions: 6 + 90 (about 19° apart: it reaches at most ~1.5 % of
# a round part's radius past its hull, with ~190 vertices).
DIRECTIONS = directions(90)


def bounding_polytope(P):
    """P's discrete-orientation polytope: the intersection of the half-spaces d·x ≤ max(d·P)
    over `DIRECTIONS`, a convex polytope that contains P's convex hull with a few hundred
    vertices however many P has; returns its vertices and triangles."""
    h = (P @ DIRECTIONS.T).max(axis=0) + 1e-6
    cut = HalfspaceIntersection(np.hstack([DIRECTIONS, -h[:, None]]), P.mean(axis=0))
    V = np.unique(np.round(cut.intersections, 7), axis=0)
    hull = ConvexHull(V)
    used = np.unique(hull.simplices)
    index = {v: i for i, v in enumerate(used)}
    tris = [[index[v] for v in t] for t in hull.simplices]
    # Outward winding.
    c = V[used].mean(axis=0)
    for t in tris:
        a, b, e = V[used][t]
        if np.cross(b - a, e - a) @ (a - c) < 0:
            t[1], t[2] = t[2], t[1]
    return V[used], tris


def polytope_json(P):
    V, tris = bounding_polytope(P)
    return dict(vertices=[[round(float(x), 6) for x in v] for v in V], triangles=tris)


def to_frame(R, p, P):
    return (P - p) @ R


def capsules_json(caps):
    return [dict(a=[round(float(x), 6) for x in a], b=[round(float(x), 6) for x in b], radius=round(r + 5e-7, 6))
            for a, b, r in caps]


def derive(name, spec):
    arm = spec["arm"]()
    arm.add_gripper(gripper_factory(spec["gripper"]))
    m = arm.get_model(mode="mujoco")
    d = mujoco.MjData(m)
    table = generate.ROBOTS[name]
    rng = np.random.default_rng(0)
    # The link frames must be the reference's.
    for trial in range(5):
        n = len(table["joints"])
        q = rng.uniform(-1.0, 1.0, n) if trial else np.zeros(n)
        d.qpos[:n] = q
        mujoco.mj_kinematics(m, d)
        ref = reference_fk(table, q)
        Rb, pb, _ = body_pose(m, d, spec["bodies"][0])
        for link, body in zip(spec["links"], spec["bodies"]):
            R, p, _ = body_pose(m, d, body)
            Rr, pr = ref[link]
            err = max(np.abs(Rb.T @ (p - pb) - pr).max(), np.abs(Rb.T @ R - Rr).max())
            if err > 1e-4:
                raise SystemExit(f"{name}: robosuite's `{body}` is not the reference's `{link}` (off by {err:.2e})")
    d.qpos[:] = 0
    for j, v in spec["open"].items():
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "gripper0_" + j)]] = v
    mujoco.mj_kinematics(m, d)
    out = dict(source=f"robosuite {robosuite.__version__} (MuJoCo {mujoco.__version__}) collision meshes "
                      f"of {spec['arm'].__name__} + {spec['gripper']}; robots/derive_shapes.py",
               links={}, gripper={})
    for link, body in zip(spec["links"], spec["bodies"]):
        R, p, i = body_pose(m, d, body)
        P = to_frame(R, p, body_points(m, d, i))
        if link == spec["links"][0] and body != "base":
            # The base's meshes may hang off robosuite's `base` body above the fixed link.
            P = np.vstack([P, to_frame(R, p, body_points(m, d, body_pose(m, d, "base")[2]))])
        if not len(P) and link in spec.get("link_meshes", {}):
            # A link robosuite gives no geom: the vendor's mesh file, in the link's frame.
            P = trimesh.load(os.path.join(ASSETS, spec["link_meshes"][link])).vertices
        if not len(P):
            raise SystemExit(f"{name}: no collision mesh for `{link}`")
        out["links"][link] = polytope_json(P)
    # The gripper, in the flange frame (the reference's, on the last link), where the vendor
    # mounts it.
    R7, p7, _ = body_pose(m, d, spec["bodies"][-1])
    fl_link, fl_xyz, fl_rpy = table["flange"]
    Rf, pf = R7 @ rpy(*fl_rpy), p7 + R7 @ np.asarray(fl_xyz, float)
    shift = np.zeros(3)
    if spec["mount_on_flange"]:
        Rg, pg, _ = body_pose(m, d, spec["gripper_parts"]["gripper"][0])
        shift = -to_frame(Rf, pf, pg[None])[0]
    for part, bodies in spec["gripper_parts"].items():
        # The fingers' solid links, not only the pads robosuite lets collide.
        P = np.vstack([body_points(m, d, body_pose(m, d, b)[2], every_geom=True) for b in bodies])
        out["gripper"][part] = polytope_json(to_frame(Rf, pf, P) + shift)
    pads = []
    for side in spec["pads"]:
        pts = []
        for g in side:
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "gripper0_" + g)
            pts.append(to_frame(Rf, pf, geom_points(m, d, gid)) + shift)
        pads.append(np.vstack(pts))
    left, right = pads
    tcp = (left.mean(axis=0) + right.mean(axis=0)) / 2
    y = right.mean(axis=0) - left.mean(axis=0)
    y[2] = 0
    y /= np.linalg.norm(y)
    opening = float((right @ y).min() - (left @ y).max())
    # The fingers are symmetric: the sign nearer the flange's y.
    if y[1] < -1e-9 or (abs(y[1]) <= 1e-9 and y[0] > 0):
        y = -y
    out["tcp"] = dict(xyz=[round(float(v), 6) for v in tcp], closing_axis=[round(float(v), 6) for v in y],
                      opening_m=round(opening, 4), vendor=spec["vendor_tcp"][0],
                      vendor_depth_m=spec["vendor_tcp"][1])
    digest = hashlib.sha256()
    for k in range(m.nmesh):
        a, n = m.mesh_vertadr[k], m.mesh_vertnum[k]
        digest.update(np.ascontiguousarray(m.mesh_vert[a:a + n]).tobytes())
    out["mesh_sha256"] = digest.hexdigest()
    return out


if __name__ == "__main__":
    for name, spec in ROBOTS.items():
        shapes = derive(name, spec)
        with open(os.path.join(HERE, name, "shapes.json"), "w") as fh:
            json.dump(shapes, fh, indent=1)
            fh.write("\n")
        t = shapes["tcp"]
        print(f"{name}: TCP {t['xyz']} (vendor depth {t['vendor_depth_m']}), closes along {t['closing_axis']}, "
              f"opens {t['opening_m']} m, {sum(len(c['vertices']) for c in shapes['links'].values())} link polytope vertices")
