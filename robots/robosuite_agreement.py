#!/usr/bin/env python3
"""Labels psi's scene-matched pairs with robosuite and prints how often the two agree.

Not part of CI: robosuite 1.5.2 needs MuJoCo 3.3.7 and takes about a second a pair.

    python3 -m venv /tmp/rs && /tmp/rs/bin/pip install robosuite==1.5.2 mujoco==3.3.7
    psi sim scenes --robot xarm7 --tasks pick-place,pour --episodes 12 --out /tmp/xarm7.jsonl
    /tmp/rs/bin/python robots/robosuite_agreement.py /tmp/xarm7.jsonl [--pairs N]

Each line of the scenes file (`psi sim scenes`) is one demonstration: the object trajectory in the
robot base frame, the object's size, the arm's start posture, the anchors in order (each with the
posture psi's arm ended each approach leg in), the tolerances and psi's label of each pair. Here
the same scene is built in robosuite: the arm without its mount on a table whose top is at the
base's height, an upright cylinder of the object's size standing at the trajectory's first pose,
the arm at psi's start posture. The OSC_POSE controller (absolute targets, 20 Hz) drives the
gripper's `grip_site` in linear moves (0.2 m/s and 1 rad/s; straight in to the grasp at 0.05 m/s)
to psi's via point (10 cm above the pre-grasp), the pre-grasp and the grasp, each leg's end held
with integral action on position and orientation, the null space pulling toward the posture psi
ended that leg in. The fingers close, the object is welded to the hand (the paper's Simulate step
attaches it rigidly), and the grip site follows the demonstrated object poses times the grasp
transform measured then; an arm still behind at the end has up to `catch_up` × the duration
(psi's allowance) to come within the following tolerance of the last target.

The gripper (palm and fingers) passes through the standing object, as psi's does (its
`touch_links`) and as the paper's Simulate abstracts the grasp ("the object becomes rigidly
attached to the end-effector when the grasp pose is reached"): a grasp from the side through
the object's axis sinks the Franka Hand's palm ~5 mm into a 3.3 cm-radius can, and from 50°
above the palm meets the rim of a 22 cm one 5 cm before the grasp, which a rigid palm pushes
over. `--gripper-pushes` makes the gripper a rigid body to the object instead (then the open
gripper must not knock it over, tilted past 30°).

A pair succeeds when every leg of the approach ends within psi's tolerances of its target, no
two links touch (MuJoCo's meshes; it leaves parent and child out), no arm link touches the table
or sinks into the object deeper than psi's graze (`graze_m`) nor the gripper the table, and the
task criterion (the numbers in the scene line, psi's) holds on the object's simulated path. Each
row of `--out` also keeps the carry's worst tracking error and each joint's top speed.

Prints agreement and Cohen's kappa per task and overall, and the disagreements by the reason
each side gives.
"""
import argparse, json, math, sys
from collections import Counter

import numpy as np
import robosuite
from robosuite.environments.manipulation.lift import Lift
from robosuite.models.arenas import TableArena
from robosuite.models.objects import CylinderObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils import transform_utils as T

ROBOTS = {"xarm7": "XArm7", "panda": "Panda", "gen3": "Kinova3", "ur5e": "UR5e"}

def quat_xyzw_to_mat(q):
    return T.quat2mat(np.asarray(q, float))


def rotvec(R):
    """The rotation vector of R, angle in [0, π] (the quaternion taken with w ≥ 0)."""
    q = T.mat2quat(R)
    return T.quat2axisangle(-q if q[3] < 0 else q)


