"""marr: 3D vision on range data (range images, point clouds, meshes), from Python.

NumPy in, NumPy out. Every function is a thin shell over the Rust library's pipelines, the
same ones the ``marr`` command calls, so a result equals the command's on the same input;
the work runs with the GIL released (other Python threads keep running).

Units and frames: lengths are metres, angles radians (degrees only where a name says
``_deg``); poses are ``(4, 4)`` float64 matrices named ``a_from_b`` that map points of frame
``b`` into frame ``a`` (``p_a = a_from_b @ [p_b, 1]``). A range image's points are in its
sensor frame (x right, y down, z forward); normals of a view face its sensor.

Arrays in: any float (or integer) NumPy array of shape ``(N, 3)`` (points) or
``(H, W, 3)`` (an organised grid, NaN where a pixel has no return), of any strides; an
Open3D tensor converted with ``.numpy()`` or ``np.asarray(pcd.points)`` works as is. Wrong
shapes or dtypes raise ``ValueError``. Errors of the library raise ``marr.MarrError``;
files that cannot be read or written raise ``marr.MarrIOError`` (also an ``OSError``).

Example::

    import marr
    src = marr.read("bun045.ply")            # a Stanford range grid: a range image
    tgt = marr.read("bun000.ply")
    reg = marr.register(src, tgt, global_init=True)
    print(reg.target_from_source, reg.rmse)  # (4, 4) pose, metres
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from ._errors import MarrError, MarrIOError
from . import _marr
from ._marr import Geometry, ModelDb, Segmentation

__version__ = _marr.__version__

#: Names of the HK surface classes (Besl and Jain), indexed by the codes of ``Curvature.hk``.
HK_CLASSES = tuple(_marr.hk_classes())

__all__ = [
    "Curvature",
    "Geometry",
    "HK_CLASSES",
    "MarrError",
    "MarrIOError",
    "Merge",
    "ModelDb",
    "Registration",
    "Scan",
    "Segmentation",
    "curvature",
    "estimate_normals",
    "merge",
    "part_names",
    "read",
    "recognize",
    "register",
    "scan",
    "segment",
    "write",
]

PathLike = Union[str, "os.PathLike[str]"]


def _float_array(x: Any, what: str) -> np.ndarray:
    """``x`` as a float64 array (no copy when it is one already, any strides)."""
    a = np.asarray(x)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{what} must be an array of floats, got dtype {a.dtype}")
    return a.astype(np.float64, copy=False)


def _geometry(x: Any, what: str) -> Geometry:
    """A ``Geometry`` from a Geometry, a path, an ``(N, 3)`` or an ``(H, W, 3)`` array."""
    if isinstance(x, Geometry):
        return x
    if isinstance(x, (str, os.PathLike)):
        return read(x)
    a = _float_array(x, what)
    if a.ndim == 2 and a.shape[1] == 3:
        return Geometry.from_points(a)
    if a.ndim == 3 and a.shape[2] == 3:
        return Geometry.from_grid(a)
    raise ValueError(
        f"{what} must be a marr.Geometry, a path, or an (N, 3) / (H, W, 3) array of points, "
        f"got shape {a.shape}"
    )


def read(path: PathLike, unit: Optional[str] = None) -> Geometry:
    """Reads any file marr reads: PLY, PCD, OBJ, STL, OFF, XYZ/PTS, VTK, 16-bit depth
    PNG/TIFF (PrimeSense intrinsics, 1000 units per metre). The format is detected from the
    content. ``unit`` (``"m"``, ``"mm"``, ``"cm"``, ``"in"``) is the unit of formats that
    carry none (default metres); the result is always in metres.

    Organised data (organised PCD, Stanford range-grid PLY, depth images) comes back as a
    range image (``kind == "range_image"``, ``.grid`` of shape (H, W, 3)).

    Raises ``MarrIOError`` for a missing, unreadable or malformed file.
    """
    return _marr.read(os.fspath(path), unit)


def write(
    path: PathLike, geometry: Geometry, encoding: str = "binary", overwrite: bool = False
) -> None:
    """Writes a geometry; the format comes from the extension (``.ply``, ``.pcd``, ``.obj``,
    ``.stl``, ``.off``, ``.xyz``). ``encoding``: ``"binary"`` (little endian), ``"ascii"``,
    ``"binary-be"`` (PLY), ``"compressed"`` (PCD). An existing file is replaced only with
    ``overwrite=True`` (else ``MarrIOError``).
    """
    _marr.write(os.fspath(path), _geometry(geometry, "geometry"), encoding, overwrite)


def estimate_normals(
    points: Any,
    k: Optional[int] = None,
    radius: Optional[float] = None,
    viewpoint: Optional[Sequence[float]] = None,
    robust: bool = False,
) -> Any:
    """Unit normals by PCA of each point's neighbourhood (``robust=True``: MCD, seed 002
    §3.3), as ``marr normals``.

    - ``k``: nearest neighbours; ``radius``: neighbourhood radius (metres); both: the k
      nearest within the radius. Neither: 20 nearest for clouds and meshes, the 5 x 5 pixel
      window for a range image (as ``marr normals`` without flags).
    - ``viewpoint``: (x, y, z) metres, normals are turned toward it; else toward the sensor
      of a range image or a file's viewpoint, else made consistent over a spanning tree.

    ``points`` an ``(N, 3)`` array: returns ``(N, 3)`` float64 normals (NaN where none).
    ``points`` an ``(H, W, 3)`` grid: returns ``(H, W, 3)`` normals (NaN where none).
    ``points`` a ``Geometry``: returns a ``Geometry`` of the same kind carrying the normals.
    """
    g = _geometry(points, "points")
    if viewpoint is not None:
        vp = _float_array(viewpoint, "viewpoint").reshape(-1)
        if vp.shape != (3,):
            raise ValueError(f"viewpoint must be 3 numbers (x, y, z), got shape {vp.shape}")
        viewpoint = [float(v) for v in vp]
    out, _summary = _marr.estimate_normals(g, k, radius, viewpoint, robust)
    if isinstance(points, (Geometry, str, os.PathLike)):
        return out
    if out.kind == "range_image":
        return out.grid_normals
    return out.normals


class Curvature:
    """Curvature per point (``marr curvature``); arrays are ``(N,)`` float64 in the order of
    ``points`` (a range image's valid pixels, row-major: ``pixel_of_point``).

    - ``k1 >= k2``: principal curvatures (1/m), ``mean`` H (1/m), ``gaussian`` K (1/m^2);
    - ``shape_index`` (Koenderink, [-1, 1], NaN where planar), ``shape_index_cosmos``
      ([0, 1]), ``curvedness`` (1/m);
    - ``normals``: (N, 3) unit normals; ``hk``: (H, W) uint8 HK class codes for a range
      image, indices into ``marr.HK_CLASSES`` (``"peak"``, ``"pit"``, ``"ridge"``,
      ``"valley"``, ``"flat"``, ..., ``"unknown"`` also where no return), else None;
    - ``summary``: the JSON summary of ``marr curvature --json`` as a dict.
    """

    def __init__(self, cloud: Geometry, hk: Optional[np.ndarray], summary: Dict[str, Any], pixel_of_point: Optional[np.ndarray]):
        s = cloud.scalars
        self.geometry = cloud
        self.points = cloud.points
        self.normals = cloud.normals
        self.k1 = s["k1"]
        self.k2 = s["k2"]
        self.mean = s["H"]
        self.gaussian = s["K"]
        self.shape_index = s["shape_index"]
        self.shape_index_cosmos = s["shape_index_cosmos"]
        self.curvedness = s["curvedness"]
        self.hk = hk
        self.summary = summary
        self.pixel_of_point = pixel_of_point

    def __repr__(self) -> str:
        return f"<marr.Curvature {len(self.k1)} samples, estimator {self.summary.get('estimator')}>"


def curvature(
    points: Any,
    estimator: Optional[str] = None,
    smooth: int = 15,
    k: int = 20,
    planar_threshold: Optional[float] = None,
) -> Curvature:
    """Principal curvatures, H, K, shape index and curvedness (``marr curvature``).

    ``estimator``: ``"bicubic"`` (range images, default: 5 x 5 bicubic, seed 001 §4.1.2),
    ``"quadric"``, ``"finite-difference"``, ``"cloud-quadric"`` (clouds, default; ``k``
    neighbours), ``"mesh"`` (meshes, default). ``smooth``: curvature-consistency iterations
    on range images (default 15, 0 = off). ``planar_threshold`` (1/m): both |k| below it
    count as planar for the shape index. ``points``: a Geometry, a path, an (N, 3) array or
    an (H, W, 3) grid.
    """
    g = _geometry(points, "points")
    cloud, hk, summary = _marr.curvature(g, estimator, smooth, k, planar_threshold)
    return Curvature(cloud, hk, summary, g.pixel_of_point)


class Registration:
    """The outcome of ``marr.register``.

    - ``target_from_source``: (4, 4) float64 pose mapping source points into the target's
      frame (metres);
    - ``rmse``: RMS distance of the inlier correspondences (metres); ``fitness``: fraction
      of source points with an inlier correspondence (Open3D's fitness);
    - ``stop_reason``: ``"converged"``, ``"max-iterations"``, ``"error-rising"``,
      ``"diverged"``, ``"too-few-correspondences"``, ...; ``iterations``;
    - ``failure``: why the pose must not be used, or None; ``warnings``: list of str;
    - ``aligned``: the source cloud moved by the pose; ``summary``: the JSON of
      ``marr register --json`` as a dict.
    """

    def __init__(self, summary: Dict[str, Any], aligned: Geometry, global_init: bool):
        self.summary = summary
        self.aligned = aligned
        self.target_from_source = np.array(summary["target_from_source"], dtype=np.float64)
        if global_init:
            icp = summary.get("icp_rmse_m") is not None
            self.rmse = summary["icp_rmse_m"] if icp else summary["inlier_rmse_m"]
            self.fitness = summary["icp_inlier_fraction"] if icp else summary["fitness"]
            self.stop_reason = summary["icp_stop_reason"] if icp else str(summary["ransac_stop_reason"])
            self.iterations = summary["icp_iterations"] if icp else summary["ransac_iterations"]
        else:
            self.rmse = summary["rmse_m"]
            self.fitness = summary["inlier_fraction"]
            self.stop_reason = summary["stop_reason"]
            self.iterations = summary["iterations"]
        self.failure = summary.get("failure")
        self.warnings = list(summary.get("warnings", []))

    def __repr__(self) -> str:
        return (
            f"<marr.Registration {self.stop_reason} after {self.iterations} iterations, "
            f"rmse {self.rmse * 1e3:.3f} mm, fitness {self.fitness:.3f}>"
        )


def register(
    source: Any,
    target: Any,
    method: str = "point-to-plane",
    init: Any = None,
    global_init: bool = False,
    max_distance: Optional[float] = None,
    iterations: Optional[int] = None,
    voxel: Optional[float] = None,
) -> Registration:
    """Aligns ``source`` onto ``target`` (``marr register``).

    ``method``: ``"point-to-plane"`` (default), ``"point-to-point"``, ``"point-to-triangle"``
    (target a mesh or a range image). ``init``: initial ``target_from_source`` as a (4, 4)
    array, or a pose file (JSON, Stanford ``.conf``: read with the two geometries' file
    names, as ``--init``). ``global_init=True``: no initial guess, FPFH + RANSAC at ``voxel``
    metres (default 1/70 of the target's bounding-box diagonal) then ICP
    (``marr register --global``). ``max_distance``: correspondence gate (metres);
    ``iterations``: most ICP iterations. Not converging is a ``stop_reason`` (and a
    ``failure``), not an exception.
    """
    s = _geometry(source, "source")
    t = _geometry(target, "target")
    if global_init:
        if init is not None:
            raise ValueError("init and global_init=True exclude each other")
        summary, aligned = _marr.register_global(s, t, method, voxel, max_distance, iterations)
        return Registration(summary, aligned, True)
    if voxel is not None:
        raise ValueError("voxel applies only with global_init=True")
    init_pose, init_file = None, None
    if isinstance(init, (str, os.PathLike)):
        init_file = os.fspath(init)
    elif init is not None:
        init_pose = _float_array(init, "init")
        if init_pose.shape != (4, 4):
            raise ValueError(f"init must be a (4, 4) matrix, got shape {init_pose.shape}")
    summary, aligned = _marr.register(s, t, method, init_pose, init_file, max_distance, iterations)
    return Registration(summary, aligned, False)


class Merge:
    """The outcome of ``marr.merge``: ``model`` (the merged cloud, world frame, metres, each
    point's view in ``model.labels``), ``world_from_view`` (list of (4, 4) poses, one per
    view in the order given) and ``summary`` (the JSON of ``marr merge --json``)."""

    def __init__(self, summary: Dict[str, Any], model: Geometry, world_from_view: List[np.ndarray]):
        self.summary = summary
        self.model = model
        self.world_from_view = world_from_view

    def __repr__(self) -> str:
        return f"<marr.Merge {len(self.world_from_view)} views, {len(self.model)} points>"


def merge(views: Sequence[Any], poses: Optional[PathLike] = None, gauge: str = "fit-given") -> Merge:
    """Merges views into one model (``marr merge``): sequential ICP, then joint refinement.

    ``views``: Geometries or paths (at least two); a view is named by its file name in
    ``poses``, a pose file (Stanford ``.conf``, JSON, Redwood ``.log``) giving
    ``world_from_view`` for some or all of them (the others are placed by global
    alignment). ``gauge``: ``"fit-given"`` (the world frame fitted to all given poses) or
    ``"first-view"``.
    """
    gs = [_geometry(v, f"views[{k}]") for k, v in enumerate(views)]
    summary, model, poses_out = _marr.merge(gs, None if poses is None else os.fspath(poses), gauge)
    return Merge(summary, model, poses_out)


def segment(range_image: Any, tau: Optional[float] = None, params: Optional[Dict[str, Any]] = None) -> Segmentation:
    """Segments a range image into planes and quadrics and builds its B-rep (seed 003), as
    ``marr segment``. ``tau``: distance threshold (metres; default the segmentation's own,
    raised to the noise of the flat seeds); ``params``: a dict as ``--params`` takes
    (``{"segment": {...}, "brep": {...}}``). ``range_image``: a range-image Geometry, a path
    or an (H, W, 3) grid (a pinhole or orthographic sensor is recovered from the points).

    Returns a ``Segmentation``: ``.labels`` (H, W) int32, ``.surfaces``, ``.brep``,
    ``.write_step(path)``.
    """
    g = _geometry(range_image, "range_image")
    return _marr.segment(g, tau, None if params is None else json.dumps(params))


def recognize(
    view: Any, db: Union[ModelDb, PathLike], clutter: str = "auto", coarse: str = "patches", top: int = 5
) -> Dict[str, Any]:
    """Recognises the objects of a range view against a model database (``marr recognize``,
    COSMOS, seed 001). ``clutter``: ``"auto"``, ``"on"``, ``"off"`` (split at support planes);
    ``coarse``: ``"patches"`` or ``"egi"``. Returns the JSON report as a dict: ``object``
    (name or None), ``score``, ``sensor_from_model`` (pose in the input's frame),
    ``candidates``, ``objects`` (per hypothesis of a cluttered view).
    """
    if not isinstance(db, ModelDb):
        db = ModelDb(os.fspath(db))
    return db.recognize(_geometry(view, "view"), clutter, coarse, top)


class Scan:
    """A simulated scan: ``image`` (range-image Geometry, sensor frame, metres), ``labels``
    ((H, W) uint16 surface labels, 0 = no return) and ``summary`` (the JSON of
    ``marr scan --json``)."""

    def __init__(self, image: Geometry, labels: np.ndarray, summary: Dict[str, Any]):
        self.image = image
        self.labels = labels
        self.summary = summary

    def __repr__(self) -> str:
        return f"<marr.Scan {self.image!r}>"


def scan(
    model: PathLike,
    sensor: str = "pinhole",
    size: Optional[Sequence[int]] = None,
    spacing: Optional[float] = None,
    noise: str = "none",
    sigma: Optional[float] = None,
    seed: int = 1,
    world_from_sensor: Any = None,
    view: Optional[Sequence[float]] = None,
    unit: Optional[str] = None,
) -> Scan:
    """Simulates a range scan of a model (``marr scan``): a built-in part name
    (``marr.part_names()``) or a mesh file (in ``unit``).

    ``sensor``: ``"pinhole"`` (PrimeSense intrinsics scaled to the width), ``"ortho"``
    (``spacing`` metres per pixel), ``"triangulation"``; ``size``: (width, height) pixels
    (default 640 x 480, 256 x 256 for triangulation); ``noise``: ``"none"``, ``"abw"``,
    ``"perceptron"`` with ``seed``, ``sigma`` overriding the Gaussian range noise (metres).
    The sensor pose: ``world_from_sensor`` (4, 4), or ``view`` = (azimuth_deg,
    elevation_deg, distance_m) looking at the model centre; default from +z, far enough to
    see the whole model.
    """
    pose = None
    if world_from_sensor is not None:
        pose = _float_array(world_from_sensor, "world_from_sensor")
        if pose.shape != (4, 4):
            raise ValueError(f"world_from_sensor must be a (4, 4) matrix, got shape {pose.shape}")
    if size is not None:
        if len(size) != 2:
            raise ValueError(f"size must be (width, height), got {size!r}")
        size = (int(size[0]), int(size[1]))
    if view is not None:
        view = [float(v) for v in view]
        if len(view) != 3:
            raise ValueError("view must be (azimuth_deg, elevation_deg, distance_m)")
    image, labels, summary = _marr.scan(
        os.fspath(model), sensor, size, spacing, noise, sigma, seed, pose, view, unit
    )
    return Scan(image, labels, summary)


def part_names() -> List[str]:
    """The names of the built-in parametric parts (``marr db parts``)."""
    return _marr.part_names()
