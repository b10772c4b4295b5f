"""Writes a psi episode folder as the bags a lab records, with the `rosbags` library (an
independent implementation of rosbag2/MCAP, ROS 1 bags, CDR and ROS 1 serialization, with
the real message definitions).

    rosbag_writer.py EPISODE_DIR OUT KIND

KIND:
  ros2       a rosbag2 (MCAP storage) as the RealSense ROS 2 wrapper publishes with
             align_depth: rgb8 color, 16UC1 aligned depth, color camera_info, /tf_static
             (base_link -> camera_link -> camera_color_optical_frame), and a PNG
             CompressedImage of the color on `.../image_raw/compressed`.
  realsense  a ROS 1 bag laid out as RealSense Viewer / rs-record write them (lz4 chunks):
             Color_0 and Depth_0 streams with their camera_info and tf, depth as mono16 in
             units of 0.1 mm (`Depth Units` 0.0001).
  badenc     like ros2, but the color is `yuv422`.

Stamps: frame f at 1.7e9 s + f / fps; depth 3 ms after its color; one stray depth frame 10 s
after the end (unmatched). camera_info K is psi's cam_K (both put pixel centres at
integers, as OpenCV does).
"""

import io
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image
from rosbags.typesys import Stores, get_typestore


def load(episode: Path):
    cams = json.loads((episode / "scene_camera.json").read_text())
    meta = json.loads((episode / "psi.json").read_text())
    frames = []
    for f in range(meta["frames"]):
        rgb = np.asarray(Image.open(episode / "rgb" / f"{f:06d}.png").convert("RGB"))
        depth = np.asarray(Image.open(episode / "depth" / f"{f:06d}.png")).astype(np.uint16)
        frames.append((rgb, depth))
    return cams["0"]["cam_K"], meta, frames