class Scene(Lift):
    """Lift with psi's scene: a cylinder of the demonstration's size, the table top at the base."""

    TABLE_TOP = 0.8

    def __init__(self, scene, base_drop=0.0, gripper_pushes=False, **kw):
        self.scene = scene
        self.gripper_pushes = gripper_pushes
        # How far below the table top to put the robot model's root so that its base body
        # stands on the top (robosuite's arm models lift the base above their root).
        self.base_drop = base_drop
        super().__init__(**kw)

    def _load_model(self):
        super(Lift, self)._load_model()
        # No mount: the base stands on the table top (psi's table_z = 0), 8 cm in from its edge.
        self.robots[0].robot_model.set_base_xpos([-0.72, 0.0, self.TABLE_TOP - self.base_drop])
        self.table_offset = np.array([0.0, 0.0, self.TABLE_TOP + self.scene["table_z_m"]])
        arena = TableArena(table_full_size=(1.6, 1.6, 0.05), table_friction=(1.0, 5e-3, 1e-4),
                           table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        o = self.scene["object"]
        self.cube = CylinderObject(name="object", size=[o["radius_m"], o["height_m"] / 2],
                                   rgba=[0.2, 0.6, 0.9, 1], density=300, friction=(1.5, 0.01, 0.001))
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[r.robot_model for r in self.robots],
                                      mujoco_objects=self.cube)
        # The paper's Simulate step attaches the object rigidly to the gripper once it reaches
        # the grasp ("abstracting away the simulation of grasp stability"), as psi does: a weld,
        # switched on when the fingers have closed.
        import xml.etree.ElementTree as ET
        self.model.equality.append(ET.Element("weld", attrib={
            "name": "attach", "body1": self.robots[0].gripper["right"].root_body,
            "body2": self.cube.root_body, "active": "false"}))
        if not self.gripper_pushes:
            for b in self.robots[0].gripper["right"].worldbody.iter("body"):
                self.model.contact.append(ET.Element("exclude", attrib={
                    "body1": b.get("name"), "body2": self.cube.root_body}))

    def _reset_internal(self):
        super(Lift, self)._reset_internal()


def make_env(scene, gripper_pushes=False):
    ctrl = robosuite.load_composite_controller_config(controller="BASIC", robot=ROBOTS[scene["robot"]])
    arm = ctrl["body_parts"]["right"]
    arm.update(input_type="absolute", input_ref_frame="world")
    kw = dict(robots=ROBOTS[scene["robot"]], controller_configs=ctrl, base_types="NullMount", has_renderer=False,
              has_offscreen_renderer=False, use_camera_obs=False, use_object_obs=False, control_freq=20,
              horizon=100000, ignore_done=True, hard_reset=False, initialization_noise=None, reward_shaping=False)
    # Built twice: once to measure where the model puts its base above its root.
    probe = Scene(scene, gripper_pushes=gripper_pushes, **kw)
    drop = probe.sim.data.body_xpos[probe.sim.model.body_name2id("robot0_base")][2] - Scene.TABLE_TOP
    probe.close()
    return Scene(scene, base_drop=drop, gripper_pushes=gripper_pushes, **kw)


