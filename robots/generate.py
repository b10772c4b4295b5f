#!/usr/bin/env python3
"""Writes robots/<name>/robot.urdf from the kinematic facts in ../shared/reference/robot-kinematics.md.

Joint origins, axes and limits are the reference tables' (MuJoCo Menagerie origins, so forward
kinematics reproduces fk_vectors.json). Collision shapes: where robots/<name>/shapes.json exists
(derive_shapes.py, polytopes bounding the vendor meshes, with the gripper's TCP and closing axis),
those, written as robots/<name>/collision/<link>.obj and listed for psi-robot in
operators/robot/src/shipped_meshes.rs; otherwise primitives sized from the vendors' datasheets: a cylinder per link from its
origin to the next joint (or a sphere where the two coincide), and the gripper as boxes (body and
two fingers closing along the TCP's y) up to the TCP. Run it again after
changing a number here; the URDFs are committed, this script is not needed at run time.
"""
import json, math, os

PI = math.pi
H = PI / 2

def rpy_from_z(d):
    """rpy (URDF: R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation taking +z to unit vector d."""
    x, y, z = d
    # Rotation about the axis z × d by the angle between them.
    ax, ay, az = -y, x, 0.0
    s = math.sqrt(ax * ax + ay * ay)
    c = z
    if s < 1e-12:
        return (0.0, 0.0, 0.0) if c > 0 else (PI, 0.0, 0.0)
    ax, ay = ax / s, ay / s
    ang = math.atan2(s, c)
    ca, sa, t = math.cos(ang), math.sin(ang), 1 - math.cos(ang)
    R = [[ca + ax * ax * t, ax * ay * t, ay * sa],
         [ay * ax * t, ca + ay * ay * t, -ax * sa],
         [-ay * sa, ax * sa, ca]]
    pitch = math.asin(max(-1.0, min(1.0, -R[2][0])))
    roll = math.atan2(R[2][1], R[2][2])
    yaw = math.atan2(R[1][0], R[0][0])
    return (roll, pitch, yaw)

def f(v):
    return " ".join(f"{x:.15g}" for x in v)

def segment(p, r):
    """Collision element for a segment from the link origin to p, radius r."""
    L = math.sqrt(sum(c * c for c in p))
    if L < 1e-6:
        return f'    <collision><geometry><sphere radius="{r}"/></geometry></collision>\n'
    d = [c / L for c in p]
    mid = [c / 2 for c in p]
    return (f'    <collision><origin xyz="{f(mid)}" rpy="{f(rpy_from_z(d))}"/>'
            f'<geometry><cylinder radius="{r}" length="{L:.9g}"/></geometry></collision>\n')

