"""tiepoint: georeference roadside LiDAR from Python.

Read Velodyne, Ouster and Hesai captures (pcap, ROS 2 bags) and point clouds (PCD, LAS,
LAZ, PLY, CSV, XYZ) as numpy arrays; load or fit LiDAR -> WGS 84 calibrations; map points
to longitude/latitude/height, UTM or local ENU; write CSV, LAS, LAZ or GeoParquet — with the
same decoders, checks and sentences as the ``tiepoint`` command.

    >>> import tiepoint
    >>> cal = tiepoint.Calibration.load("ne.calib.json")
    >>> src = tiepoint.open("ne.pcap")
    >>> f = src.frame(0)
    >>> lonlath = cal.to_geodetic(np.column_stack([f["x"], f["y"], f["z"]]))  # (N, 3)
    >>> tiepoint.apply(cal, "ne.pcap", "ne.parquet")   # GeoParquet 1.1, a row group per frame
"""

from __future__ import annotations

import os
from typing import Any, Callable, Optional, Union

from ._tiepoint import Calibration, Source, TiepointError, __version__
from ._tiepoint import align as _align
from ._tiepoint import apply as _apply
from ._tiepoint import autopair as _autopair
from ._tiepoint import fit as _fit
from ._tiepoint import open as _open

__all__ = [
    "Calibration",
    "Source",
    "TiepointError",
    "align",
    "apply",
    "autopair",
    "fit",
    "frame_table",
    "open",
    "__version__",
]

PathLike = Union[str, "os.PathLike[str]"]


def open(
    path: PathLike,
    *,
    model: Optional[str] = None,
    laser_table: Optional[PathLike] = None,
    port: Optional[int] = None,
    ros: bool = False,
    metadata: Optional[PathLike] = None,
    topic: Optional[str] = None,
) -> Source:
    """Open a capture or a point-cloud file and index its frames.

    Options are those of the CLI: ``model`` (VLP-16, VLP-32C, HDL-32E) when a Velodyne
    capture cannot tell; ``laser_table`` a Velodyne ros-drivers YAML or a Hesai
    angle-correction CSV; ``port`` the UDP port of one sensor among several; ``ros`` points
    in the ROS frame (+x forward); ``metadata`` an Ouster sensor's JSON (default: the
    capture's name with ``.json``); ``topic`` the topic of a ROS 2 bag. Options that do not
    apply to the file are listed in ``Source.warnings``. Raises ``TiepointError`` with the
    file and the reason when it cannot be read.
    """
    return _open(
        os.fspath(path),
        **_capture_options(model, laser_table, port, ros, metadata, topic),
    )


def frame_table(source: Source, k: int):
    """Frame ``k`` of ``source`` as a ``pyarrow.Table`` (needs pyarrow)."""
    import pyarrow as pa

    return pa.table(source.frame(k))


def _pairs_argument(pairs: Any) -> dict:
    """A path, CSV text or a DataFrame (pandas or anything with ``to_csv``) as ``fit``'s."""
    if isinstance(pairs, os.PathLike):
        return {"path": os.fspath(pairs)}
    if isinstance(pairs, str):
        return {"text": pairs} if "\n" in pairs else {"path": pairs}
    if hasattr(pairs, "to_csv"):
        return {"text": pairs.to_csv(index=False)}
    raise TiepointError(
        "pairs must be a CSV file's path, its text, or a DataFrame with the columns "
        "id,label,x,y,z,lat,lon,h,source,enabled"
    )


def fit(
    pairs: Any,
    model: str = "rigid",
    *,
    origin: Optional[tuple] = None,
    sensor_height: Optional[float] = None,
    ground_orthometric: Optional[float] = None,
    ground_ellipsoidal: Optional[float] = None,
    scale: bool = False,
    lidar_frame: str = "velodyne",
    level: Optional[PathLike] = None,
) -> Calibration:
    """Fit reference pairs into a calibration, as ``tiepoint fit`` does.

    ``pairs``: a CSV file's path, its text, or a pandas DataFrame with the columns of
    ``tiepoint fit --pairs`` (id,label,x,y,z,lat,lon,h,source,enabled[,sigma_h,sigma_v,role]).
    ``model``: rigid, similarity, affine or horizontal. ``origin``: (lat, lon, h) of the ENU
    frame (default: the pairs' centroid). Heights when no fit pair has one:
    ``ground_orthometric`` (above sea level, EGM96) or ``ground_ellipsoidal``, with
    ``sensor_height`` for the horizontal model. Raises ``TiepointError`` naming the pair and
    line that look wrong. Ctrl+C stops a long fit (KeyboardInterrupt). ``level``: a capture
    or cloud to level the sensor from (roll and pitch from its ground, for the horizontal
    model), as ``tiepoint fit --level-from``.
    """
    return _fit(
        **_pairs_argument(pairs),
        model=model,
        origin=origin,
        sensor_height=sensor_height,
        ground_orthometric=ground_orthometric,
        ground_ellipsoidal=ground_ellipsoidal,
        scale=scale,
        lidar_frame=lidar_frame,
        level=None if level is None else os.fspath(level),
    )


