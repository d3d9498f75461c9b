#!/usr/bin/env python3
"""Peer recognizer for `marr bench recognize`: OpenCV point-pair features (Drost et al. 2010).

Install: pip install opencv-contrib-python-headless numpy scipy   (scipy optional)
Tested: opencv-contrib-python-headless 5.1.0.95 (cv2 5.1.0 has cv2.ppf_match_3d, no 4.x
pin needed), numpy 2.4.6, scipy 1.17.1.  Run with --help for options, --self-test to check.

Per model: centre on the bounding-box centre, scale by 1/diameter (bbox diagonal), shift
by MODEL_OFFSET, voxel-downsample at `sampling` (= sampling x diameter in metres), coarsen
until <= --max-train-points remain, train PPF3DDetector(sampling, distance). Per query:
drop non-finite points; per model, scale the scene alike, voxel-downsample it with the
same voxel, match(scene, 1/scene_step, rel), refine the top-k poses with
ICP(100, 0.005, 2.5, 8) (OpenCV's C++ sample) on denser clouds (1 % diameter voxel,
<= 3000 model points: on the ~600-point training cloud 8 pyramid levels leave < 6 points
per coarse level and ICP diverges), score raw and refined poses; best score wins.

Score = (fraction of query points within tol of the posed model)
      x (fraction of posed-model points facing the sensor, n . (-p) > 0, within tol of
         a query point);  self-occlusion is not modelled.
tol = max(0.01 x diameter, 1.5 x scene_voxel), scene_voxel = max(0.005 x diameter, median
nearest-neighbour spacing of the query). The query is voxel-downsampled at scene_voxel,
the model at tol / 2; each fraction is estimated on <= 6000 points.

OpenCV quirks (surface_matching sources, checked on 5.1.0):
- Pose3D.pose maps model points into the scene (= sensor_from_model); checked by the
  self-test.
- One NaN scene point segfaults match(), and so does a cloud of zero extent along an
  axis (division by a zero bbox range; training too). NaNs are dropped; flat axes get a
  1e-5 diameter jitter.
- match() re-quantises the scene on the scene's own bbox (relativeSceneDistance is
  relative to the scene extent, not the model) with (1/rel + 1)^3 cells: we pass
  rel = voxel / scene extent, clamped to [1/200, 1] (scenes wider than 10 diameters get
  coarser). Every reference point is paired with every scene point.
- Pose clustering: absolute translation threshold = relativeSamplingStep, rotation never
  compared, so in metres all poses within 5 cm are averaged into one. In unit-diameter
  units it is 5 % of the diameter; MODEL_OFFSET moves the origin off the centre so poses
  rotated about the centre (a box's 180-degree flips) differ in translation.
- relativeDistanceStep is ignored (hash distance step = sampling x diameter).
- match() returns no pose if the sampled scene has fewer than scene_step points.
- Training is superlinear: ~2 s for 600 points, ~5 min for 1800 (loaded 2-core box).
"""
import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np
import cv2

try:
    from scipy.spatial import cKDTree
except ImportError:  # numpy fallback in nearest_index
    cKDTree = None

PLY_TYPES = dict(char="i1", int8="i1", uchar="u1", uint8="u1", short="i2", int16="i2",
                 ushort="u2", uint16="u2", int="i4", int32="i4", uint="u4", uint32="u4",
                 float="f4", float32="f4", double="f8", float64="f8")
FIELDS = ("x", "y", "z", "nx", "ny", "nz")
ICP_VOXEL, ICP_MAX_POINTS = 0.01, 3000  # ICP clouds: voxel in diameters, model cap
MODEL_OFFSET = np.array([0.577, 0.613, 0.539])  # generic unit vector, in diameters


