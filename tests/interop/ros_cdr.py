"""Checks psi's CDR against the `rosbags` library's (the real message definitions).

    ros_cdr.py decode TYPE FILE    print the message in FILE (CDR) as JSON
    ros_cdr.py encode-joint-state FILE   write a sensor_msgs/msg/JointState to FILE
"""
import json
import sys

import numpy as np
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types


def plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "__dataclass_fields__"):
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if k != "__msgtype__"}
    return v


if sys.argv[1] == "decode":
    msg = ts.deserialize_cdr(open(sys.argv[3], "rb").read(), sys.argv[2])
    print(json.dumps(plain(msg)))
else:
    Time = T["builtin_interfaces/msg/Time"]
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=Time(sec=12, nanosec=500), frame_id="base"),
        name=["joint2", "joint1"], position=np.array([0.25, -1.5]),
        velocity=np.array([0.0, 0.1]), effort=np.array([], dtype=np.float64))
    open(sys.argv[2], "wb").write(bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