def align(
    path: PathLike,
    *,
    basemap: str,
    near: tuple,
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
) -> tuple:
    """Place a capture or a cloud on aerial imagery without pairs, as ``tiepoint align``.

    ``basemap``: an .mbtiles file, a folder of z/x/y tiles or a URL template; ``near``:
    (lat, lon) of roughly where the sensor is, within ``radius_m``. ``pairs``: map pairs so
    far (a pairs CSV), searched around and fitted too. Heights as in ``fit``; ``level``
    levels the sensor from its ground. Returns ``(Calibration, info)``: ``info`` holds the
    pose found with its sigma (``sigma_east_m``, ``sigma_north_m``, ``sigma_yaw_deg``), the
    score and the best other pose's, the fit's ``warnings`` and the image pairs as
    ``pairs_csv``. Raises ``TiepointError`` with a sentence when the cloud does not match
    the imagery clearly (never a confident wrong answer).
    """
    start, stop = _frame_range(frames)
    return _align(
        os.fspath(path),
        basemap=os.fspath(basemap),
        near=tuple(near),
        radius_m=radius_m,
        pairs=None if pairs is None else os.fspath(pairs),
        sensor_height=sensor_height,
        ground_orthometric=ground_orthometric,
        ground_ellipsoidal=ground_ellipsoidal,
        level=level,
        start=start,
        stop=stop,
        **_capture_options(model, laser_table, port, ros, metadata, topic),
    )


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
) -> dict:
    """Find the survey's features in a capture from a few pairs, as ``tiepoint autopair``.

    ``pairs``: the pairs so far (a pairs CSV, at least three); ``survey``: the surveyed
    points (a pairs CSV, LiDAR columns empty). ``frames``: those to search (default the
    first 10; ``"5.."`` from 5 to the end, as ``--frames``). Returns a dict as ``tiepoint
    autopair --json`` prints it — ``accepted``, ``below_confidence``, ``not_found`` and
    ``rounds`` — with every pair (given and found, source ``auto`` with a ``confidence``)
    as ``pairs_csv``, which ``fit(info["pairs_csv"])`` takes. ``model``, ``laser_table``,
    ``port``, ``ros``, ``metadata`` and ``topic`` read the capture as ``open`` does.
    """
    start, stop = _frame_range(frames)
    return _autopair(
        os.fspath(path),
        pairs=os.fspath(pairs),
        survey=os.fspath(survey),
        start=start,
        stop=stop,
        min_confidence=min_confidence,
        fit_model=fit_model,
        **_capture_options(model, laser_table, port, ros, metadata, topic),
    )


def _capture_options(model, laser_table, port, ros, metadata, topic) -> dict:
    """How to read a capture, as ``open`` takes it: the keywords every reading function passes on."""
    return {
        "model": model,
        "laser_table": None if laser_table is None else os.fspath(laser_table),
        "port": port,
        "ros": ros,
        "metadata": None if metadata is None else os.fspath(metadata),
        "topic": topic,
    }


def _frame_range(frames: Any) -> tuple:
    if frames is None:
        return None, None
    if isinstance(frames, range):
        if frames.step != 1:
            raise TiepointError("frames: a range with step 1 (frames are mapped in order)")
        return frames.start, frames.stop
    if isinstance(frames, slice):
        if frames.step not in (None, 1):
            raise TiepointError("frames: a slice with step 1 (frames are mapped in order)")
        return frames.start, frames.stop
    if isinstance(frames, str):
        a, sep, b = frames.partition("..")
        if not sep:
            raise TiepointError(f"frames `{frames}`: write A..B (B excluded), A.. or ..B")
        try:
            return (int(a) if a.strip() else None, int(b) if b.strip() else None)
        except ValueError:
            raise TiepointError(f"frames `{frames}`: write A..B (B excluded), A.. or ..B") from None
    if isinstance(frames, tuple) and len(frames) == 2:
        return frames
    raise TiepointError("frames: give range(A, B), slice(A, B), (A, B) or 'A..B'")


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
) -> int:
    """Map every point of a capture or cloud (or every row of a track table) into a file,
    as ``tiepoint apply`` does; returns the points (rows) written.

    ``output``: .csv, .las, .laz or .parquet (GeoParquet 1.1: the CSV's columns plus a WKB
    Point Z geometry, a row group per frame, the CRS as PROJJSON). ``frames``: range(A, B),
    slice(A, B), (A, B) or "A..B" (B excluded); default all. ``crs``: wgs84 (longitude,
    latitude, ellipsoidal height; EPSG:4979), utm (the origin's zone) or enu.
    ``progress(frame, points_so_far)`` is called as frames are mapped. The output is written
    atomically: on any error or Ctrl+C nothing is left at ``output``.
    """
    if not isinstance(calibration, Calibration):
        calibration = Calibration.load(os.fspath(calibration))
    start, stop = _frame_range(frames)
    return _apply(
        calibration,
        os.fspath(input),
        os.fspath(output),
        start=start,
        stop=stop,
        crs=crs,
        progress=progress,
        **_capture_options(model, laser_table, port, ros, metadata, topic),
    )