class Pair:
    def __init__(self, env, scene):
        self.env, self.scene = env, scene
        self.sim = env.sim
        self.robot = env.robots[0]
        self.site = self.sim.model.site_name2id("gripper0_right_grip_site")
        self.base = self.sim.model.body_name2id("robot0_base")
        self.obj_body = self.sim.model.body_name2id(env.cube.root_body)
        self.table_geoms = {i for i in range(self.sim.model.ngeom)
                            if (self.sim.model.geom_id2name(i) or "").startswith("table")}
        names = [self.sim.model.geom_id2name(i) or "" for i in range(self.sim.model.ngeom)]
        body = lambda i: self.sim.model.body_id2name(self.sim.model.geom_bodyid[i]) or ""
        # The links on the base (the base, and the first link turning on it) stand on the table,
        # as psi's do.
        on_base = ("robot0_base", "robot0_fixed_base_link", "robot0_link0", "robot0_link_base", "robot0_link1",
                   "robot0_shoulder_link")
        self.arm_geoms = {i for i, n in enumerate(names) if body(i).startswith("robot0_") and body(i) not in on_base}
        self.gripper_geoms = {i for i, n in enumerate(names) if n.startswith("gripper0_")}
        self.link_geoms = {i for i in range(self.sim.model.ngeom) if body(i).startswith("robot0_")}
        self.obj_geoms = {i for i in range(self.sim.model.ngeom) if self.sim.model.geom_bodyid[i] == self.obj_body}

    def base_pose(self):
        return self.sim.data.body_xmat[self.base].reshape(3, 3), self.sim.data.body_xpos[self.base].copy()

    def to_base(self, R, p):
        Rb, pb = self.base_pose()
        return Rb.T @ R, Rb.T @ (p - pb)

    def site_pose(self):
        return self.to_base(self.sim.data.site_xmat[self.site].reshape(3, 3), self.sim.data.site_xpos[self.site].copy())

    def object_pose(self):
        return self.to_base(self.sim.data.body_xmat[self.obj_body].reshape(3, 3), self.sim.data.body_xpos[self.obj_body].copy())

    def site_from_tcp(self):
        """robosuite's grip site in psi's TCP frame (rotation, offset): both read at psi's start
        posture, where the two arms' flanges coincide. The fingers are symmetric, so which way
        round each names the closing axis is a convention (this keeps psi's); the offset puts
        robosuite's gripper where psi's stands at every target (robosuite's grip site is not
        the pads' centre: 2.2 cm short of it on the xArm gripper, 3.6 mm past it on the Franka
        Hand)."""
        R_tcp = quat_xyzw_to_mat(self.scene["tcp_at_home"][3:])
        p_tcp = np.asarray(self.scene["tcp_at_home"][:3], float)
        R_site, p_site = self.site_pose()
        return R_tcp.T @ R_site, R_tcp.T @ (p_site - p_tcp)

    def contact(self):
        """The first forbidden contact: an arm link or the gripper on the table, an arm link on the object."""
        for k in range(self.sim.data.ncon):
            c = self.sim.data.contact[k]
            g = {c.geom1, c.geom2}
            robot = g & (self.arm_geoms | self.gripper_geoms)
            if robot and g & self.table_geoms:
                name = self.sim.model.body_id2name(self.sim.model.geom_bodyid[min(robot)])
                return f"collision ({name.split('_', 1)[1]} on the table)"
            if c.geom1 in self.link_geoms and c.geom2 in self.link_geoms:
                # MuJoCo leaves out parent-child pairs itself; any other is the arm on itself.
                b1, b2 = (self.sim.model.body_id2name(self.sim.model.geom_bodyid[x]) for x in (c.geom1, c.geom2))
                return f"collision ({b1.split('_', 1)[1]} on {b2.split('_', 1)[1]})"
            # An arm link may graze the object by psi's allowance (`graze_m`, parry's depth
            # there, MuJoCo's contact distance here) before it counts.
            if g & self.arm_geoms and g & self.obj_geoms and -c.dist > self.scene.get("graze_m", 0.0):
                name = self.sim.model.body_id2name(self.sim.model.geom_bodyid[min(g & self.arm_geoms)])
                return f"collision ({name.split('_', 1)[1]} on the object)"
        return None

    def step(self, R, p, grip):
        """One 20 Hz control step toward the grip site pose (R, p) in the base frame."""
        Rb, pb = self.base_pose()
        R, p = Rb @ R, Rb @ p + pb
        aa = T.quat2axisangle(T.mat2quat(R))
        self.env.step(np.concatenate([p, aa, [grip]]))

    def error(self, R, p):
        Rs, ps = self.site_pose()
        dr = np.linalg.norm(rotvec(R.T @ Rs))
        return np.linalg.norm(ps - p), dr

    def attach(self, on=True):
        """Weld the object to the gripper where it is now (`on`), or release it."""
        import mujoco
        m, d = self.sim.model._model, self.sim.data._data
        e = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "attach")
        b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
        R1, p1 = d.xmat[b1].reshape(3, 3), d.xpos[b1]
        R2, p2 = d.xmat[b2].reshape(3, 3), d.xpos[b2]
        # relpose: body2 in body1's frame (position, then quaternion w x y z); anchor at body2.
        q = T.mat2quat(R1.T @ R2)
        m.eq_data[e, :3] = 0.0
        m.eq_data[e, 3:6] = R1.T @ (p2 - p1)
        m.eq_data[e, 6:10] = [q[3], q[0], q[1], q[2]]
        d.eq_active[e] = int(on)

    def toppled(self):
        """The open gripper knocking the standing object over before it closes (tilted past 30°;
        a push that leaves it upright the closing fingers take back, as on a real arm)."""
        Ro, _ = self.object_pose()
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(Ro[2, 2])))))
        return f"object toppled ({tilt:.0f}°)" if tilt > 30 else None

    def track(self, R, p):
        """How far the carry falls behind its target and how fast the joints turn (its worst so far)."""
        dp, dr = self.error(R, p)
        c = self.carry
        c["max_off_m"], c["max_off_rad"] = max(c["max_off_m"], float(dp)), max(c["max_off_rad"], float(dr))
        qd = np.abs(self.sim.data.qvel[self.robot._ref_joint_vel_indexes])
        c["max_joint_speed"] = [max(a, float(b)) for a, b in zip(c["max_joint_speed"], qd)]

    def run(self, anchor):
        self.carry = None
        s = self.scene
        env = self.env
        env.reset()
        self.attach(on=False)
        robot = self.robot
        home = np.asarray(s["home"], float)
        self.sim.data.qpos[robot._ref_joint_pos_indexes] = home
        o0 = s["poses"][0]
        Rb, pb = self.base_pose()
        q = T.mat2quat(Rb @ quat_xyzw_to_mat(o0[3:]))
        env.sim.data.set_joint_qpos(env.cube.joints[0], np.concatenate([Rb @ np.asarray(o0[:3]) + pb, [q[3], q[0], q[1], q[2]]]))
        self.sim.forward()
        M, d = self.site_from_tcp()
        # The controller starts from psi's start posture; each leg below sets its own null-space target.
        arm = robot.composite_controller.part_controllers["right"]
        arm.update_base_pose() if hasattr(arm, "update_base_pose") else None
        arm.update(force=True)
        arm.update_initial_joints(home)
        arm.reset_goal()
        tol = s["tolerance"]
        pose = lambda p7: (quat_xyzw_to_mat(p7[3:]) @ M,
                           np.asarray(p7[:3], float) + quat_xyzw_to_mat(p7[3:]) @ d)
        Rg, pg = pose(anchor["grasp"])
        Rp, pp = pose(anchor["pregrasp"])
        via = (Rp, pp + np.array([0, 0, s["via_height_m"]]))
        legs = [("approach", via, (tol["follow_m"], tol["follow_rad"])),
                ("pre-grasp", (Rp, pp), (tol["grasp_m"], tol["grasp_rad"])),
                ("grasp", (Rg, pg), (tol["grasp_m"], tol["grasp_rad"]))]
        postures = anchor.get("leg_postures", [])
        for leg, (phase, (R, p), (tm, tr)) in enumerate(legs):
            stop = (tm, tr) if phase == "approach" else (0.002, 0.02)
            # The null space pulls toward the posture psi's controller ended this leg in (where
            # it got there): the two arms then take the same one of the redundant arm's
            # postures and differ in dynamics, shapes and contacts, not in the elbow each
            # controller prefers (robosuite's OSC otherwise drove the Panda's joint 5 to its
            # limit short of grasps psi's arm reaches).
            arm.update_initial_joints(np.asarray(postures[leg], float) if leg < len(postures) else home)
            # A linear move: the target slides from where the grip site is to the leg's end at
            # 0.2 m/s and 1 rad/s (a jump would let OSC swing the fingers through the object);
            # straight in to the grasp at 0.05 m/s, where OSC's lag at 0.2 m/s (2–3 cm, 0.1 rad)
            # swept the open fingers into the object a position-controlled arm passes clear of.
            v = 0.0025 if phase == "grasp" else 0.01
            R0, p0 = self.site_pose()
            dp, dr = self.error(R, p)
            n = max(1, int(math.ceil(max(dp / v, dr / (5 * v)))))
            q0, q1 = T.mat2quat(R0), T.mat2quat(R)
            for k in range(1, n):
                a = k / n
                self.step(T.quat2mat(T.quat_slerp(q0, q1, a)), p0 + (p - p0) * a, -1)
                c = self.contact() or self.toppled()
                if c:
                    return False, f"{c} during {phase}"
            # Hold the leg's end, correcting the setpoint by what is left (integral action on
            # position and orientation): OSC alone settles 1–2.5 cm and ~0.1 rad short where the
            # null-space pull and gravity hold the arm back, where a real waypoint controller
            # closes the gap.
            Rc, pc = R.copy(), p.copy()
            for _ in range(200):
                e = self.error(R, p)
                if e[0] <= stop[0] and e[1] <= stop[1]:
                    break
                self.step(Rc, pc, -1)
                c = self.contact() or self.toppled()
                if c:
                    return False, f"{c} during {phase}"
                Rs, ps = self.site_pose()
                pc = pc + 0.05 * (p - ps)
                if np.linalg.norm(pc - p) > 0.05:
                    pc = p + (pc - p) * 0.05 / np.linalg.norm(pc - p)
                # The orientation left, in the base frame, added to the setpoint a little at a
                # time and held within 0.2 rad of the target.
                w = rotvec(R @ Rs.T)
                Rc = T.quat2mat(T.axisangle2quat(0.05 * w)) @ Rc
                wc = rotvec(Rc @ R.T)
                if np.linalg.norm(wc) > 0.2:
                    Rc = T.quat2mat(T.axisangle2quat(wc * 0.2 / np.linalg.norm(wc))) @ R

            e = self.error(R, p)
            if e[0] > tm or e[1] > tr:
                return False, f"unreachable ({phase}): off {e[0]:.3f} m, {e[1]:.2f} rad"
        # The carry pulls toward the start posture again, as psi's controller does.
        arm.update_initial_joints(home)
        for _ in range(15):
            self.step(Rg, pg, 1)
        self.attach()
        Ro, po = self.object_pose()
        Rs, ps = self.site_pose()
        G_R, G_p = Ro.T @ Rs, Ro.T @ (ps - po)
        fps = s["fps"]
        poses = s["poses"]
        duration = (len(poses) - 1) / fps
        executed = [(Ro, po)]
        self.carry = dict(max_off_m=0.0, max_off_rad=0.0, max_joint_speed=[0.0] * len(robot._ref_joint_vel_indexes))
        ticks = int(math.ceil(duration / 0.05))
        for k in range(1, ticks + 1):
            t = min(k * 0.05, duration)
            x = t * fps
            i = min(int(x), len(poses) - 1)
            j = min(i + 1, len(poses) - 1)
            a = x - i
            pa, pbb = np.asarray(poses[i][:3]), np.asarray(poses[j][:3])
            qa, qb = np.asarray(poses[i][3:]), np.asarray(poses[j][3:])
            qt = T.quat_slerp(qa, qb, a)
            Rt, pt = quat_xyzw_to_mat(qt), pa + (pbb - pa) * a
            self.step(Rt @ G_R, pt + Rt @ G_p, 1)
            self.track(Rt @ G_R, pt + Rt @ G_p)
            c = self.contact()
            if c:
                return False, f"{c} during trajectory at {t:.2f} s"
            executed.append(self.object_pose())
        # An arm still behind at the end finishes late, as psi's may (its target waits, up to
        # `catch_up` × the duration in all): the last target held until the grip site is
        # within the following tolerance. OSC lags its moving target by 0.5–1 rad in a fast
        # pour and settles a centimetre or two short without integral action, so the
        # tolerance is not applied along the way, only the time.
        Re, pe = Rt @ G_R, pt + Rt @ G_p
        for _ in range(int(math.ceil(s.get("catch_up", 0.5) * duration / 0.05))):
            e = self.error(Re, pe)
            if e[0] <= tol["follow_m"] and e[1] <= tol["follow_rad"]:
                break
            self.step(Re, pe, 1)
            c = self.contact()
            if c:
                return False, f"{c} at the trajectory's end"
            executed.append(self.object_pose())
        # Dropped: the object left the fingers (the weld holds it; this guards against a weld that did not take).
        Ro, po = self.object_pose()
        Rs, ps = self.site_pose()
        if np.linalg.norm(po - (ps - Rs @ G_R.T @ G_p)) > 0.05:
            return False, "dropped"
        return check(s["criterion"], executed, poses)


