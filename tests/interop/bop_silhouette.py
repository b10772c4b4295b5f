"""An independent check of an episode folder's pixel convention, from BOP's files alone.

Usage: bop_silhouette.py EPISODE MESH.obj

Reads `scene_camera.json` (cam_K), `scene_gt.json` (cam_R_m2c, cam_t_m2c in mm) and
`mask_visib/`, and projects the vertices of MESH (a convex OBJ, metres, in the object's frame)
with numpy as OpenCV does: u = fx·x/z + cx, pixel (i, j) centred on (i, j). For a convex
object the silhouette is the convex hull of the projected vertices. Prints JSON: per frame,
the mask's pixels and how many of them lie outside that silhouette with integer pixel centres
(`outside`) and with centres at integer + ½ (`outside_half`). A mask can be smaller than the
silhouette (a hand in front of the object), never larger.
"""

import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def vertices(path):
    vs = [line.split()[1:4] for line in Path(path).read_text().splitlines() if line.startswith("v ")]
    return np.array(vs, dtype=np.float64)


def cross(o, a, b):
    """The z of (a − o) × (b − o): positive when o → a → b turns counter-clockwise."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def hull(points):
    """Andrew's monotone chain: the convex hull, counter-clockwise."""
    pts = sorted(map(tuple, points))

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(reversed(pts)))


def outside(h, xy):
    """How many of the points `xy` (N×2) lie outside the convex polygon `h` (1e-6 px slack)."""
    inside = np.ones(len(xy), dtype=bool)
    for a, b in zip(h, np.roll(h, -1, axis=0)):
        e = b - a
        inside &= e[0] * (xy[:, 1] - a[1]) - e[1] * (xy[:, 0] - a[0]) >= -1e-6 * np.hypot(*e)
    return int((~inside).sum())


def main():
    episode, mesh = Path(sys.argv[1]), vertices(sys.argv[2])
    cams = json.loads((episode / "scene_camera.json").read_text())
    gts = json.loads((episode / "scene_gt.json").read_text())
    frames = []
    for key in sorted(cams, key=int):
        k = np.array(cams[key]["cam_K"], dtype=np.float64).reshape(3, 3)
        gt = gts[key][0]
        r = np.array(gt["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
        t = np.array(gt["cam_t_m2c"], dtype=np.float64) / 1000.0
        x = mesh @ r.T + t
        uv = (x @ k.T)[:, :2] / x[:, 2:3]
        mask = np.array(Image.open(episode / "mask_visib" / f"{int(key):06d}_000000.png")) > 0
        ys, xs = np.nonzero(mask)
        centres = np.stack([xs, ys], axis=1).astype(np.float64)
        h = hull(uv)
        frames.append(
            {
                "frame": int(key),
                "mask": int(mask.sum()),
                "outside": outside(h, centres),
                "outside_half": outside(h, centres + 0.5),
            }
        )
    print(json.dumps({"frames": frames}))


if __name__ == "__main__":
    main()
