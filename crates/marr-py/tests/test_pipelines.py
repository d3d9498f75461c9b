"""Each pipeline against the `marr` command on the same input (same pose to 1e-9, same
labels) and against analytic or recorded ground truth."""

import json
import math

import numpy as np
import pytest

import marr
from conftest import data_path


def _angle_deg(m):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(m[:3, :3]) - 1.0) / 2.0))))


def _conf_pose(conf, name):
    """world_from_scan of a Stanford .conf line (tx ty tz qx qy qz qw): p_world =
    R(q)^T p_scan + t, the Stanford convention marr-io's conf reader documents."""
    for line in open(conf):
        t = line.split()
        if t[:2] == ["bmesh", name]:
            tx, ty, tz, qx, qy, qz, qw = map(float, t[2:9])
            r = np.array([
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ])
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = r.T, [tx, ty, tz]
            return m
    raise KeyError(name)


def test_normals_equal_marr_normals_on_bun000(cli, bunny, tmp_path):
    path = bunny / "bun000.ply"
    for flags, kwargs in [([], {}), (["--k", "20"], {"k": 20})]:
        out = tmp_path / f"n{len(flags)}.ply"
        cli("normals", path, out, *flags)
        g = marr.estimate_normals(marr.read(path), **kwargs)
        ref = marr.read(out)
        assert ref.kind == g.kind == "range_image"
        ok = np.isfinite(g.normals).all(axis=1)
        assert ok.sum() > 0.95 * len(g), f"{ok.sum()} of {len(g)} pixels got a normal"
        np.testing.assert_array_equal(np.isfinite(ref.normals).all(axis=1), ok)
        # The file stores normals as float32: equal to its rounding (6e-8 relative).
        np.testing.assert_allclose(ref.normals[ok], g.normals[ok], rtol=0, atol=1e-7)


def test_normals_of_a_plane_are_its_normal():
    # Points of the plane z = 0.2 x - 0.1 y + 1 on a jittered grid: the unit normal is
    # (-0.2, 0.1, 1) / |.|, exact up to rounding for noise-free points (to 1e-9).
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.5, 0.5, size=(2000, 2))
    pts = np.column_stack([xy, 0.2 * xy[:, 0] - 0.1 * xy[:, 1] + 1.0])
    n = marr.estimate_normals(pts, k=12, viewpoint=(0.0, 0.0, 10.0))
    truth = np.array([-0.2, 0.1, 1.0]) / math.sqrt(1.05)
    np.testing.assert_allclose(n, np.broadcast_to(truth, n.shape), rtol=0, atol=1e-9)


def test_curvature_of_a_sphere_is_one_over_r_squared():
    # An orthographic (H, W, 3) grid of the front of a sphere of radius r = 0.1 m, 1 mm
    # pixels, no noise: K = 1/r^2 = 100 1/m^2, |H| = 1/r. The bicubic 5 x 5 fit with 15
    # smoothing iterations is within 2 % away from the rim (the first 70 % of the radius).
    r, step = 0.1, 0.001
    u = np.arange(-0.095, 0.0951, step)
    x, y = np.meshgrid(u, u)
    rho2 = x ** 2 + y ** 2
    z = 1.0 - np.sqrt(np.clip(r * r - rho2, 0, None))
    grid = np.stack([x, y, z], axis=-1)
    grid[rho2 >= (0.95 * r) ** 2] = np.nan
    c = marr.curvature(grid)
    assert c.summary["estimator"] == "bicubic"
    inner = rho2.reshape(-1)[c.pixel_of_point] < (0.7 * r) ** 2
    k = np.median(c.gaussian[inner])
    h = np.median(np.abs(c.mean[inner]))
    assert abs(k - 1 / r ** 2) < 0.02 / r ** 2, f"median K {k} 1/m^2, sphere {1 / r ** 2}"
    assert abs(h - 1 / r) < 0.02 / r, f"median |H| {h} 1/m, sphere {1 / r}"
    assert c.hk.shape == x.shape
    classes = np.array(marr.HK_CLASSES)[c.hk.reshape(-1)[c.pixel_of_point][inner]]
    frac = np.mean((classes == "pit") | (classes == "peak"))
    assert frac > 0.98, f"{frac:.3f} of the inner sphere classed peak or pit"
    # The codes count as the summary of `marr curvature --json` counts the classes.
    counts = {name: n for name, n in c.summary["hk_counts"]}
    for code, name in enumerate(marr.HK_CLASSES):
        if name in counts:
            assert int(np.sum(c.hk == code)) == counts[name], name


