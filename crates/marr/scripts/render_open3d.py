#!/usr/bin/env python3
"""Query views for `marr bench recognize --renderer open3d`, by a renderer that is not marr's.

Open3D's ray caster (`open3d.t.geometry.RaycastingScene`, Embree) renders each mesh through a
pinhole camera in OpenCV's frame (x right, y down, z forward): a uniformly random rotation
(roll included), the bounding sphere spanning a random fraction of the image width at a
random offset from the centre, Gaussian noise added to the range along each ray. Each view is
written as an organised binary PCD in metres (NaN where the ray missed) and its true
sensor_from_model (mesh file coordinates, metres, to the sensor frame) goes to truth.json.

Usage: render_open3d.py JOBS.json OUT_DIR
JOBS.json: {"meshes": [{"name": n, "path": PLY in metres, "views": k}, ...], "seed": s,
            "size": px, "fov_deg": f, "noise_m": sigma, "span": [lo, hi], "min_pixels": m}
Needs: pip install open3d numpy scipy (Debian: apt-get install libusb-1.0-0 for open3d's
import).
"""
import json
import os
import sys

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation


def write_pcd(path, points, width, height):
    header = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {width * height}\nDATA binary\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(points.astype("<f4").tobytes())


def render(vertices, triangles, pose, size, focal, noise, rng):
    """Points (size*size, 3) of the mesh at `pose` (4x4), NaN for misses; valid count."""
    v = vertices @ pose[:3, :3].T + pose[:3, 3]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32))
    )
    u, w = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    d = np.stack([(u - size / 2) / focal, (w - size / 2) / focal, np.ones_like(u)], -1)
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = np.concatenate([np.zeros_like(d), d], 1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    hit = np.isfinite(t)
    t = t + rng.normal(0.0, noise, t.shape)
    p = d * t[:, None]
    p[~hit] = np.nan
    return p, int(hit.sum())


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: render_open3d.py JOBS.json OUT_DIR")
    jobs = json.load(open(sys.argv[1]))
    out = sys.argv[2]
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(jobs.get("seed", 7))
    size = int(jobs.get("size", 320))
    fov = float(jobs.get("fov_deg", 45.0))
    noise = float(jobs.get("noise_m", 0.2e-3))
    lo, hi = jobs.get("span", [0.45, 0.85])
    min_pixels = int(jobs.get("min_pixels", 500))
    focal = (size / 2) / np.tan(np.radians(fov / 2))
    truth = []
    for m in jobs["meshes"]:
        mesh = o3d.io.read_triangle_mesh(m["path"])
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.triangles)
        if len(v) == 0 or len(f) == 0:
            sys.exit(f"{m['path']}: no triangles")
        c = (v.min(0) + v.max(0)) / 2
        radius = np.linalg.norm(v - c, axis=1).max()
        made, tries = 0, 0
        while made < m["views"] and tries < 20 * m["views"]:
            tries += 1
            rot = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
            span = rng.uniform(lo, hi)
            dist = 2 * focal * radius / (span * size)
            off = rng.uniform(-0.1, 0.1, 2) * dist
            pose = np.eye(4)
            pose[:3, :3] = rot
            pose[:3, 3] = np.array([off[0], off[1], dist]) - rot @ c
            p, n = render(v, f, pose, size, focal, noise, rng)
            if n < min_pixels:
                continue
            name = f"{m['name']}_{made}.pcd"
            write_pcd(os.path.join(out, name), p, size, size)
            truth.append(
                {"file": name, "object": m["name"], "sensor_from_model": pose.tolist(), "pixels": n}
            )
            made += 1
    json.dump(
        {"renderer": f"open3d {o3d.__version__} RaycastingScene", "focal_px": focal,
         "views": truth},
        open(os.path.join(out, "truth.json"), "w"),
        indent=1,
    )


if __name__ == "__main__":
    main()