def check(c, executed, demo):
    """psi's criteria (operators/sim/src/criteria.rs), on the simulated object path."""
    up = lambda R: R[:, 2]
    (R_end, p_end), (R0, _) = executed[-1], executed[0]
    demo_end = np.asarray(demo[-1][:3])
    demo0 = np.asarray(demo[0][:3])
    ang = lambda a, b: math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))))
    if c["task"] == "pick-place":
        h = p_end[2] - demo0[2]
        d = np.linalg.norm(p_end - demo_end)
        tilt = ang(up(R_end), np.array([0, 0, 1.0]))
        if h > c["max_height_m"]:
            return False, "criterion: ends too high"
        if d > c["max_distance_m"]:
            return False, f"criterion: ends {d:.3f} m from the demonstration's end"
        if tilt > c["max_tilt_deg"]:
            return False, "criterion: ends tilted"
        return True, None
    if c["task"] == "pour":
        up0 = up(R0)
        tilt, at = max(((ang(up(R), up0), R) for R, _ in executed), key=lambda x: x[0])
        toward = (demo_end - demo0)[:2]
        d = np.linalg.norm(p_end - demo_end)
        if tilt < c["min_tilt_deg"]:
            return False, f"criterion: tilts at most {tilt:.0f}°"
        if up(at)[:2] @ toward <= 0:
            return False, "criterion: tilts away"
        if d > c["max_distance_m"]:
            return False, f"criterion: ends {d:.3f} m from the demonstration's end"
        return True, None
    raise SystemExit(f"no criterion for task {c['task']}")


