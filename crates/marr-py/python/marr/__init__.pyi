"""Type stubs of the Python package ``marr`` (lengths in metres, poses (4, 4) ``a_from_b``)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]
Points = Union["Geometry", PathLike, npt.ArrayLike]

__version__: str
HK_CLASSES: Tuple[str, ...]

class MarrError(Exception):
    """An error of the marr library, carrying the Rust error's message."""

class MarrIOError(MarrError, OSError):
    """A file marr could not read, parse or write."""

class Geometry:
    """A point cloud, a range image (organised grid + sensor model) or a triangle mesh."""

    @staticmethod
    def from_points(
        points: npt.NDArray[np.float64],
        normals: Optional[npt.NDArray[np.float64]] = None,
        colors: Optional[npt.NDArray[np.uint8]] = None,
    ) -> "Geometry":
        """A cloud from (N, 3) points (metres), optional (N, 3) normals and (N, 3) RGB."""
    @staticmethod
    def from_grid(grid: npt.NDArray[np.float64]) -> "Geometry":
        """A range image from an (H, W, 3) grid of points (metres; NaN = no return)."""
    @staticmethod
    def from_mesh(vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64]) -> "Geometry":
        """A mesh from (V, 3) vertices (metres) and (F, 3) vertex indices."""
    @property
    def kind(self) -> str:
        """``"cloud"``, ``"range_image"`` or ``"mesh"``."""
    @property
    def name(self) -> Optional[str]:
        """The file name it was read from."""
    @property
    def points(self) -> npt.NDArray[np.float64]:
        """(N, 3) points, metres (a range image's valid pixels, row-major)."""
    @property
    def normals(self) -> Optional[npt.NDArray[np.float64]]:
        """(N, 3) unit normals per point."""
    @property
    def colors(self) -> Optional[npt.NDArray[np.uint8]]:
        """(N, 3) RGB per point."""
    @property
    def labels(self) -> Optional[npt.NDArray[np.uint32]]:
        """(N,) labels per point."""
    @property
    def faces(self) -> Optional[npt.NDArray[np.int64]]:
        """(F, 3) triangles of a mesh."""
    @property
    def grid(self) -> Optional[npt.NDArray[np.float64]]:
        """(H, W, 3) points of a range image, metres, NaN where no return."""
    @property
    def grid_normals(self) -> Optional[npt.NDArray[np.float64]]:
        """(H, W, 3) normals of a range image, NaN where none."""
    @property
    def valid(self) -> Optional[npt.NDArray[np.bool_]]:
        """(H, W) pixels with a return."""
    @property
    def pixel_of_point(self) -> Optional[npt.NDArray[np.int64]]:
        """(N,) row-major pixel index of each point of a range image."""
    @property
    def sensor(self) -> Optional[Dict[str, Any]]:
        """The sensor model of a range image (pinhole intrinsics in pixels, ...)."""
    @property
    def world_from_sensor(self) -> Optional[npt.NDArray[np.float64]]:
        """(4, 4) sensor pose (range image) or viewpoint (cloud), metres."""
    @property
    def scalars(self) -> Dict[str, npt.NDArray[np.float64]]:
        """Scalar fields per point."""
    def to_cloud(self) -> "Geometry":
        """The points as a cloud."""
    def __len__(self) -> int: ...

class Segmentation:
    """Labels, surfaces and B-rep of a segmented range image."""

    @property
    def labels(self) -> npt.NDArray[np.int32]:
        """(H, W) labels, 0 = no surface."""
    @property
    def surfaces(self) -> List[Dict[str, Any]]:
        """id, label, kind, area_px, rms_m, max_m per surface."""
    @property
    def brep(self) -> Dict[str, Any]:
        """The B-rep (schema of brep.json), metres, sensor frame."""
    @property
    def diagnostics(self) -> Dict[str, Any]: ...
    @property
    def tau(self) -> float:
        """The distance threshold used, metres."""
    @property
    def image(self) -> Geometry: ...
    def write_step(self, path: PathLike, overwrite: bool = False) -> int:
        """Writes the AP214 STEP face set; returns the number of faces."""

