#!/usr/bin/env python3
"""The paper's model-free tracker in Open3D beside `psi perceive track`, on the same episodes.

Usage: open3d_track_bench.py PSI EPISODE_DIR [EPISODE_DIR ...] [--json OUT]

Not part of CI (open3d is a 400 MB wheel): `pip install open3d numpy pillow` in a venv, then
generate episodes with `psi demo generate --task pour --episodes 3 --out eps` and run this on
`eps/*`. For each episode it runs, in turn and timed in the same process run:

* `psi perceive track EPISODE --method icp` with the command's defaults (the paper's 5×5
  erosion, 500-point floor, no point cap), wall time of the whole command;
* the paper's pipeline in Open3D (appendix, "ICP implementation", and §4 "Implementation
  details"): erode the mask 5×5, unproject, `remove_statistical_outlier(30, 2.0)`, skip frames
  under 500 points, Generalized ICP between consecutive frames at 8 cm then 2 cm, a step moving
  the centre more than 2 cm or turning more than 0.2 rad replaced by the previous step, then a
  pose graph with edges 32 and 64 frames apart and Open3D's default global optimisation.

Both are scored as `psi perceive eval` scores (`psi_perceive::accuracy`): the centre error
‖P_t u − G_t G_0⁻¹ u‖ per frame against the ground truth in `scene_gt.json`, u being psi's
frame-0 centre for both, then the median over frames. It prints one line per episode and the
medians over episodes: seconds, frames per second, centre error, and the speed ratio.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import open3d as o3d
from PIL import Image


def load_episode(folder: Path):
    cams = json.loads((folder / "scene_camera.json").read_text())
    gts = json.loads((folder / "scene_gt.json").read_text())
    frames = sorted(int(k) for k in cams)
    k = np.array(cams[str(frames[0])]["cam_K"], dtype=float).reshape(3, 3)
    scale = float(cams[str(frames[0])].get("depth_scale", 1.0))
    truth = []
    for f in frames:
        g = gts[str(f)][0]
        t = np.eye(4)
        t[:3, :3] = np.array(g["cam_R_m2c"], dtype=float).reshape(3, 3)
        t[:3, 3] = np.array(g["cam_t_m2c"], dtype=float) / 1000.0
        truth.append(t)
    return frames, k, scale, truth


def erode(mask: np.ndarray, radius: int) -> np.ndarray:
    """A (2r+1)×(2r+1) square erosion (OpenCV's `erode` with a rectangular kernel)."""
    out = mask.copy()
    h, w = mask.shape
    padded = np.zeros((h + 2 * radius, w + 2 * radius), dtype=bool)
    padded[radius : radius + h, radius : radius + w] = mask
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            out &= padded[radius + dy : radius + dy + h, radius + dx : radius + dx + w]
    return out


def object_cloud(folder: Path, frame: int, k: np.ndarray, scale: float):
    depth = np.asarray(Image.open(folder / "depth" / f"{frame:06d}.png"), dtype=np.float64)
    mask = np.asarray(Image.open(folder / "mask_visib" / f"{frame:06d}_000000.png")) > 0
    mask = erode(mask, 2) & (depth > 0)
    v, u = np.nonzero(mask)
    z = depth[v, u] * scale / 1000.0
    x = (u - k[0, 2]) * z / k[0, 0]
    y = (v - k[1, 2]) * z / k[1, 1]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.stack([x, y, z], axis=1)))
    cloud, _ = cloud.remove_statistical_outlier(nb_neighbors=30, std_ratio=2.0)
    return cloud


def gicp(source, target, init):
    est = o3d.pipelines.registration.TransformationEstimationForGeneralizedICP()
    t = init
    for distance in (0.08, 0.02):
        t = o3d.pipelines.registration.registration_generalized_icp(
            source, target, distance, t, est
        ).transformation
    return t


