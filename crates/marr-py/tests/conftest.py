"""Shared fixtures of marr's Python tests, mirroring `marr-testkit`.

- Real data comes from ``$MARR_DATA_DIR`` or ``../shared/data`` beside the repository. A
  missing file skips the test with a loud ``SKIP:`` reason, or fails it when
  ``MARR_REQUIRE_DATA=1`` (which CI sets).
- The ``marr`` command, for the tests that compare the package with the CLI, is
  ``$MARR_CLI``, else ``target/{release,debug}/marr`` under ``$CARGO_TARGET_DIR`` or the
  repository's ``target``, else ``marr`` on the PATH; missing, those tests skip (fail under
  ``MARR_REQUIRE_DATA=1``).
"""

import json
import os
import pathlib
import shutil
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]


def _required() -> bool:
    return os.environ.get("MARR_REQUIRE_DATA") == "1"


def data_root() -> pathlib.Path:
    d = os.environ.get("MARR_DATA_DIR")
    if d:
        return pathlib.Path(d)
    return REPO.parent / "shared" / "data"


def data_path(rel: str) -> pathlib.Path:
    """The path of a shared dataset file, e.g. ``data_path("pcl-test/bun0.pcd")``."""
    p = data_root() / rel
    if p.exists():
        return p
    msg = f"test data not found: {p} (set MARR_DATA_DIR or check ../shared/data)"
    if _required():
        pytest.fail(f"required {msg} (MARR_REQUIRE_DATA=1)")
    pytest.skip(f"SKIP: {msg}")


def _find_cli():
    env = os.environ.get("MARR_CLI")
    if env:
        return env
    targets = [pathlib.Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    targets.append(REPO / "target")
    for t in targets:
        for profile in ("release", "debug"):
            p = t / profile / "marr"
            if p.is_file() and os.access(p, os.X_OK):
                return str(p)
    return shutil.which("marr")


@pytest.fixture(scope="session")
def cli():
    """Runs the ``marr`` command; ``cli(*args)`` returns its stdout, ``cli.json(*args)``
    the parsed ``--json`` output."""
    exe = _find_cli()
    if exe is None:
        msg = "the marr command was not found (set MARR_CLI or build it: cargo build -p marr-cli)"
        if _required():
            pytest.fail(f"{msg} (MARR_REQUIRE_DATA=1)")
        pytest.skip(f"SKIP: {msg}")

    class Cli:
        path = exe

        def __call__(self, *args):
            r = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
            if r.returncode != 0:
                raise AssertionError(f"marr {' '.join(map(str, args))} failed ({r.returncode}): {r.stderr}")
            return r.stdout

        def json(self, *args):
            return json.loads(self(*args, "--json"))

    return Cli()


@pytest.fixture()
def bunny():
    """The Stanford bunny scans folder."""
    return data_path("stanford-bunny/data")
