"""A ROS 2 arm as rmw_zenoh puts it on zenoh, with the eclipse-zenoh client only: what
`psi robot send` / `ros2.arm` must drive.

    ros2_fake_arm.py LISTEN_ENDPOINT MODE SECONDS JOINT=POS[,JOINT=POS...]

Listens on LISTEN_ENDPOINT (peer mode, no scouting), publishes `sensor_msgs/msg/JointState` on
`/joint_states` at 100 Hz with rmw_zenoh's 33-byte attachment, and takes
`trajectory_msgs/msg/JointTrajectory` on `/joint_trajectory_controller/joint_trajectory`
(Jazzy's keys and type hashes). MODE `follow` moves its joints along each trajectory received
(linear in time, as a JointTrajectoryController given positions only); `freeze` stops publishing
joint states 0.3 s after a trajectory arrives. Runs at most SECONDS, then prints a JSON summary:
the trajectories and stops (empty trajectories) received, each attachment checked against the
publisher's liveliness token (the GID is XXH3-128 of it), and the psi tokens seen.
"""
import json
import struct
import sys
import threading
import time

import numpy as np
import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

listen, mode, seconds, joints_arg = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
names = [kv.split("=")[0] for kv in joints_arg.split(",")]
position = np.array([float(kv.split("=")[1]) for kv in joints_arg.split(",")])

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
JT = "trajectory_msgs/msg/JointTrajectory"
JS = "sensor_msgs/msg/JointState"
TRAJ_KEY = ("0/joint_trajectory_controller/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/"
            "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e")
STATE_KEY = ("0/joint_states/sensor_msgs::msg::dds_::JointState_/"
             "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", json.dumps([listen]))
conf.insert_json5("connect/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)
zid = str(session.zid())
my_token = f"@ros2_lv/0/{zid}/0/1/MP/%/%/fake_arm/%joint_states/sensor_msgs::msg::dds_::JointState_/{STATE_KEY.rsplit('/', 1)[1]}/::,10:,:,:,,"
session.liveliness().declare_token(f"@ros2_lv/0/{zid}/0/0/NN/%/%/fake_arm")
session.liveliness().declare_token(my_token)
my_gid = xxhash.xxh3_128(my_token.encode()).intdigest().to_bytes(16, "little")

lock = threading.Lock()
received = []  # (arrival, msg dict)
current = {"traj": None, "at": None, "frozen": False}
attachments = []


def on_trajectory(sample):
    att = sample.attachment.to_bytes() if sample.attachment is not None else b""
    msg = ts.deserialize_cdr(bytes(sample.payload.to_bytes()), JT)
    now = time.time()
    with lock:
        attachments.append(att.hex())
        pts = [(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9, list(p.positions)) for p in msg.points]
        received.append({"joint_names": list(msg.joint_names), "points": len(pts),
                         "velocities": sum(len(p.velocities) for p in msg.points),
                         "stamp": msg.header.stamp.sec, "attachment_bytes": len(att)})
        if pts:
            current["traj"], current["at"] = (list(msg.joint_names), pts), now
        else:
            current["traj"] = None  # a stop: hold here


seen_tokens = set()


def on_token(sample):
    if sample.kind == zenoh.SampleKind.PUT:
        with lock:
            seen_tokens.add(str(sample.key_expr))


# Every entity psi announces while it runs (it may be gone by the end).
token_sub = session.liveliness().declare_subscriber("@ros2_lv/0/**", on_token, history=True)
session.declare_subscriber(TRAJ_KEY, on_trajectory)
pub = session.declare_publisher(STATE_KEY)

start = time.time()
seq = 1
while time.time() - start < seconds:
    with lock:
        traj, at = current["traj"], current["at"]
        if traj is not None:
            jn, pts = traj
            t = time.time() - at
            times = [p[0] for p in pts]
            for j, name in enumerate(jn):
                if name in names:
                    values = [p[1][j] for p in pts]
                    position[names.index(name)] = float(np.interp(t, times, values))
            if mode == "freeze" and t > 0.3:
                current["frozen"] = True
        frozen = current["frozen"]
    if not frozen:
        now = time.time_ns()
        msg = T[JS](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=now // 10**9, nanosec=now % 10**9), frame_id=""),
                    name=names, position=position.copy(), velocity=np.array([], dtype=np.float64),
                    effort=np.array([], dtype=np.float64))
        att = struct.pack("<qqB", seq, now, 16) + my_gid
        seq += 1
        pub.put(bytes(ts.serialize_cdr(msg, JS)), attachment=att)
    time.sleep(0.01)

# psi's tokens, and each trajectory attachment against its publisher's token.
with lock:
    tokens = sorted(seen_tokens)
psi_tokens = [t for t in tokens if f"/{zid}/" not in t]
mp = [t for t in psi_tokens if "/MP/" in t and "%joint_trajectory_controller%joint_trajectory" in t]
checked = []
for i, a in enumerate(attachments):
    b = bytes.fromhex(a)
    ok = len(b) == 33 and b[16] == 16
    seq_i, ts_i = struct.unpack("<qq", b[:16]) if ok else (None, None)
    gid_ok = ok and any(xxhash.xxh3_128(t.encode()).intdigest().to_bytes(16, "little") == b[17:] for t in mp)
    checked.append({"sequence": seq_i, "timestamp_recent": bool(ok and abs(ts_i - time.time_ns()) < 60e9), "gid_matches_token": gid_ok})
print(json.dumps({"received": received, "attachments": checked, "tokens": psi_tokens,
                  "final_position": position.tolist()}))
session.close()
