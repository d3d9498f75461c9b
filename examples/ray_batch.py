#!/usr/bin/env python3
"""Map marr calls over a folder of scans with Ray tasks: ``python examples/ray_batch.py SCANS OUT``.

For every file in SCANS that marr reads (PLY, PCD, OBJ, STL, OFF, XYZ, depth PNG), one Ray
task reads it, estimates normals (as ``marr normals``: the 5 x 5 pixel window for range
images, 20 nearest for clouds) and curvature (``marr curvature``), and writes into OUT:

- ``NAME_normals.ply``: the geometry with its normals (a range image stays a grid);
- ``NAME.json``: counts and the medians of |H| (1/m) and |K| (1/m^2), no timings.

``OUT/summary.json`` lists every file with its result or its error; a file marr cannot read
is recorded there and the others go on. The results do not depend on how the files are
spread over workers: marr is deterministic, so a serial run (``--serial``) writes the same
bytes. Install: ``pip install ./crates/marr-py ray``.

Running on one machine: ``python examples/ray_batch.py SCANS OUT`` starts a local Ray
instance (``ray.init()``, all cores; ``--num-cpus N`` to limit it).

Running on a cluster of many machines:

1. on the head node: ``ray start --head --port=6379``;
2. on every other node: ``ray start --address=HEAD_IP:6379``;
3. on any node of the cluster (or the head): ``python examples/ray_batch.py SCANS OUT
   --address auto`` (``ray.init(address="auto")`` joins the running cluster instead of
   starting one). A remote client can use ``--address ray://HEAD_IP:10001``.

Each node needs the ``marr`` package installed in the same Python (``pip install
./crates/marr-py`` from a clone, or a wheel built once with ``maturin build --release``,
abi3 for CPython >= 3.9), and SCANS and OUT must be the same path on every node (a shared
file system such as NFS), since the tasks read and write files by path. Each task runs one
scan with the GIL released, using the node's cores through marr's own threads; set
``RAYON_NUM_THREADS`` to share a node's cores between tasks.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List, Optional

import numpy as np

import marr

#: File extensions tried (marr detects the format from the content).
EXTENSIONS = (".ply", ".pcd", ".obj", ".stl", ".off", ".xyz", ".pts", ".png", ".tif", ".tiff")


def scans_in(folder: str) -> List[str]:
    """The files of ``folder`` with an extension marr reads, sorted by name."""
    return sorted(
        os.path.join(folder, f)
        for f in os.listdir(folder)
        if f.lower().endswith(EXTENSIONS) and os.path.isfile(os.path.join(folder, f))
    )


def process(path: str, out: str) -> Dict[str, Any]:
    """One scan: normals and curvature; writes ``NAME_normals.ply`` and ``NAME.json`` into
    ``out`` and returns the JSON's content (or ``{"file", "error"}``)."""
    name = os.path.splitext(os.path.basename(path))[0]
    try:
        g = marr.read(path)
        with_normals = marr.estimate_normals(g)
        marr.write(os.path.join(out, f"{name}_normals.ply"), with_normals, overwrite=True)
        c = marr.curvature(g)
        ok = np.isfinite(c.mean)
        result = {
            "file": os.path.basename(path),
            "kind": g.kind,
            "points": len(g),
            "normals": int(np.isfinite(with_normals.normals).all(axis=1).sum()),
            "curvature_estimator": c.summary["estimator"],
            "curvature_estimated": int(ok.sum()),
            "median_abs_H_per_m": float(np.median(np.abs(c.mean[ok]))) if ok.any() else None,
            "median_abs_K_per_m2": float(np.median(np.abs(c.gaussian[ok]))) if ok.any() else None,
        }
    except (marr.MarrError, ValueError) as e:
        result = {"file": os.path.basename(path), "error": str(e)}
    with open(os.path.join(out, f"{name}.json"), "w") as f:
        json.dump(result, f, indent=2, sort_keys=True)
    return result


def run_serial(scans: str, out: str) -> List[Dict[str, Any]]:
    """Every scan of ``scans`` in this process, one after the other."""
    os.makedirs(out, exist_ok=True)
    results = [process(p, out) for p in scans_in(scans)]
    _write_summary(out, results)
    return results


def run_ray(
    scans: str, out: str, address: Optional[str] = None, num_cpus: Optional[int] = None
) -> List[Dict[str, Any]]:
    """Every scan of ``scans`` as one Ray task each, on a local Ray instance
    (``address=None``, ``num_cpus`` cores) or the cluster at ``address`` (``"auto"``)."""
    import ray

    os.makedirs(out, exist_ok=True)
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=num_cpus, include_dashboard=False)
        else:
            ray.init(address=address)
        started = True
    try:
        task = ray.remote(process)
        results = ray.get([task.remote(p, out) for p in scans_in(scans)])
    finally:
        if started:
            ray.shutdown()
    _write_summary(out, results)
    return results


def _write_summary(out: str, results: List[Dict[str, Any]]) -> None:
    failed = [r["file"] for r in results if "error" in r]
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump({"scans": results, "failed": failed}, f, indent=2, sort_keys=True)


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scans", help="folder of scans")
    p.add_argument("out", help="output folder (created if missing)")
    p.add_argument("--address", help='Ray cluster to join ("auto" for the one this node is in)')
    p.add_argument("--num-cpus", type=int, help="cores of a local Ray instance")
    p.add_argument("--serial", action="store_true", help="no Ray: one file after the other")
    a = p.parse_args(argv)
    if a.serial:
        results = run_serial(a.scans, a.out)
    else:
        results = run_ray(a.scans, a.out, a.address, a.num_cpus)
    failed = sum("error" in r for r in results)
    print(f"{len(results)} scans, {failed} failed; wrote {os.path.join(a.out, 'summary.json')}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