class ModelDb:
    """The SQLite model database."""

    def __init__(self, path: PathLike) -> None: ...
    @property
    def path(self) -> "os.PathLike[str]":
        """The database file (a pathlib.Path)."""
    def add(
        self,
        model: PathLike,
        name: Optional[str] = None,
        unit: Optional[str] = None,
        views: Optional[int] = None,
    ) -> Dict[str, Any]: ...
    def list(self) -> List[Dict[str, Any]]: ...
    def show(self, name: str) -> Dict[str, Any]: ...
    def remove(self, name: str) -> Dict[str, Any]: ...
    def recognize(
        self, view: Geometry, clutter: str = "auto", coarse: str = "patches", top: int = 5
    ) -> Dict[str, Any]: ...

class Curvature:
    geometry: Geometry
    points: npt.NDArray[np.float64]
    normals: Optional[npt.NDArray[np.float64]]
    k1: npt.NDArray[np.float64]
    k2: npt.NDArray[np.float64]
    mean: npt.NDArray[np.float64]
    gaussian: npt.NDArray[np.float64]
    shape_index: npt.NDArray[np.float64]
    shape_index_cosmos: npt.NDArray[np.float64]
    curvedness: npt.NDArray[np.float64]
    hk: Optional[npt.NDArray[np.uint8]]
    summary: Dict[str, Any]
    pixel_of_point: Optional[npt.NDArray[np.int64]]

class Registration:
    target_from_source: npt.NDArray[np.float64]
    rmse: float
    fitness: float
    stop_reason: str
    iterations: int
    failure: Optional[str]
    warnings: List[str]
    aligned: Geometry
    summary: Dict[str, Any]

class Merge:
    summary: Dict[str, Any]
    model: Geometry
    world_from_view: List[npt.NDArray[np.float64]]

class Scan:
    image: Geometry
    labels: npt.NDArray[np.uint16]
    summary: Dict[str, Any]

def read(path: PathLike, unit: Optional[str] = None) -> Geometry: ...
def write(path: PathLike, geometry: Geometry, encoding: str = "binary", overwrite: bool = False) -> None: ...
def estimate_normals(
    points: Points,
    k: Optional[int] = None,
    radius: Optional[float] = None,
    viewpoint: Optional[Sequence[float]] = None,
    robust: bool = False,
) -> Any: ...
def curvature(
    points: Points,
    estimator: Optional[str] = None,
    smooth: int = 15,
    k: int = 20,
    planar_threshold: Optional[float] = None,
) -> Curvature: ...
def register(
    source: Points,
    target: Points,
    method: str = "point-to-plane",
    init: Union[None, PathLike, npt.ArrayLike] = None,
    global_init: bool = False,
    max_distance: Optional[float] = None,
    iterations: Optional[int] = None,
    voxel: Optional[float] = None,
) -> Registration: ...
def merge(views: Sequence[Points], poses: Optional[PathLike] = None, gauge: str = "fit-given") -> Merge: ...
def segment(
    range_image: Points, tau: Optional[float] = None, params: Optional[Dict[str, Any]] = None
) -> Segmentation: ...
def recognize(
    view: Points, db: Union[ModelDb, PathLike], clutter: str = "auto", coarse: str = "patches", top: int = 5
) -> Dict[str, Any]: ...
def scan(
    model: PathLike,
    sensor: str = "pinhole",
    size: Optional[Sequence[int]] = None,
    spacing: Optional[float] = None,
    noise: str = "none",
    sigma: Optional[float] = None,
    seed: int = 1,
    world_from_sensor: Optional[npt.ArrayLike] = None,
    view: Optional[Sequence[float]] = None,
    unit: Optional[str] = None,
) -> Scan: ...
def part_names() -> List[str]: ...