def quat_from_matrix(r):
    # Shepperd's method, for a proper rotation.
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0:
        s = (t + 1.0) ** 0.5 * 2
        return ((r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, s / 4)
    i = max(range(3), key=lambda k: r[k][k])
    j, k = (i + 1) % 3, (i + 2) % 3
    s = (1.0 + r[i][i] - r[j][j] - r[k][k]) ** 0.5 * 2
    q = [0.0, 0.0, 0.0]
    q[i] = s / 4
    q[j] = (r[j][i] + r[i][j]) / s
    q[k] = (r[k][i] + r[i][k]) / s
    w = (r[k][j] - r[j][k]) / s
    return (q[0], q[1], q[2], w)


def main():
    episode, out, kind = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
    cam_k, meta, frames = load(episode)
    fps = meta["fps"]
    h, w = frames[0][1].shape
    ros1 = kind == "realsense"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    if ros1:
        def header(ns, frame):
            return T["std_msgs/msg/Header"](seq=0, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)
    else:
        def header(ns, frame):
            return T["std_msgs/msg/Header"](stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    k = [cam_k[0], 0.0, cam_k[2], 0.0, cam_k[4], cam_k[5], 0.0, 0.0, 1.0]
    p = [k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0]

    def info(ns, frame):
        # ROS 1 spells the matrices in capitals (D, K, R, P).
        m = {"D": np.zeros(5), "K": np.array(k), "R": np.eye(3).flatten(), "P": np.array(p)}
        m = m if ros1 else {key.lower(): v for key, v in m.items()}
        return T["sensor_msgs/msg/CameraInfo"](
            header=header(ns, frame), height=h, width=w, distortion_model="plumb_bob", **m,
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    def image(ns, frame, enc, arr):
        data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
        return T["sensor_msgs/msg/Image"](
            header=header(ns, frame), height=h, width=w, encoding=enc, is_bigendian=0,
            step=w * arr.itemsize * (arr.shape[2] if arr.ndim == 3 else 1), data=data)

    t0 = 1_700_000_000 * 10**9
    stamp = lambda f: t0 + round(f * 1e9 / fps)
    msgs = []  # (topic, type, log time, message)
    if ros1:
        col, dep = "/device_0/sensor_1/Color_0", "/device_0/sensor_0/Depth_0"
        ident = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        msgs += [
            (f"{col}/info/camera_info", "sensor_msgs/msg/CameraInfo", t0, info(t0, "")),
            (f"{dep}/info/camera_info", "sensor_msgs/msg/CameraInfo", t0, info(t0, "")),
            (f"{col}/tf/0", "geometry_msgs/msg/Transform", t0, ident),
            (f"{dep}/tf/0", "geometry_msgs/msg/Transform", t0, ident),
            ("/device_0/sensor_0/option/Depth Units/value", "std_msgs/msg/Float32", t0,
             T["std_msgs/msg/Float32"](data=np.float32(0.0001))),
        ]
        for f, (rgb, depth) in enumerate(frames):
            msgs.append((f"{col}/image/data", "sensor_msgs/msg/Image", stamp(f), image(stamp(f), "", "rgb8", rgb)))
            d = stamp(f) + 3_000_000
            msgs.append((f"{dep}/image/data", "sensor_msgs/msg/Image", d, image(d, "", "mono16", depth * 10)))
    else:
        c2b = meta["camera_to_base"]
        # base_link -> camera_link: the translation; camera_link -> optical frame: the rotation.
        TS, TF = T["geometry_msgs/msg/TransformStamped"], T["tf2_msgs/msg/TFMessage"]
        V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        qx, qy, qz, qw = quat_from_matrix([row[:3] for row in c2b])
        tf = TF(transforms=[
            TS(header=header(t0, "base_link"), child_frame_id="camera_link",
               transform=T["geometry_msgs/msg/Transform"](
                   translation=V(x=c2b[0][3], y=c2b[1][3], z=c2b[2][3]), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0))),
            TS(header=header(t0, "camera_link"), child_frame_id="camera_color_optical_frame",
               transform=T["geometry_msgs/msg/Transform"](
                   translation=V(x=0.0, y=0.0, z=0.0), rotation=Q(x=qx, y=qy, z=qz, w=qw))),
        ])
        base = "/camera/camera"
        msgs.append(("/tf_static", "tf2_msgs/msg/TFMessage", t0, tf))
        optical = "camera_color_optical_frame"
        for f, (rgb, depth) in enumerate(frames):
            s = stamp(f)
            msgs.append((f"{base}/color/camera_info", "sensor_msgs/msg/CameraInfo", s, info(s, optical)))
            color = image(s, optical, "yuv422" if kind == "badenc" else "rgb8", rgb)
            msgs.append((f"{base}/color/image_raw", "sensor_msgs/msg/Image", s, color))
            png = io.BytesIO()
            Image.fromarray(rgb).save(png, format="PNG")
            comp = T["sensor_msgs/msg/CompressedImage"](
                header=header(s, optical), format="rgb8; png compressed rgb8",
                data=np.frombuffer(png.getvalue(), dtype=np.uint8))
            msgs.append((f"{base}/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", s, comp))
            d = s + 3_000_000
            msgs.append((f"{base}/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", d,
                         image(d, optical, "16UC1", depth)))
    stray = stamp(len(frames)) + 10 * 10**9
    depth_topic = msgs[-1][0]
    msgs.append((depth_topic, "sensor_msgs/msg/Image", stray, image(stray, "", "16UC1", frames[0][1])))
    msgs.sort(key=lambda m: m[2])

    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(out)
        writer.set_compression(Writer.CompressionFormat.LZ4)
        with writer:
            conns = {}
            for topic, ty, t, msg in msgs:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, ty, typestore=ts)
                writer.write(conns[topic], t, ts.serialize_ros1(msg, ty))
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {}
            for topic, ty, t, msg in msgs:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, ty, typestore=ts)
                writer.write(conns[topic], t, ts.serialize_cdr(msg, ty))
    print(json.dumps({"frames": len(frames), "width": w, "height": h}))


if __name__ == "__main__":
    main()
