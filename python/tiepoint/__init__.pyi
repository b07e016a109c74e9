"""Type stubs of the tiepoint package (the Rust extension and its Python wrappers)."""

import os
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, os.PathLike[str]]
__version__: str

class TiepointError(Exception):
    """A file, a calibration or an argument tiepoint cannot use; the message says which."""

class Source:
    """An opened capture or point-cloud file; ``len()`` is its number of frames."""

    def __len__(self) -> int: ...
    @property
    def path(self) -> str: ...
    @property
    def format(self) -> str: ...
    @property
    def is_capture(self) -> bool: ...
    @property
    def warnings(self) -> List[str]: ...
    def frames(self) -> List[Dict[str, Any]]:
        """index, points, start_time_us, end_time_us, time_is_utc, sensor per frame."""
    def frame(self, k: int) -> Dict[str, np.ndarray]:
        """x, y, z (float64) and intensity, ring, azimuth_deg, time_us, return when known."""

class Calibration:
    """A validated LiDAR -> Earth calibration document and its mappings."""

    @staticmethod
    def load(path: PathLike) -> "Calibration": ...
    @staticmethod
    def from_json(text: str, origin: str = "<string>") -> "Calibration": ...
    def to_json(self) -> str: ...
    @property
    def model(self) -> str: ...
    @property
    def lidar_frame(self) -> str: ...
    @property
    def origin(self) -> Tuple[float, float, float]: ...
    @property
    def sensor(self) -> Dict[str, float]: ...
    @property
    def rmse_m(self) -> Dict[str, Optional[float]]: ...
    @property
    def warnings(self) -> List[str]: ...
    @property
    def ecef_from_lidar(self) -> npt.NDArray[np.float64]: ...
    @property
    def enu_from_lidar(self) -> npt.NDArray[np.float64]: ...
    @property
    def utm_epsg(self) -> int: ...
    def to_geodetic(self, xyz: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(N, 3) LiDAR metres -> (N, 3) longitude, latitude (deg), ellipsoidal height (m)."""
    def to_enu(self, xyz: npt.ArrayLike) -> npt.NDArray[np.float64]: ...
    def to_utm(self, xyz: npt.ArrayLike) -> npt.NDArray[np.float64]: ...

def open(
    path: PathLike,
    *,
    model: Optional[str] = None,
    laser_table: Optional[PathLike] = None,
    port: Optional[int] = None,
    ros: bool = False,
    metadata: Optional[PathLike] = None,
    topic: Optional[str] = None,
) -> Source: ...
def frame_table(source: Source, k: int) -> Any:
    """Frame k as a pyarrow.Table."""
def fit(
    pairs: Any,
    model: str = "rigid",
    *,
    origin: Optional[Tuple[float, float, float]] = None,
    sensor_height: Optional[float] = None,
    ground_orthometric: Optional[float] = None,
    ground_ellipsoidal: Optional[float] = None,
    scale: bool = False,
    lidar_frame: str = "velodyne",
    level: Optional[PathLike] = None,
) -> Calibration: ...
def align(
    path: PathLike,
    *,
    basemap: str,
    near: Tuple[float, float],
    radius_m: float = 50.0,
    pairs: Optional[PathLike] = None,
    sensor_height: Optional[float] = None,
    ground_orthometric: Optional[float] = None,
    ground_ellipsoidal: Optional[float] = None,
    level: bool = True,
    frames: Any = None,
    model: Optional[str] = None,
    laser_table: Optional[PathLike] = None,
    port: Optional[int] = None,
    ros: bool = False,
    metadata: Optional[PathLike] = None,
    topic: Optional[str] = None,
) -> Tuple[Calibration, Dict[str, Any]]: ...
def autopair(
    path: PathLike,
    *,
    pairs: PathLike,
    survey: PathLike,
    frames: Any = None,
    min_confidence: float = 0.5,
    fit_model: str = "rigid",
    model: Optional[str] = None,
    laser_table: Optional[PathLike] = None,
    port: Optional[int] = None,
    ros: bool = False,
    metadata: Optional[PathLike] = None,
    topic: Optional[str] = None,
) -> Dict[str, Any]: ...
def apply(
    calibration: Union[Calibration, PathLike],
    input: PathLike,
    output: PathLike,
    frames: Any = None,
    crs: str = "wgs84",
    *,
    progress: Optional[Callable[[int, int], Any]] = None,
    model: Optional[str] = None,
    laser_table: Optional[PathLike] = None,
    port: Optional[int] = None,
    ros: bool = False,
    metadata: Optional[PathLike] = None,
    topic: Optional[str] = None,
) -> int: ...