def scene_digest(scene, anchor, gripper_pushes):
    """What robosuite's label of a pair depends on: the scene without psi's labels, the anchor,
    and whether the gripper pushes the object."""
    import hashlib
    what = {k: v for k, v in scene.items() if k not in ("psi", "anchors")}
    key = [what, anchor] if gripper_pushes else [what, anchor, "gripper passes the object"]
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def kappa(a, b):
    n = len(a)
    if n == 0:
        return float("nan")
    po = sum(x == y for x, y in zip(a, b)) / n
    pa, pb = sum(a) / n, sum(b) / n
    pe = pa * pb + (1 - pa) * (1 - pb)
    return (po - pe) / (1 - pe) if pe < 1 else 1.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes")
    ap.add_argument("--pairs", type=int, default=0, help="stop after this many pairs (0: all)")
    ap.add_argument("--out", help="write every pair's two labels here (JSON lines)")
    ap.add_argument("--robosuite-labels", metavar="FILE",
                    help="take robosuite's label of each pair from an earlier --out of the same scenes "
                         "(robosuite's labels do not depend on psi's), simulating only the pairs it lacks")
    ap.add_argument("--gripper-pushes", action="store_true",
                    help="let the open gripper (palm and fingers) push the standing object, as a rigid body "
                         "would, instead of passing it as psi's and the paper's grasp abstraction does")
    args = ap.parse_args()
    rows = []
    with open(args.scenes) as fh:
        scenes = [json.loads(l) for l in fh if l.strip()]
    earlier = {}
    if args.robosuite_labels:
        with open(args.robosuite_labels) as fh:
            for n, l in enumerate(fh, 1):
                if l.strip():
                    r = json.loads(l)
                    earlier[(r["robot"], r["task"], r["seed"], r["anchor"])] = r
    out = open(args.out, "w") if args.out else None
    for scene in scenes:
        env, pair = None, None
        for anchor, psi in zip(scene["anchors"], scene["psi"]):
            key = (scene["robot"], scene["task"], scene["seed"], anchor["index"])
            digest = scene_digest(scene, anchor, args.gripper_pushes)
            old = earlier.get(key)
            if old and old.get("scene", digest) != digest:
                raise SystemExit(f"{args.robosuite_labels}: {key} was labelled on another scene")
            if old:
                ok, why = old["robosuite"], old["robosuite_reason"]
            else:
                if env is None:
                    env = make_env(scene, gripper_pushes=args.gripper_pushes)
                    pair = Pair(env, scene)
                ok, why = pair.run(anchor)
            carry = old.get("carry") if old else pair.carry
            row = dict(carry=carry, robot=scene["robot"], task=scene["task"], seed=scene["seed"], anchor=anchor["index"],
                       scene=digest, robosuite=ok, robosuite_reason=why, psi=psi["success"],
                       psi_reason=psi["reason"])
            rows.append(row)
            if out:
                out.write(json.dumps(row) + "\n")
                out.flush()
            print(f"{scene['task']} {scene['seed']} anchor {anchor['index']}: robosuite {ok} ({why}), psi {psi['success']} ({psi['reason']})",
                  file=sys.stderr)
            if args.pairs and len(rows) >= args.pairs:
                break
        if env is not None:
            env.close()
        if args.pairs and len(rows) >= args.pairs:
            break
    for task in sorted({r["task"] for r in rows}) + ["all"]:
        sel = [r for r in rows if task in ("all", r["task"])]
        a, b = [r["psi"] for r in sel], [r["robosuite"] for r in sel]
        agree = sum(x == y for x, y in zip(a, b)) / len(sel)
        print(f"{rows[0]['robot']} {task}: {len(sel)} pairs, agreement {100 * agree:.1f} %, kappa {kappa(a, b):.2f}, "
              f"success psi {sum(a)} robosuite {sum(b)}")
    why = Counter()
    for r in rows:
        if r["psi"] != r["robosuite"]:
            side = "psi fails" if not r["psi"] else "robosuite fails"
            reason = (r["psi_reason"] if not r["psi"] else r["robosuite_reason"]) or ""
            why[(side, reason.split(" at ")[0].split(":")[0].split(" (off")[0])] += 1
    for (side, reason), n in why.most_common():
        print(f"  {n:3d}  {side}: {reason}")


if __name__ == "__main__":
    main()