def test_curvature_equals_marr_curvature(cli, tmp_path):
    path = data_path("pcl-test/bun0.pcd")
    out = tmp_path / "curv.ply"
    cli("curvature", path, out, "--no-pictures")
    ref = marr.read(out)
    c = marr.curvature(path)
    for name, mine in [("k1", c.k1), ("k2", c.k2), ("H", c.mean), ("K", c.gaussian)]:
        theirs = ref.scalars[name]
        ok = np.isfinite(mine)
        np.testing.assert_array_equal(np.isfinite(theirs), ok)
        # Stored as float32 in the PLY: equal to its rounding.
        np.testing.assert_allclose(theirs[ok], mine[ok], rtol=1e-6, atol=1e-9, err_msg=name)


def test_global_registration_equals_marr_register_global(cli, bunny):
    src, tgt = bunny / "bun045.ply", bunny / "bun000.ply"
    ref = cli.json("register", src, tgt, "--global")
    r = marr.register(marr.read(src), marr.read(tgt), global_init=True)
    np.testing.assert_allclose(r.target_from_source, np.array(ref["target_from_source"]), rtol=0, atol=1e-9)
    assert r.stop_reason == ref["icp_stop_reason"]
    assert r.rmse == pytest.approx(ref["icp_rmse_m"], abs=1e-12)
    assert r.fitness == pytest.approx(ref["icp_inlier_fraction"], abs=1e-12)
    # bun.conf: bun045 is turned 34.28 degrees relative to bun000 (the CLI test's bound).
    assert abs(_angle_deg(r.target_from_source) - 34.28) < 0.5
    truth = np.linalg.inv(_conf_pose(bunny / "bun.conf", "bun000.ply")) @ _conf_pose(bunny / "bun.conf", "bun045.ply")
    d = np.linalg.norm(r.target_from_source[:3, 3] - truth[:3, 3])
    assert d < 0.002, f"{d * 1e3:.2f} mm from bun.conf"
    assert r.failure is None


def test_icp_from_bun_conf_equals_marr_register_init(cli, bunny):
    src, tgt, conf = bunny / "bun045.ply", bunny / "bun000.ply", bunny / "bun.conf"
    ref = cli.json("register", src, tgt, "--init", conf)
    r = marr.register(src, tgt, init=conf)
    np.testing.assert_allclose(r.target_from_source, np.array(ref["target_from_source"]), rtol=0, atol=1e-9)
    assert r.stop_reason == ref["stop_reason"] == "converged"
    assert r.iterations == ref["iterations"]
    # The same start as an array gives the same answer (the conf's 6 digits round-trip
    # exactly through the quaternion: equal to 1e-9 as well).
    init = np.linalg.inv(_conf_pose(conf, "bun000.ply")) @ _conf_pose(conf, "bun045.ply")
    r2 = marr.register(marr.read(src), marr.read(tgt), init=init)
    np.testing.assert_allclose(r2.target_from_source, r.target_from_source, rtol=0, atol=1e-9)
    # point-to-point on clouds given as arrays.
    ref = cli.json("register", src, tgt, "--init", conf, "--method", "point-to-point")
    r3 = marr.register(src, tgt, init=conf, method="point-to-point")
    np.testing.assert_allclose(r3.target_from_source, np.array(ref["target_from_source"]), rtol=0, atol=1e-9)


def test_far_apart_clouds_are_a_failure_not_an_exception(bunny):
    src, tgt = marr.read(bunny / "bun045.ply"), marr.read(bunny / "bun000.ply")
    far = np.eye(4)
    far[0, 3] = 5.0
    r = marr.register(src, tgt, init=far)
    assert r.stop_reason == "too-few-correspondences" and r.failure, r.summary


