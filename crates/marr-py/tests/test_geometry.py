"""Reading, writing and array conversion against `marr info` and the files' own counts."""

import numpy as np
import pytest

import marr
from conftest import data_path


def test_bunny_range_grid_reads_as_a_range_image_like_marr_info(cli):
    path = data_path("stanford-bunny/data/bun000.ply")
    g = marr.read(path)
    info = cli.json("info", path)
    assert g.kind == "range_image" == info["kind"]
    h, w = g.grid.shape[:2]
    assert (w, h) == (info["width"], info["height"])
    # Every valid pixel is a point, every other pixel NaN.
    valid = g.valid
    assert valid.shape == (h, w)
    assert int(valid.sum()) == len(g) == info["points"] == g.points.shape[0]
    assert np.isnan(g.grid[~valid]).all() and np.isfinite(g.grid[valid]).all()
    np.testing.assert_array_equal(g.grid[valid], g.points)
    np.testing.assert_array_equal(g.pixel_of_point, np.flatnonzero(valid.reshape(-1)))
    # Bounding box as `marr info` prints it (metres), to 1e-12 m.
    bb = info["bounding_box"]
    np.testing.assert_allclose(g.points.min(axis=0), bb["min"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.points.max(axis=0), bb["max"], rtol=0, atol=1e-12)
    assert "Scanner" in g.sensor
    assert g.world_from_sensor.shape == (4, 4)


def test_pcl_bun0_cloud_has_397_points_and_pcl_plane():
    g = marr.read(data_path("pcl-test/bun0.pcd"))
    assert g.kind == "cloud"
    assert g.points.shape == (397, 3) and g.points.dtype == np.float64
    # PCL's test_normal_estimation: the PCA plane over all points of bun0 has
    # |n| = (0.035592, 0.369596, 0.928511) (STYLE.md 10), to 1e-4.
    c = g.points - g.points.mean(axis=0)
    n = np.linalg.eigh(c.T @ c)[1][:, 0]
    np.testing.assert_allclose(np.abs(n), [0.035592, 0.369596, 0.928511], atol=1e-4)


def test_write_then_read_round_trips_points_normals_colours_and_faces(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(100, 3))
    nrm = rng.normal(size=(100, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    col = rng.integers(0, 256, size=(100, 3), dtype=np.uint8)
    g = marr.Geometry.from_points(pts, normals=nrm, colors=col)
    marr.write(tmp_path / "c.ply", g)
    back = marr.read(tmp_path / "c.ply")
    # PLY positions are written as double when float would move them (marr-io).
    np.testing.assert_allclose(back.points, pts, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back.normals, nrm, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(back.colors, col)
    # Nothing is overwritten without asking.
    with pytest.raises(marr.MarrIOError) as e:
        marr.write(tmp_path / "c.ply", g)
    assert "c.ply" in str(e.value)
    marr.write(tmp_path / "c.ply", g, overwrite=True)

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    m = marr.Geometry.from_mesh(v, f)
    marr.write(tmp_path / "t.off", m)
    mb = marr.read(tmp_path / "t.off")
    assert mb.kind == "mesh"
    np.testing.assert_array_equal(mb.faces, f)
    np.testing.assert_allclose(mb.points, v, atol=1e-6)


def test_unit_converts_to_metres(tmp_path):
    pts = np.array([[1000.0, 0, 0], [0, 2000, 0], [0, 0, 3000]])
    marr.write(tmp_path / "mm.xyz", marr.Geometry.from_points(pts), encoding="ascii")
    np.testing.assert_allclose(marr.read(tmp_path / "mm.xyz", unit="mm").points, pts / 1000, atol=1e-12)
    with pytest.raises(ValueError, match="unit"):
        marr.read(tmp_path / "mm.xyz", unit="furlong")


def test_non_contiguous_and_integer_arrays_give_the_same_normals():
    g = marr.read(data_path("pcl-test/bun0.pcd"))
    pts = g.points
    expected = marr.estimate_normals(pts, k=10)
    fortran = np.asfortranarray(pts)
    strided = np.zeros((pts.shape[0], 6))
    strided[:, ::2] = pts
    assert not strided[:, ::2].flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(marr.estimate_normals(fortran, k=10), expected)
    np.testing.assert_array_equal(marr.estimate_normals(strided[:, ::2], k=10), expected)
    np.testing.assert_array_equal(marr.estimate_normals(pts.astype(np.float32).astype(np.float64), k=10),
                                  marr.estimate_normals(pts.astype(np.float32), k=10))
    ints = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0], [2, 2, 0]])
    n = marr.estimate_normals(ints, k=5)
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0, atol=1e-12)


def test_bad_input_raises_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        marr.estimate_normals(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="dtype"):
        marr.estimate_normals(np.array([["a", "b", "c"]]))
    with pytest.raises(ValueError, match="dtype"):
        marr.estimate_normals(np.zeros((10, 3), dtype=complex))
    with pytest.raises(ValueError, match="init must be a \\(4, 4\\)"):
        marr.register(np.zeros((10, 3)), np.zeros((10, 3)), init=np.eye(3))
    with pytest.raises(ValueError, match="method"):
        marr.register(np.zeros((10, 3)), np.zeros((10, 3)), method="point-to-nowhere")
    with pytest.raises(ValueError, match="not orthonormal"):
        marr.register(np.zeros((10, 3)), np.zeros((10, 3)), init=2 * np.eye(4))
    missing = tmp_path / "nothing.ply"
    with pytest.raises(marr.MarrIOError) as e:
        marr.read(missing)
    assert isinstance(e.value, OSError) and isinstance(e.value, marr.MarrError)
    assert "nothing.ply" in str(e.value)
    (tmp_path / "junk.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    with pytest.raises(marr.MarrIOError, match="junk.ply"):
        marr.read(tmp_path / "junk.ply")
    # A library error (two points cannot span a tangent plane) is a MarrError with Rust's message.
    with pytest.raises(marr.MarrError) as e:
        marr.curvature(np.array([[0.0, 0, 0], [1, 0, 0]]))
    assert str(e.value)
    with pytest.raises(ValueError, match="range image"):
        marr.segment(np.zeros((10, 3)))