def read_ply(path):
    """Read x y z nx ny nz of the vertices of an ASCII or binary-LE PLY as (N,6) float64."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    body, fmt, elements = data.index(b"\n", end) + 1, None, []  # [name, count, props]
    for tok in (ln.split() for ln in data[:end].decode("ascii", "replace").splitlines()):
        if tok and tok[0] == "format":
            fmt = tok[1]
        elif tok and tok[0] == "element":
            elements.append((tok[1], int(tok[2]), []))
        elif tok and tok[0] == "property" and elements:
            elements[-1][2].append((tok[-1], "list" if tok[1] == "list" else PLY_TYPES[tok[1]]))
    if fmt not in ("ascii", "binary_little_endian"):
        raise ValueError(f"{path}: unsupported PLY format {fmt}")
    skip = 0  # ASCII lines or binary bytes of elements before the vertices
    for name, count, props in elements:
        if name == "vertex":
            break
        if fmt != "ascii" and any(t == "list" for _, t in props):
            raise ValueError(f"{path}: list element before vertices")
        skip += count if fmt == "ascii" else count * sum(np.dtype(t).itemsize for _, t in props)
    else:
        raise ValueError(f"{path}: no vertex element")
    names = [p for p, _ in props]
    if any(t == "list" for _, t in props) or not set(FIELDS) <= set(names):
        raise ValueError(f"{path}: vertices need scalar x y z nx ny nz")
    if fmt == "ascii":
        rows = data[body:].decode("ascii").splitlines()[skip:skip + count]
        table = np.array([r.split() for r in rows], dtype=np.float64).reshape(count, len(props))
        return table[:, [names.index(k) for k in FIELDS]]
    rec = np.frombuffer(data, np.dtype([(p, "<" + t) for p, t in props]), count, body + skip)
    return np.stack([rec[k].astype(np.float64) for k in FIELDS], axis=1)


def write_ply(path, pc, binary=True):
    """Write an (N,6) cloud as a float x y z nx ny nz PLY (binary little-endian or ASCII)."""
    pc = np.asarray(pc, dtype="<f4")
    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
            f"element vertex {len(pc)}\n" + "".join(f"property float {k}\n" for k in FIELDS)
            + "end_header\n")
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        if binary:
            f.write(pc.tobytes())
        else:
            np.savetxt(f, pc, fmt="%.7g")


def clean(pc):
    """Drop rows with non-finite values or zero normals; renormalise normals."""
    pc = pc[np.all(np.isfinite(pc), axis=1)]
    norm = np.linalg.norm(pc[:, 3:], axis=1)
    pc = pc[norm > 1e-9].copy()
    pc[:, 3:] /= norm[norm > 1e-9, None]
    return pc


def for_opencv(pc, min_extent=1e-5):
    """float32 copy for OpenCV; an axis of zero extent (OpenCV's quantisation divides
    by it and crashes) gets a tiny deterministic jitter."""
    out = np.array(pc, dtype=np.float32)
    for axis in np.flatnonzero(np.ptp(out[:, :3], axis=0) < min_extent) if len(out) else []:
        out[:, axis] += np.linspace(-min_extent, min_extent, len(out), dtype=np.float32)
    return out


def bbox_diameter(pc):
    """Bounding-box diagonal of the points (OpenCV's model diameter)."""
    return float(np.linalg.norm(np.ptp(pc[:, :3], axis=0))) if len(pc) else 0.0


def voxel_downsample(pc, voxel):
    """Average points and normals per cubic voxel (like samplePCByQuantization)."""
    if len(pc) == 0 or voxel <= 0:
        return pc
    keys = np.floor((pc[:, :3] - pc[:, :3].min(0)) / voxel).astype(np.int64)
    inv = np.unique(keys, axis=0, return_inverse=True)[1].ravel()
    sums = np.zeros((inv.max() + 1, 6))
    np.add.at(sums, inv, pc)
    return clean(sums / np.bincount(inv)[:, None])


def downsample_capped(pc, voxel, max_points):
    """Voxel-downsample, coarsening the voxel until at most max_points remain."""
    out = voxel_downsample(pc, voxel)
    while max_points and len(out) > max_points:
        voxel *= max(1.05, np.sqrt(len(out) / max_points))
        out = voxel_downsample(pc, voxel)
    return out


def nearest_index(dst, k=1):
    """Return f(src) -> distance of each src point to its k-th nearest dst point
    (scipy cKDTree, else numpy brute force in chunks of ~32 MB)."""
    dst = np.asarray(dst, dtype=np.float64)
    if len(dst) < k:
        return lambda src: np.full(len(src), np.inf)
    if cKDTree is not None:
        tree = cKDTree(dst)
        return lambda src: tree.query(src, k=[k])[0][:, 0]
    d2, chunk = (dst ** 2).sum(1), max(1, 2 ** 22 // len(dst))

    def query(src):
        out = np.empty(len(src))
        for i in range(0, len(src), chunk):
            s = src[i:i + chunk]
            dd = (s ** 2).sum(1)[:, None] - 2 * s @ dst.T + d2
            out[i:i + chunk] = np.partition(dd, k - 1, axis=1)[:, k - 1]
        return np.sqrt(np.maximum(out, 0))
    return query


def transform(pc, T):
    """Apply a 4x4 rigid transform to an (N,6) cloud (points and normals)."""
    return np.hstack([pc[:, :3] @ T[:3, :3].T + T[:3, 3], pc[:, 3:] @ T[:3, :3].T])


def make_scorer(query_pts, model_pc, tol, max_probe=6000):
    """Return score(T) = query coverage x visible-model coverage, T = sensor_from_model.

    Indices are built once on the full clouds (query points are moved into the model
    frame by the inverse pose); fractions use fixed random probe subsets.
    """
    to_model, to_query = nearest_index(model_pc[:, :3]), nearest_index(query_pts)
    rng = np.random.default_rng(0)
    q_probe = query_pts[rng.permutation(len(query_pts))[:max_probe]]
    m_probe = model_pc[rng.permutation(len(model_pc))[:max_probe]]

    def score(T):
        posed = transform(m_probe, T)
        facing = np.einsum("ij,ij->i", posed[:, 3:], -posed[:, :3]) > 0
        if not facing.any() or len(q_probe) == 0:
            return 0.0
        q_frac = np.mean(to_model((q_probe - T[:3, 3]) @ T[:3, :3]) <= tol)
        return float(q_frac * np.mean(to_query(posed[facing, :3]) <= tol))
    return score


@dataclass
class Model:
    """A trained model: detector, clouds and the metres <-> unit-diameter normalisation."""
    name: str
    detector: object
    train_pc: np.ndarray  # unit diameter, bbox centre at MODEL_OFFSET
    icp_pc: np.ndarray    # same frame, denser, for ICP
    score_pc: np.ndarray  # metres, model frame, 0.005 x diameter voxel
    center: np.ndarray
    diameter: float


def train_model(name, pc, sampling, distance, max_train_points):
    """Normalise, downsample and train a PPF3DDetector on one model cloud."""
    pc = clean(pc)
    diameter, center = bbox_diameter(pc), 0.5 * (pc[:, :3].max(0) + pc[:, :3].min(0))
    unit = np.hstack([(pc[:, :3] - center) / diameter + MODEL_OFFSET, pc[:, 3:]])
    train_pc = downsample_capped(unit, sampling, max_train_points)
    detector = cv2.ppf_match_3d_PPF3DDetector(sampling, distance)
    detector.trainModel(for_opencv(train_pc))
    return Model(name, detector, train_pc, downsample_capped(unit, ICP_VOXEL, ICP_MAX_POINTS),
                 downsample_capped(pc, 0.005 * diameter, 50000), center, diameter)


def to_metric(model, T_unit):
    """Convert a pose from normalised model to normalised scene into metres."""
    T = np.eye(4)
    T[:3, :3] = T_unit[:3, :3]
    T[:3, 3] = (model.diameter * (T_unit[:3, 3] + T_unit[:3, :3] @ MODEL_OFFSET)
                - T_unit[:3, :3] @ model.center)
    return T


def median_spacing(pts, rng, sample=2000):
    """Median nearest-neighbour distance of a cloud, estimated on a subsample."""
    if len(pts) < 2:
        return 0.0
    probe = pts[rng.choice(len(pts), min(sample, len(pts)), replace=False)]
    return float(np.median(nearest_index(pts, k=2)(probe)))


def match_model(model, query, spacing, sampling, top_k, scene_step):
    """Best (score, sensor_from_model or None) of one model in one cleaned query."""
    unit = np.hstack([query[:, :3] / model.diameter, query[:, 3:]])
    scene = for_opencv(voxel_downsample(unit, sampling))
    if len(scene) < max(scene_step, 6):
        return 0.0, None  # OpenCV would return no pose
    rel = float(np.clip(sampling / np.ptp(scene[:, :3], axis=0).max(), 1 / 200, 1))
    poses = model.detector.match(scene, 1.0 / scene_step, rel)[:top_k]
    if not poses:
        return 0.0, None
    candidates = [np.array(p.pose, dtype=np.float64) for p in poses]
    icp = cv2.ppf_match_3d_ICP(100, 0.005, 2.5, 8)
    _, poses = icp.registerModelToScene(for_opencv(model.icp_pc),
                                        for_opencv(voxel_downsample(unit, ICP_VOXEL)), poses)
    candidates += [np.array(p.pose, dtype=np.float64) for p in poses]
    scene_voxel = max(0.005 * model.diameter, spacing)
    tol = max(0.01 * model.diameter, 1.5 * scene_voxel)
    score = make_scorer(voxel_downsample(query, scene_voxel)[:, :3],
                        voxel_downsample(model.score_pc, 0.5 * tol), tol)
    best = (0.0, None)
    for pose in candidates:
        if not np.all(np.isfinite(pose)) or np.abs(pose[:3, 3]).max() > 1e4:
            continue  # diverged ICP
        T = to_metric(model, pose)
        s = score(T)
        if best[1] is None or s > best[0]:
            best = (s, T)
    return best


def ply_files(folder):
    """Sorted names of the .ply files in a folder."""
    return sorted(f for f in os.listdir(folder) if f.lower().endswith(".ply"))


def run(models_dir, queries_dir, out_path, sampling=0.05, distance=0.05,
        max_train_points=2000, top_k=5, scene_step=40, log=print):
    """Train on every model PLY, match every query PLY, write RESULT.json; return it."""
    models, train_seconds = [], {}
    for fn in ply_files(models_dir):
        name, cloud = os.path.splitext(fn)[0], read_ply(os.path.join(models_dir, fn))
        t0 = time.perf_counter()
        models.append(train_model(name, cloud, sampling, distance, max_train_points))
        train_seconds[name] = time.perf_counter() - t0
        log(f"trained {name}: {len(models[-1].train_pc)} points, "
            f"diameter {models[-1].diameter:.4f} m, {train_seconds[name]:.2f} s")
    results, rng = [], np.random.default_rng(0)
    for fn in ply_files(queries_dir):
        qid, query = os.path.splitext(fn)[0], clean(read_ply(os.path.join(queries_dir, fn)))
        t0 = time.perf_counter()
        spacing = median_spacing(query[:, :3], rng)
        best = {"query": qid, "object": None, "score": 0.0, "sensor_from_model": np.eye(4).tolist()}
        for model in models:
            score, T = match_model(model, query, spacing, sampling, top_k, scene_step)
            if T is not None and (best["object"] is None or score > best["score"]):
                best.update(object=model.name, score=float(score), sensor_from_model=T.tolist())
        best["seconds"] = time.perf_counter() - t0
        log(f"query {qid}: {best['object']} score {best['score']:.3f} ({best['seconds']:.2f} s)")
        results.append(best)
    result = {"peer": "opencv-ppf", "opencv_version": cv2.__version__,
              "train_seconds": train_seconds, "queries": results}
    with open(out_path, "w") as f:
        json.dump(result, f, indent=1)
    return result


def sample_box_notch(n, rng, size=(0.12, 0.08, 0.06), notch=0.045):
    """Surface samples (N,6) of a box with a notch along y at its (+x, +z) edge."""
    half = np.array(size) / 2
    lo = half - [notch, 0, notch]  # the notch is x > lo[0] and z > lo[2]
    # faces: (normal axis, sign, area); axis 3 / 4 are the notch wall x = lo[0] / floor z = lo[2]
    faces = [(ax, sg, 4 * np.prod(np.delete(half, ax))) for ax in range(3) for sg in (1, -1)]
    faces += [(3, 1, 2 * half[1] * notch), (4, 1, 2 * half[1] * notch)]
    counts = rng.multinomial(n, np.array([f[2] for f in faces]) / sum(f[2] for f in faces))
    out = []
    for (ax, sg, _), k in zip(faces, counts):
        p, nrm = rng.uniform(-half, half, (k, 3)), np.zeros((k, 3))
        if ax < 3:
            p[:, ax], nrm[:, ax] = sg * half[ax], sg
            keep = ~((p[:, 0] > lo[0]) & (p[:, 2] > lo[2]))
            p, nrm = p[keep], nrm[keep]
        else:
            i, j = (0, 2) if ax == 3 else (2, 0)  # fixed coordinate, coordinate in the notch
            p[:, i], p[:, j], nrm[:, i] = lo[i], rng.uniform(lo[j], half[j], k), 1
        out.append(np.hstack([p, nrm]))
    return np.vstack(out)


def sample_capped_cylinder(n, rng, radius=0.03, height=0.10):
    """Surface samples (N,6) of a z-axis cylinder, flat bottom, hemispherical top cap."""
    areas = np.array([2 * np.pi * radius * height, np.pi * radius ** 2, 2 * np.pi * radius ** 2])
    k_side, k_bot, k_cap = rng.multinomial(n, areas / areas.sum())
    th = rng.uniform(0, 2 * np.pi, k_side)
    ring = np.stack([np.cos(th), np.sin(th), np.zeros(k_side)], 1)
    side = np.hstack([radius * ring + np.outer(rng.uniform(0, height, k_side), [0, 0, 1]), ring])
    r, th = radius * np.sqrt(rng.uniform(0, 1, k_bot)), rng.uniform(0, 2 * np.pi, k_bot)
    bottom = np.stack([r * np.cos(th), r * np.sin(th)] + [np.zeros(k_bot)] * 3
                      + [-np.ones(k_bot)], 1)
    d = rng.normal(size=(k_cap, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])
    return np.vstack([side, bottom, np.hstack([radius * d + [0, 0, height], d])])


def rotation(axis, angle_deg):
    """Rotation matrix about an axis (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(angle_deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def self_test():
    """Two synthetic models, one noisy partial view of each (with NaN points) under a
    known motion; check identification and pose (2 deg / 2 % diameter)."""
    rng = np.random.default_rng(1)
    gen = {"notched_box": sample_box_notch, "capped_cylinder": sample_capped_cylinder}
    models = {name: g(60000, rng) for name, g in gen.items()}
    truth, motions = {}, [("q_box", "notched_box", (1, 2, .5), 130, (.03, -.02, .6)),
                          ("q_cyl", "capped_cylinder", (-1, .3, .2), 70, (-.05, .04, .5))]
    for qid, name, axis, ang, t in motions:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rotation(axis, ang), t
        posed = transform(gen[name](30000, rng), T)
        view = posed[np.einsum("ij,ij->i", posed[:, 3:], -posed[:, :3]) > 0]
        view[:, :3] += rng.normal(0, 0.0003, (len(view), 3))
        view[rng.choice(len(view), 50, replace=False), :3] = np.nan  # must be dropped
        truth[qid] = (name, T, view)
    with tempfile.TemporaryDirectory() as tmp:
        for sub in ("models", "queries"):
            os.makedirs(os.path.join(tmp, sub))
        for name, pc in models.items():
            write_ply(os.path.join(tmp, "models", name + ".ply"), pc, binary=True)
        for qid, (_, _, view) in truth.items():  # one binary, one ASCII query
            write_ply(os.path.join(tmp, "queries", qid + ".ply"), view, binary=qid == "q_box")
        result = run(os.path.join(tmp, "models"), os.path.join(tmp, "queries"),
                     os.path.join(tmp, "result.json"))
    ok = True
    for q in result["queries"]:
        name, T, _ = truth[q["query"]]
        est = np.array(q["sensor_from_model"])
        cosang = (est[:3, 2] @ T[:3, 2] if name == "capped_cylinder"  # symmetric about z
                  else (np.trace(est[:3, :3].T @ T[:3, :3]) - 1) / 2)
        rot_err = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
        t_err = np.linalg.norm(est[:3, 3] - T[:3, 3]) / bbox_diameter(models[name]) * 100
        good = q["object"] == name and rot_err < 2 and t_err < 2
        ok &= good
        print(f"{q['query']}: truth {name}, got {q['object']} (score {q['score']:.3f}), "
              f"rotation error {rot_err:.2f} deg, translation error {t_err:.2f} % diameter, "
              f"{q['seconds']:.2f} s -> {'PASS' if good else 'FAIL'}")
    print("train seconds:", {k: round(v, 2) for k, v in result["train_seconds"].items()})
    print("self-test", "PASSED" if ok else "FAILED")
    return 0 if ok else 1


def main(argv=None):
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", help="directory of <object name>.ply models")
    ap.add_argument("--queries", help="directory of <query id>.ply scenes")
    ap.add_argument("--out", help="RESULT.json to write")
    ap.add_argument("--sampling", type=float, default=0.05, help="relative sampling step")
    ap.add_argument("--distance", type=float, default=0.05, help="relative distance step")
    ap.add_argument("--max-train-points", type=int, default=2000)
    ap.add_argument("--top-k", type=int, default=5, help="poses refined by ICP per model")
    ap.add_argument("--scene-step", type=int, default=40,
                    help="every N-th sampled scene point is a reference point (OpenCV sample: 40)")
    ap.add_argument("--self-test", action="store_true", help="run the synthetic self-test")
    args = ap.parse_args(argv)
    if args.self_test:
        return self_test()
    if not (args.models and args.queries and args.out):
        ap.error("--models, --queries and --out are required")
    run(args.models, args.queries, args.out, args.sampling, args.distance,
        args.max_train_points, args.top_k, args.scene_step,
        log=lambda m: print(m, file=sys.stderr))
    return 0


if __name__ == "__main__":
    sys.exit(main())