def test_merge_equals_marr_merge(cli, bunny, tmp_path):
    views = [bunny / "bun000.ply", bunny / "bun045.ply"]
    ref = cli.json("merge", *views, "--poses", bunny / "bun.conf", "--out", tmp_path / "m.ply")
    m = marr.merge([marr.read(v) for v in views], poses=bunny / "bun.conf")
    assert len(m.world_from_view) == 2
    for mine, theirs in zip(m.world_from_view, ref["views"]):
        np.testing.assert_allclose(mine, np.array(theirs["world_from_view"]), rtol=0, atol=1e-9)
    assert len(m.model) == ref["model_points"] == m.summary["model_points"]
    # The model is what `marr merge` wrote (its PLY stores float32 positions).
    written = marr.read(tmp_path / "m.ply")
    np.testing.assert_allclose(written.points, m.model.points, rtol=0, atol=1e-7)


def _scan_file(tmp_path, cli, name="block-holes"):
    """A simulated ABW-like scan written by `marr scan` (seed 3)."""
    out = tmp_path / "scan.pcd"
    cli("scan", name, "--noise", "abw", "--seed", "3", "--sensor", "ortho", "--size", "160x120",
        "--pose", "30,50,0.5", "--out", out)
    return out


def test_scan_equals_marr_scan(cli, tmp_path):
    out = _scan_file(tmp_path, cli)
    s = marr.scan("block-holes", noise="abw", seed=3, sensor="ortho", size=(160, 120), view=(30, 50, 0.5))
    ref = marr.read(out)
    assert s.image.grid.shape == ref.grid.shape == (120, 160, 3)
    np.testing.assert_array_equal(s.image.valid, ref.valid)
    # PCD stores positions as float32 when that moves none by more than its tolerance.
    np.testing.assert_allclose(ref.points, s.image.points, rtol=0, atol=1e-6)
    assert s.labels.shape == (120, 160) and s.labels.dtype == np.uint16
    assert s.summary["valid"] == int(s.image.valid.sum()) > 1000
    # Every pixel with a return sees a labelled surface of the part.
    assert (s.labels[s.image.valid] > 0).all()


def test_segment_equals_marr_segment(cli, tmp_path):
    scan = _scan_file(tmp_path, cli)
    out = tmp_path / "seg"
    ref = cli.json("segment", scan, "--out", out)
    seg = marr.segment(marr.read(scan))
    assert seg.tau == pytest.approx(ref["tau_used_m"], abs=1e-15)
    img = seg.image
    labels = seg.labels
    assert labels.shape == img.valid.shape and labels.dtype == np.int32
    # segments.ply holds the labelled pixels row-major with their labels: the same labels.
    written = marr.read(out / "segments.ply")
    keep = (labels != 0) & img.valid
    np.testing.assert_array_equal(written.labels, labels[keep])
    np.testing.assert_allclose(written.points, img.grid[keep], rtol=0, atol=1e-6)
    assert [(s["label"], s["kind"], s["area_px"]) for s in seg.surfaces] == [
        (s["label"], s["kind"], s["area_px"]) for s in ref["surfaces"]
    ]
    assert len(seg.surfaces) >= 3, seg.surfaces
    n = seg.write_step(tmp_path / "model.step")
    assert n == ref["step_faces"] > 0
    text = (tmp_path / "model.step").read_text()
    assert text.count("ADVANCED_FACE") == (out / "model.step").read_text().count("ADVANCED_FACE")
    with pytest.raises(marr.MarrIOError):
        seg.write_step(tmp_path / "model.step")
    # The same image given as an (H, W, 3) grid: the sensor is recovered, same labels.
    seg2 = marr.segment(img.grid)
    np.testing.assert_array_equal(seg2.labels, labels)


def test_model_db_recognizes_a_scan_of_a_stored_part(tmp_path):
    db = marr.ModelDb(tmp_path / "models.sqlite")
    added = db.add("block-holes", views=60)
    assert added["name"] == "block-holes" and added["views"] == 60
    assert [o["name"] for o in db.list()] == ["block-holes"]
    s = marr.scan("block-holes", noise="abw", seed=2, view=(40, 45, 0.6))
    rep = marr.recognize(s.image, db)
    assert rep["object"] == "block-holes", json.dumps(rep)[:2000]
    assert rep["sensor_from_model"] is not None
    with pytest.raises(marr.MarrError):
        marr.ModelDb(tmp_path / "absent.sqlite").recognize(s.image)
