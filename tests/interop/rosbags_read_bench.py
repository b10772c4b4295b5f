"""The yardstick for `psi demo import`'s speed: the same bag read with the Python `rosbags`
library (a benchmark script, not a test).

    rosbags_read_bench.py BAG [--png OUT_DIR]

Reads the RealSense ROS 2 wrapper's color and aligned-depth topics with `AnyReader` (rosbag2
folders and MCAP files, ROS 1 bags), deserialises every `sensor_msgs/Image` into a numpy
array, pairs color and depth by stamp (nearest within 20 ms), and with `--png` writes each
pair as BOP's `rgb/NNNNNN.png` and 16-bit `depth/NNNNNN.png` with Pillow, as `psi demo import`
does. Prints JSON: frames paired, seconds, frames/s.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image
from rosbags.highlevel import AnyReader

COLOR = ("/camera/camera/color/image_raw", "/device_0/sensor_1/Color_0/image/data")
DEPTH = (
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/device_0/sensor_0/Depth_0/image/data",
)


def array(msg):
    if msg.encoding in ("rgb8", "bgr8"):
        a = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
        a = a.reshape(msg.height, msg.width, 3)
        return a[:, :, ::-1] if msg.encoding == "bgr8" else a
    if msg.encoding in ("16UC1", "mono16"):
        return np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.step // 2)[:, : msg.width]
    raise SystemExit(f"unknown encoding {msg.encoding}")


def main():
    bag = Path(sys.argv[1])
    out = Path(sys.argv[sys.argv.index("--png") + 1]) if "--png" in sys.argv else None
    start = time.perf_counter()
    color, depth = [], []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in COLOR + DEPTH]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            (color if conn.topic in COLOR else depth).append((stamp, array(msg)))
    depth.sort(key=lambda d: d[0])
    stamps = np.array([d[0] for d in depth], dtype=np.int64)
    if out:
        (out / "rgb").mkdir(parents=True, exist_ok=True)
        (out / "depth").mkdir(parents=True, exist_ok=True)
    frames = 0
    for stamp, rgb in sorted(color, key=lambda c: c[0]):
        if len(stamps) == 0:
            break
        i = int(np.argmin(np.abs(stamps - stamp)))
        if abs(int(stamps[i]) - stamp) > 20_000_000:
            continue
        if out:
            Image.fromarray(np.ascontiguousarray(rgb)).save(out / "rgb" / f"{frames:06d}.png")
            Image.fromarray(np.ascontiguousarray(depth[i][1])).save(out / "depth" / f"{frames:06d}.png")
        frames += 1
    s = time.perf_counter() - start
    print(json.dumps({"frames": frames, "seconds": round(s, 3), "frames_per_s": round(frames / s, 1)}))


if __name__ == "__main__":
    main()
