"""examples/ray_batch.py on a local Ray cluster (2 CPUs) gives the serial run's results,
byte for byte."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import REPO, data_path

SCRIPT = REPO / "examples" / "ray_batch.py"


def test_ray_batch_matches_the_serial_run(tmp_path):
    try:
        import ray  # noqa: F401
    except ImportError:
        if os.environ.get("MARR_REQUIRE_DATA") == "1":
            pytest.fail("ray is not installed (pip install ray; MARR_REQUIRE_DATA=1)")
        pytest.skip("SKIP: ray is not installed (pip install ray)")
    scans = tmp_path / "scans"
    scans.mkdir()
    for name in ("bun000.ply", "bun045.ply", "bun090.ply"):
        shutil.copy(data_path(f"stanford-bunny/data/{name}"), scans / name)
    shutil.copy(data_path("pcl-test/bun0.pcd"), scans / "bun0.pcd")
    # An unreadable file is recorded, the others go on.
    (scans / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 9\nend_header\n")

    def run(out, *flags):
        r = subprocess.run(
            [sys.executable, str(SCRIPT), str(scans), str(out), *flags],
            capture_output=True, text=True, timeout=600,
        )
        # 1 = some scan failed (broken.ply), which is expected here.
        assert r.returncode == 1, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
        return json.loads((out / "summary.json").read_text())

    parallel = run(tmp_path / "ray", "--num-cpus", "2")
    serial = run(tmp_path / "serial", "--serial")
    assert parallel == serial
    assert parallel["failed"] == ["broken.ply"]
    assert [s["file"] for s in parallel["scans"]] == ["broken.ply", "bun0.pcd", "bun000.ply", "bun045.ply", "bun090.ply"]
    ok = [s for s in parallel["scans"] if "error" not in s]
    assert all(s["normals"] > 0.9 * s["points"] for s in ok), ok
    bun0 = next(s for s in ok if s["file"] == "bun0.pcd")
    assert bun0["points"] == 397 and bun0["kind"] == "cloud"
    files = sorted(os.listdir(tmp_path / "ray"))
    assert files == sorted(os.listdir(tmp_path / "serial"))
    assert "bun000_normals.ply" in files
    for f in files:
        assert (tmp_path / "ray" / f).read_bytes() == (tmp_path / "serial" / f).read_bytes(), f
