#!/usr/bin/env python3
"""The peer for benches/apply.rs: the same mapping as `tiepoint apply` with numpy and pyproj
(read a binary PCD of x y z float32, LiDAR -> ECEF with the calibration's 4x4 matrix,
EPSG:4978 -> EPSG:4979, write lon/lat/h as .npy). Prints one JSON line: seconds, points."""
import json
import sys
import time

import numpy as np
import pyproj

pcd, calib, out = sys.argv[1:4]
start = time.perf_counter()
with open(pcd, "rb") as f:
    header = b""
    while not header.endswith(b"DATA binary\n"):
        header += f.readline()
    n = int(header.split(b"POINTS ")[1].split()[0])
    xyz = np.fromfile(f, dtype="<f4", count=3 * n).reshape(n, 3).astype(np.float64)
m = np.array(json.load(open(calib))["ecef_from_lidar"])
ecef = xyz @ m[:3, :3].T + m[:3, 3]
t = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)
lon, lat, h = t.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])
np.save(out, np.stack([lon, lat, h], axis=1))
print(json.dumps({"seconds": time.perf_counter() - start, "points": n}))
