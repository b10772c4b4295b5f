"""A ROS 2 camera as rmw_zenoh puts it on zenoh (the RealSense wrapper's topics, Jazzy's keys),
with the eclipse-zenoh client only: what `ros2.camera` must read.

    ros2_fake_camera.py LISTEN_ENDPOINT EPISODE_DIR SECONDS [MASK_TOPIC]

Listens on LISTEN_ENDPOINT (peer mode, no scouting) and plays the psi episode folder's frames
at 30 Hz, looping, for SECONDS: rgb8 color on `/camera/camera/color/image_raw`, 16UC1 depth on
`/camera/camera/aligned_depth_to_color/image_raw` (stamped 2 ms after its color), and
`CameraInfo` (K = psi's cam_K: both put pixel centres at integers) on
`/camera/camera/color/camera_info`, each sample with rmw_zenoh's attachment. With MASK_TOPIC,
it is also the external segmenter: each frame's `mask_visib` mask as a mono8 `Image` with its
color frame's header stamp, three frames late (a segmenter's latency). Prints how many frames
it published.
"""
import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import xxhash
import zenoh
from PIL import Image
from rosbags.typesys import Stores, get_typestore

listen, episode, seconds = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3])
mask_topic = sys.argv[4] if len(sys.argv) > 4 else None
cam_k = json.loads((episode / "scene_camera.json").read_text())["0"]["cam_K"]
frames = []
for png in sorted((episode / "rgb").glob("*.png")):
    rgb = np.asarray(Image.open(png).convert("RGB"))
    depth = np.asarray(Image.open(episode / "depth" / png.name)).astype(np.uint16)
    mask = np.asarray(Image.open(episode / "mask_visib" / f"{png.stem}_000000.png")).astype(np.uint8)
    frames.append((rgb, depth, mask))
h, w = frames[0][1].shape

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
HASH = {
    "sensor_msgs/msg/Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "sensor_msgs/msg/CameraInfo": "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
}

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", json.dumps([listen]))
conf.insert_json5("connect/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)
zid = str(session.zid())
session.liveliness().declare_token(f"@ros2_lv/0/{zid}/0/0/NN/%camera/%/camera")


class Pub:
    def __init__(self, eid, topic, ty):
        dds = ty.replace("/msg/", "::msg::dds_::") + "_"
        self.key = f"0/{topic.strip('/')}/{dds}/{HASH[ty]}"
        token = f"@ros2_lv/0/{zid}/0/{eid}/MP/%/%camera/camera/{topic.replace('/', '%')}/{dds}/{HASH[ty]}/::,10:,:,:,,"
        self.token = session.liveliness().declare_token(token)
        self.gid = xxhash.xxh3_128(token.encode()).intdigest().to_bytes(16, "little")
        # Blocking, not dropping, when the link is busy: every frame arrives.
        self.pub = session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.BLOCK)
        self.ty, self.seq = ty, 1

    def put(self, msg):
        att = struct.pack("<qqB", self.seq, time.time_ns(), 16) + self.gid
        self.seq += 1
        self.pub.put(bytes(ts.serialize_cdr(msg, self.ty)), attachment=att)


color = Pub(1, "/camera/camera/color/image_raw", "sensor_msgs/msg/Image")
depth = Pub(2, "/camera/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image")
info = Pub(3, "/camera/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
masks = Pub(4, mask_topic, "sensor_msgs/msg/Image") if mask_topic else None
late = []


def header(ns):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id="camera_color_optical_frame")


def image(ns, enc, arr):
    data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
    return T["sensor_msgs/msg/Image"](header=header(ns), height=h, width=w, encoding=enc, is_bigendian=0,
                                      step=w * arr.itemsize * (arr.shape[2] if arr.ndim == 3 else 1), data=data)


k = [cam_k[0], 0.0, cam_k[2], 0.0, cam_k[4], cam_k[5], 0.0, 0.0, 1.0]
start = time.time()
n = 0
while time.time() - start < seconds:
    ns = time.time_ns()
    rgb, d, m = frames[n % len(frames)]
    info.put(T["sensor_msgs/msg/CameraInfo"](
        header=header(ns), height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5), k=np.array(k),
        r=np.eye(3).flatten(), p=np.array([k[0], 0, k[2], 0, 0, k[4], k[5], 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))
    color.put(image(ns, "rgb8", rgb))
    depth.put(image(ns + 2_000_000, "16UC1", d))
    if masks:
        late.append(image(ns, "mono8", (m > 0).astype(np.uint8) * 255))
        if len(late) > 3:
            masks.put(late.pop(0))
    n += 1
    time.sleep(max(0.0, start + n / 30.0 - time.time()))
for msg in late if masks else []:
    masks.put(msg)
print(json.dumps({"published": n}))
session.close()