ROBOTS = {
    "xarm7": dict(
        title="UFACTORY xArm7 with the xArm gripper",
        base="link_base", base_radius=0.065,
        joints=[  # name, parent, child, xyz, rpy, axis, lower, upper, velocity, effort, link radius
            ("joint1", "link_base", "link1", (0, 0, 0.267), (0, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14, 50, 0.06),
            ("joint2", "link1", "link2", (0, 0, 0), (-H, 0, 0), (0, 0, 1), -2.059, 2.0944, 3.14, 50, 0.06),
            ("joint3", "link2", "link3", (0, -0.293, 0), (H, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14, 30, 0.05),
            ("joint4", "link3", "link4", (0.0525, 0, 0), (H, 0, 0), (0, 0, 1), -0.19198, 3.927, 3.14, 30, 0.05),
            ("joint5", "link4", "link5", (0.0775, -0.3425, 0), (H, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14, 30, 0.045),
            ("joint6", "link5", "link6", (0, 0, 0), (H, 0, 0), (0, 0, 1), -1.69297, 3.14159, 3.14, 20, 0.045),
            ("joint7", "link6", "link7", (0.076, 0.097, 0), (-H, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14, 20, 0.04),
        ],
        flange=("link7", (0, 0, 0), (0, 0, 0)),
        # Gripper base frame in the flange, body length, finger start, TCP depth, half width.
        gripper=dict(rpy=(0, 0, PI), body=(0.09, 0.06, 0.11), finger_from=0.11, tcp=0.172, opening=0.085),
    ),
    "panda": dict(
        title="Franka Emika Panda with the Franka Hand",
        base="link0", base_radius=0.07,
        joints=[
            ("joint1", "link0", "link1", (0, 0, 0.333), (0, 0, 0), (0, 0, 1), -2.8973, 2.8973, 2.175, 87, 0.06),
            ("joint2", "link1", "link2", (0, 0, 0), (-H, 0, 0), (0, 0, 1), -1.7628, 1.7628, 2.175, 87, 0.06),
            ("joint3", "link2", "link3", (0, -0.316, 0), (H, 0, 0), (0, 0, 1), -2.8973, 2.8973, 2.175, 87, 0.055),
            ("joint4", "link3", "link4", (0.0825, 0, 0), (H, 0, 0), (0, 0, 1), -3.0718, -0.0698, 2.175, 87, 0.055),
            ("joint5", "link4", "link5", (-0.0825, 0.384, 0), (-H, 0, 0), (0, 0, 1), -2.8973, 2.8973, 2.61, 12, 0.05),
            ("joint6", "link5", "link6", (0, 0, 0), (H, 0, 0), (0, 0, 1), -0.0175, 3.7525, 2.61, 12, 0.05),
            ("joint7", "link6", "link7", (0.088, 0, 0), (H, 0, 0), (0, 0, 1), -2.8973, 2.8973, 2.61, 12, 0.045),
        ],
        flange=("link7", (0, 0, 0.107), (0, 0, 0)),
        gripper=dict(rpy=(0, 0, -PI / 4), body=(0.2, 0.06, 0.065), finger_from=0.0584, tcp=0.1034, opening=0.08),
    ),
    "gen3": dict(
        title="Kinova Gen3 (7 DoF) with a Robotiq 2F-85",
        base="base_link", base_radius=0.055,
        joints=[
            ("joint_1", "base_link", "shoulder_link", (0, 0, 0.15643), (PI, 0, 0), (0, 0, 1), None, None, 1.3963, 39, 0.05),
            ("joint_2", "shoulder_link", "half_arm_1_link", (0, 0.005375, -0.12838), (H, 0, 0), (0, 0, 1), -2.24, 2.24, 1.3963, 39, 0.05),
            ("joint_3", "half_arm_1_link", "half_arm_2_link", (0, -0.21038, -0.006375), (-H, 0, 0), (0, 0, 1), None, None, 1.3963, 39, 0.045),
            ("joint_4", "half_arm_2_link", "forearm_link", (0, 0.006375, -0.21038), (H, 0, 0), (0, 0, 1), -2.57, 2.57, 1.3963, 39, 0.045),
            ("joint_5", "forearm_link", "spherical_wrist_1_link", (0, -0.20843, -0.006375), (-H, 0, 0), (0, 0, 1), None, None, 1.2218, 9, 0.04),
            ("joint_6", "spherical_wrist_1_link", "spherical_wrist_2_link", (0, 0.00017505, -0.10593), (H, 0, 0), (0, 0, 1), -2.09, 2.09, 1.2218, 9, 0.04),
            ("joint_7", "spherical_wrist_2_link", "bracelet_link", (0, -0.10593, -0.00017505), (-H, 0, 0), (0, 0, 1), None, None, 1.2218, 9, 0.04),
        ],
        flange=("bracelet_link", (0, 0, -0.061525), (PI, 0, 0)),
        gripper=dict(rpy=(0, 0, 0), body=(0.085, 0.045, 0.1), finger_from=0.1, tcp=0.15, opening=0.085),
    ),
    "ur5e": dict(
        title="Universal Robots UR5e with a Robotiq 2F-85",
        base="base", base_radius=0.075,
        joints=[
            ("shoulder_pan_joint", "base", "shoulder_link", (0, 0, 0.163), (0, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14159, 150, 0.06),
            ("shoulder_lift_joint", "shoulder_link", "upper_arm_link", (0, 0.138, 0), (0, H, 0), (0, 1, 0), -6.28319, 6.28319, 3.14159, 150, 0.06),
            ("elbow_joint", "upper_arm_link", "forearm_link", (0, -0.131, 0.425), (0, 0, 0), (0, 1, 0), -3.1415, 3.1415, 3.14159, 150, 0.05),
            ("wrist_1_joint", "forearm_link", "wrist_1_link", (0, 0, 0.392), (0, H, 0), (0, 1, 0), -6.28319, 6.28319, 3.14159, 28, 0.045),
            ("wrist_2_joint", "wrist_1_link", "wrist_2_link", (0, 0.127, 0), (0, 0, 0), (0, 0, 1), -6.28319, 6.28319, 3.14159, 28, 0.045),
            ("wrist_3_joint", "wrist_2_link", "wrist_3_link", (0, 0, 0.1), (0, 0, 0), (0, 1, 0), -6.28319, 6.28319, 3.14159, 28, 0.045),
        ],
        flange=("wrist_3_link", (0, 0.1, 0), (-H, 0, 0)),
        gripper=dict(rpy=(0, 0, 0), body=(0.085, 0.045, 0.1), finger_from=0.1, tcp=0.15, opening=0.085),
    ),
}

def polytope(name, part, poly):
    """Writes robots/<name>/collision/<part>.obj (a polytope from shapes.json) and returns its
    collision element."""
    rel = f"collision/{part}.obj"
    path = os.path.join(HERE, name, rel)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as fh:
        fh.write(f"# {name} {part}: the 26-DOP of the vendor's collision mesh (robots/derive_shapes.py)\n")
        fh.writelines(f"v {f(v)}\n" for v in poly["vertices"])
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in poly["triangles"])
    MESHES.append((name, rel))
    return f'    <collision><geometry><mesh filename="{rel}"/></geometry></collision>\n'


def vendor_shapes(name):
    """robots/<name>/shapes.json (derive_shapes.py: polytopes bounding the vendor meshes), if any."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), name, "shapes.json")
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        return json.load(fh)


def urdf(name, r):
    shapes = vendor_shapes(name)
    source = ("collision polytopes bounding the vendor meshes (shapes.json: " + shapes["source"] + ")"
              if shapes else "collision shapes are primitives from the vendor datasheets")
    out = [f'<?xml version="1.0"?>\n<!-- {r["title"]}. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;\n'
           f'     {source}. -->\n<robot name="{name}">\n']
    joints = r["joints"]
    links = [r["base"]] + [j[2] for j in joints]
    # Next joint's origin in each link (the segment its collision cylinder spans).
    nxt = {j[1]: j[3] for j in joints}
    fl_link, fl_xyz, fl_rpy = r["flange"]
    nxt.setdefault(fl_link, fl_xyz)
    radius = {r["base"]: r["base_radius"]}
    for j in joints:
        radius[j[2]] = j[10]
    for l in links:
        out.append(f'  <link name="{l}">\n')
        if shapes:
            out.append(polytope(name, l, shapes["links"][l]))
        else:
            out.append(segment(nxt.get(l, (0, 0, 0)), radius[l]))
        out.append('  </link>\n')
    for (jn, parent, child, xyz, rpy, axis, lo, hi, vel, eff, _) in joints:
        kind = "continuous" if lo is None else "revolute"
        lim = f'<limit effort="{eff}" velocity="{vel}"/>' if lo is None else f'<limit lower="{lo}" upper="{hi}" effort="{eff}" velocity="{vel}"/>'
        out.append(f'  <joint name="{jn}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{f(xyz)}" rpy="{f(rpy)}"/><axis xyz="{f(axis)}"/>{lim}</joint>\n')
    g = r["gripper"]
    out.append('  <link name="flange"/>\n')
    out.append(f'  <joint name="flange_joint" type="fixed"><parent link="{fl_link}"/><child link="flange"/><origin xyz="{f(fl_xyz)}" rpy="{f(fl_rpy)}"/></joint>\n')
    if shapes:
        # The vendor's gripper, held open, in the flange frame (shapes.json); the TCP between the pads, z along the approach, y the closing axis.
        for part in ("gripper", "left_finger", "right_finger"):
            body = polytope(name, part, shapes["gripper"][part])
            out.append(f'  <link name="{part}">\n{body}  </link>\n')
            out.append(f'  <joint name="{part}_joint" type="fixed"><parent link="flange"/><child link="{part}"/><origin xyz="0 0 0"/></joint>\n')
        t = shapes["tcp"]
        yx, yy = t["closing_axis"][0], t["closing_axis"][1]
        yaw = math.atan2(-yx, yy)
        # The fingers are symmetric: of the two yaws that put y along the closing axis, the one
        # within ±90° of the flange's.
        if yaw > H + 1e-9:
            yaw -= PI
        elif yaw <= -H - 1e-9:
            yaw += PI
        xyz = t["xyz"]
        out.append('  <link name="tcp"/>\n')
        out.append(f'  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="{f(xyz)}" rpy="0 0 {yaw:.15g}"/></joint>\n')
        out.append('</robot>\n')
        return "".join(out)
    bx, by, bz = g["body"]
    out.append(f'  <link name="gripper"><collision><origin xyz="0 0 {bz / 2:.9g}"/><geometry><box size="{bx} {by} {bz}"/></geometry></collision></link>\n')
    out.append(f'  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0" rpy="{f(g["rpy"])}"/></joint>\n')
    # Fingers close along the gripper's y (the TCP's closing axis), reaching 1 cm past the TCP.
    flen = g["tcp"] + 0.01 - g["finger_from"]
    for side, s in (("left", 1), ("right", -1)):
        out.append(f'  <link name="{side}_finger"><collision><origin xyz="0 0 {flen / 2:.9g}"/><geometry><box size="0.022 0.012 {flen:.9g}"/></geometry></collision></link>\n')
        out.append(f'  <joint name="{side}_finger_joint" type="fixed"><parent link="gripper"/><child link="{side}_finger"/>'
                   f'<origin xyz="0 {s * (g["opening"] / 2 + 0.006):.9g} {g["finger_from"]}"/></joint>\n')
    out.append('  <link name="tcp"/>\n')
    out.append(f'  <joint name="tcp_joint" type="fixed"><parent link="gripper"/><child link="tcp"/><origin xyz="0 0 {g["tcp"]}"/></joint>\n')
    out.append('</robot>\n')
    return "".join(out)


HERE = os.path.dirname(os.path.abspath(__file__))
# (robot, path in its folder) of every collision mesh written, for the table psi-robot builds in.
MESHES = []

if __name__ == "__main__":
    for name, r in ROBOTS.items():
        os.makedirs(os.path.join(HERE, name), exist_ok=True)
        with open(os.path.join(HERE, name, "robot.urdf"), "w") as fh:
            fh.write(urdf(name, r))
        print(name)
    rs = os.path.join(HERE, "..", "operators", "robot", "src", "shipped_meshes.rs")
    with open(rs, "w") as fh:
        fh.write("//! Written by robots/generate.py: the shipped robots' collision meshes, built into the binary\n"
                 "//! beside their URDFs.\n\n"
                 "/// (robot, path in its folder as the URDF names it, the OBJ text).\n"
                 "pub(crate) const SHIPPED_MESHES: &[(&str, &str, &str)] = &[\n")
        for name, rel in MESHES:
            fh.write(f'    (\n        "{name}",\n        "{rel}",\n        include_str!("../../../robots/{name}/{rel}"),\n    ),\n')
        fh.write("];\n")
