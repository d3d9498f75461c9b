#!/usr/bin/env python3
"""Python overhead per call on bunny-sized inputs: ``python crates/marr-py/bench/overhead.py``.

For each call, the wall time seen from Python (median of ``--repeat`` runs, arrays in and
out included) is compared with the seconds the Rust pipeline itself reports for the same
work (``seconds`` of its summary: the time inside ``marr::pipelines``, what ``marr
normals/curvature/register --json`` print as ``seconds``). The difference is what the
Python layer costs: argument checks, NumPy -> Rust copies, Rust -> NumPy copies, result
objects. Target: under 5 % of the work.

With ``MARR_CLI`` set to the ``marr`` binary, the same jobs are also timed end to end (read,
work, write) through the command and through Python.

Data: ``$MARR_DATA_DIR`` or ``../shared/data`` (``stanford-bunny/data/bun000.ply``, 40,256
points, and ``bun045.ply``).
"""

import argparse
import os
import pathlib
import statistics
import time

import numpy as np

import marr
from marr import _marr

REPO = pathlib.Path(__file__).resolve().parents[3]


def data(rel):
    root = pathlib.Path(os.environ.get("MARR_DATA_DIR", REPO.parent / "shared" / "data"))
    p = root / rel
    if not p.exists():
        raise SystemExit(f"missing {p} (set MARR_DATA_DIR)")
    return p


def bench(label, call, repeat):
    """Median wall time of ``call()`` and median Rust seconds it returns."""
    walls, rust = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        r = call()
        walls.append(time.perf_counter() - t)
        rust.append(r)
    w, s = statistics.median(walls), statistics.median(rust)
    over = w - s
    print(f"{label:<46} {s * 1e3:10.2f} {w * 1e3:10.2f} {over * 1e3:9.3f} {100 * over / w:7.2f} %")
    return w, s


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=7)
    a = p.parse_args()
    bun000 = marr.read(data("stanford-bunny/data/bun000.ply"))
    bun045 = marr.read(data("stanford-bunny/data/bun045.ply"))
    conf = data("stanford-bunny/data/bun.conf")
    pts = bun000.points
    pts_strided = np.asfortranarray(pts)
    print(f"bun000: {len(bun000)} points ({bun000.kind}); bun045: {len(bun045)} points; repeat {a.repeat}")
    print(f"{'call':<46} {'rust ms':>10} {'python ms':>10} {'over ms':>9} {'overhead':>9}")

    def normals_array(x):
        def call():
            g = marr.Geometry.from_points(np.asarray(x, dtype=np.float64))
            # what marr.estimate_normals(x, k=20) does, keeping the summary's seconds
            out, s = _marr.estimate_normals(g, 20, None, None, False)
            _ = out.normals
            return s["seconds"]
        return call

    # The public call, for its full cost next to the one above (no Rust seconds: same work).
    bench("estimate_normals((N,3) array, k=20)", normals_array(pts), a.repeat)
    bench("estimate_normals(Fortran-order array, k=20)", normals_array(pts_strided), a.repeat)

    def normals_geometry():
        out, s = _marr.estimate_normals(bun000, None, None, None, False)
        _ = out.grid_normals
        return s["seconds"]

    bench("estimate_normals(range image) -> (H,W,3) grid", normals_geometry, a.repeat)

    def curv():
        c, hk, s = _marr.curvature(bun000, None, 15, 20, None)
        _ = marr.Curvature(c, hk, s, bun000.pixel_of_point)
        return s["seconds"]

    bench("curvature(range image, bicubic + 15 smoothing)", curv, a.repeat)

    def icp():
        s, aligned = _marr.register(bun045, bun000, "point-to-plane", None, str(conf), None, None)
        _ = marr.Registration(s, aligned, False).target_from_source
        return s["seconds"]

    bench("register(point-to-plane, init=bun.conf)", icp, a.repeat)

    def global_reg():
        s, aligned = _marr.register_global(bun045, bun000, "point-to-plane", None, None, None)
        _ = marr.Registration(s, aligned, True).target_from_source
        return s["seconds"]

    bench("register(global_init=True)", global_reg, max(3, a.repeat // 2))

    cli = os.environ.get("MARR_CLI")
    if cli:
        # The same jobs end to end (read, work, write) as the command runs them: a process
        # each, so this includes its start-up; marr.read/marr.write in Python.
        import subprocess
        import tempfile

        src = data("stanford-bunny/data/bun045.ply")
        tgt = data("stanford-bunny/data/bun000.ply")
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "n.ply")
            jobs = [
                ("normals bun000 (read, estimate, write PLY)",
                 [cli, "normals", str(tgt), out, "--force"],
                 lambda: marr.write(out, marr.estimate_normals(marr.read(tgt)), overwrite=True)),
                ("register bun045 bun000 --init bun.conf",
                 [cli, "register", str(src), str(tgt), "--init", str(conf), "--json"],
                 lambda: marr.register(src, tgt, init=conf)),
            ]
            print(f"{'end to end':<46} {'CLI ms':>10} {'python ms':>10}")
            for label, argv, call in jobs:
                c, py = [], []
                for _ in range(a.repeat):
                    t = time.perf_counter()
                    subprocess.run(argv, check=True, capture_output=True)
                    c.append(time.perf_counter() - t)
                    t = time.perf_counter()
                    call()
                    py.append(time.perf_counter() - t)
                print(f"{label:<46} {statistics.median(c) * 1e3:10.2f} {statistics.median(py) * 1e3:10.2f}")

    # The cost of the conversions alone, for scale.
    t = time.perf_counter()
    for _ in range(20):
        _ = marr.Geometry.from_points(pts)
    conv_in = (time.perf_counter() - t) / 20
    t = time.perf_counter()
    for _ in range(20):
        _ = bun000.points
    conv_out = (time.perf_counter() - t) / 20
    print(f"(N,3) array -> Geometry: {conv_in * 1e3:.3f} ms; Geometry.points -> array: {conv_out * 1e3:.3f} ms "
          f"({len(pts)} points)")


if __name__ == "__main__":
    main()