def open3d_track(folder: Path, u0: np.ndarray):
    """Poses P_i (frame 0 → frame i, camera frame) of the paper's Open3D pipeline."""
    frames, k, scale, _ = load_episode(folder)
    clouds = {}
    poses = {}
    previous = None  # (frame, cloud)
    last_step = np.eye(4)
    for f in frames:
        cloud = object_cloud(folder, f, k, scale)
        if len(cloud.points) < 500:
            continue
        clouds[f] = cloud
        if previous is None:
            poses[f] = np.eye(4)
        else:
            step = gicp(previous[1], cloud, np.eye(4))
            centre = poses[previous[0]][:3, :3] @ u0 + poses[previous[0]][:3, 3]
            moved = step[:3, :3] @ centre + step[:3, 3] - centre
            angle = np.arccos(np.clip((np.trace(step[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
            if np.linalg.norm(moved) > 0.02 or angle > 0.2:
                step = last_step
            last_step = step
            poses[f] = step @ poses[previous[0]]
        previous = (f, cloud)
    # The pose graph: odometry edges, and edges 32 and 64 frames apart (the paper's), with
    # Open3D's defaults otherwise.
    tracked = sorted(poses)
    index = {f: i for i, f in enumerate(tracked)}
    graph = o3d.pipelines.registration.PoseGraph()
    for f in tracked:
        graph.nodes.append(o3d.pipelines.registration.PoseGraphNode(np.linalg.inv(poses[f])))
    for a, b in zip(tracked, tracked[1:]):
        rel = poses[b] @ np.linalg.inv(poses[a])
        info = o3d.pipelines.registration.get_information_matrix_from_point_clouds(
            clouds[a], clouds[b], 0.02, rel
        )
        graph.edges.append(
            o3d.pipelines.registration.PoseGraphEdge(index[a], index[b], rel, info, uncertain=False)
        )
    for gap in (32, 64):
        for a in tracked:
            b = a + gap
            if b not in poses:
                continue
            rel = gicp(clouds[a], clouds[b], poses[b] @ np.linalg.inv(poses[a]))
            info = o3d.pipelines.registration.get_information_matrix_from_point_clouds(
                clouds[a], clouds[b], 0.02, rel
            )
            graph.edges.append(
                o3d.pipelines.registration.PoseGraphEdge(index[a], index[b], rel, info, uncertain=True)
            )
    o3d.pipelines.registration.global_optimization(
        graph,
        o3d.pipelines.registration.GlobalOptimizationLevenbergMarquardt(),
        o3d.pipelines.registration.GlobalOptimizationConvergenceCriteria(),
        o3d.pipelines.registration.GlobalOptimizationOption(
            max_correspondence_distance=0.02, edge_prune_threshold=0.25, reference_node=0
        ),
    )
    return {f: np.linalg.inv(np.asarray(graph.nodes[index[f]].pose)) for f in tracked}


def psi_track(psi: str, folder: Path, out: Path):
    started = time.perf_counter()
    subprocess.run(
        [psi, "perceive", "track", str(folder), "--method", "icp", "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    seconds = time.perf_counter() - started
    fps = json.loads((folder / "psi.json").read_text()).get("fps", 30.0)
    centres = {}
    for line in out.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        t, x, y, z = (float(v) for v in line.split()[:4])
        centres[round(t * fps)] = np.array([x, y, z])
    return seconds, centres


def centre_errors(centres: dict, truth: list, u0: np.ndarray) -> np.ndarray:
    g0_inv = np.linalg.inv(truth[0])
    errors = []
    for f, c in centres.items():
        want = (truth[f] @ g0_inv @ np.append(u0, 1.0))[:3]
        errors.append(np.linalg.norm(c - want))
    return np.array(errors)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("psi", help="the psi binary")
    parser.add_argument("episodes", nargs="+", type=Path)
    parser.add_argument("--json", type=Path, help="write every episode's figures here")
    args = parser.parse_args()
    rows = []
    scratch = tempfile.TemporaryDirectory(prefix="psi-open3d-bench-")
    for folder in args.episodes:
        frames, _, _, truth = load_episode(folder)
        tum = Path(scratch.name) / f"{folder.name}.tum"
        psi_s, psi_centres = psi_track(args.psi, folder, tum)
        u0 = psi_centres[min(psi_centres)]
        started = time.perf_counter()
        cpu = time.process_time()
        poses = open3d_track(folder, u0)
        o3d_s = time.perf_counter() - started
        o3d_cpu = time.process_time() - cpu
        o3d_centres = {f: p[:3, :3] @ u0 + p[:3, 3] for f, p in poses.items()}
        row = {
            "episode": folder.name,
            "frames": len(frames),
            "psi_s": psi_s,
            "open3d_s": o3d_s,
            "open3d_cpu_s": o3d_cpu,
            "psi_centre_mm": float(np.median(centre_errors(psi_centres, truth, u0)) * 1e3),
            "open3d_centre_mm": float(np.median(centre_errors(o3d_centres, truth, u0)) * 1e3),
            "psi_frames_tracked": len(psi_centres),
            "open3d_frames_tracked": len(o3d_centres),
        }
        row["speedup"] = o3d_s / psi_s
        rows.append(row)
        print(
            f"{row['episode']:>18}  {row['frames']:>4} frames  psi {psi_s:6.2f} s "
            f"{row['psi_centre_mm']:6.2f} mm   open3d {o3d_s:6.2f} s ({o3d_cpu:6.2f} CPU s) "
            f"{row['open3d_centre_mm']:6.2f} mm   {row['speedup']:5.2f}×",
            flush=True,
        )
    med = lambda key: float(np.median([r[key] for r in rows]))
    print(
        f"median over {len(rows)} episodes: psi {med('psi_s'):.2f} s, {med('psi_centre_mm'):.2f} mm; "
        f"open3d {med('open3d_s'):.2f} s, {med('open3d_centre_mm'):.2f} mm; "
        f"speed-up {med('speedup'):.2f}×, error ratio "
        f"{med('psi_centre_mm') / max(med('open3d_centre_mm'), 1e-9):.2f}"
    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
