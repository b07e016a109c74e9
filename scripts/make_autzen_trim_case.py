#!/usr/bin/env python3
"""Make the "Autzen trim" map-only case from real data: PDAL's `autzen_trim.laz` (110,000 real
aerial LiDAR returns with intensity and RGB, south of Autzen Stadium, NAD83(HARN) Lambert
Conformal Conic in international feet) in a made-up pole-mounted sensor's frame.

This is the denser, other part of the Autzen area on which levelling was degrees off in a
newcomer's try (issue 36); `benches/common/align_cases.rs` reads it and makes more poses from
it. The conventions are make_autzen_scenario.py's: pyproj from the WKT to EPSG:4979 (always_xy),
z in feet taken as the WGS 84 ellipsoidal height, R_enu_from_lidar = Rz(yaw) Ry(pitch) Rx(roll).

Output: tests/fixtures/autzen_trim_sensor/cloud.laz (LAS 1.2 point format 3, 1 mm, intensity,
RGB and classification kept, no CRS) and truth.json (lidar_to_ecef, the sensor, the pole's base).

    python3 scripts/make_autzen_trim_case.py [--data /work/shared/data]

Needs pyproj (3.7.2), laspy (2.7.0) with lazrs, numpy. Deterministic.
"""
import argparse
import json
import os
import sys

import laspy
import numpy as np
import pyproj

# One convention for both scenarios: the fixture script's rotations.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_autzen_scenario import rot_enu_from_ecef, rot_enu_from_lidar  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(os.path.dirname(HERE), "tests", "fixtures", "autzen_trim_sensor")
FT = 0.3048
# The pole: the ground-class return nearest this spot (the middle of the trimmed area), the
# sensor 1.96 m up, tilted 1.44° (the newcomer's pose).
POLE_SPOT_LAT, POLE_SPOT_LON = 44.05075, -123.07120
MOUNT_HEIGHT_M = 1.96
YAW_DEG, PITCH_DEG, ROLL_DEG = 118.0, -1.2, 0.8


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="/work/shared/data")
    args = ap.parse_args()
    src = laspy.read(os.path.join(args.data, "pointclouds", "autzen_trim.laz"))
    wkt = open(os.path.join(args.data, "autzen", "autzen-srs.wkt")).read()
    t = pyproj.Transformer.from_crs(pyproj.CRS.from_wkt(wkt), "EPSG:4979", always_xy=True)
    x, y = np.asarray(src.x, dtype=float), np.asarray(src.y, dtype=float)
    lon, lat = t.transform(x, y)
    lon, lat = np.asarray(lon), np.asarray(lat)
    h = np.asarray(src.z, dtype=float) * FT
    cls = np.asarray(src.classification)

    geod = pyproj.Geod(ellps="WGS84")
    ground = np.nonzero(cls == 2)[0]
    _, _, d = geod.inv(
        np.full(len(ground), POLE_SPOT_LON), np.full(len(ground), POLE_SPOT_LAT), lon[ground], lat[ground]
    )
    pole = int(ground[np.argmin(d)])
    s_lat, s_lon, s_h = float(lat[pole]), float(lon[pole]), float(h[pole]) + MOUNT_HEIGHT_M
    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    s_ecef = np.array(to_ecef.transform(s_lon, s_lat, s_h))
    ecef = np.c_[to_ecef.transform(lon, lat, h)]
    r_ee = rot_enu_from_ecef(s_lat, s_lon)
    r_el = rot_enu_from_lidar(YAW_DEG, PITCH_DEG, ROLL_DEG)
    lidar = ((ecef - s_ecef) @ r_ee.T) @ r_el

    os.makedirs(OUT, exist_ok=True)
    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.scales = np.array([0.001, 0.001, 0.001])
    hdr.offsets = np.array([0.0, 0.0, 0.0])
    hdr.system_identifier = "tiepoint scenario"
    hdr.generating_software = "make_autzen_trim_case.py"
    out = laspy.LasData(hdr)
    q = np.round(lidar / 0.001)
    out.X, out.Y, out.Z = (q[:, k].astype(np.int32) for k in range(3))
    out.intensity = np.asarray(src.intensity)
    out.classification = cls
    out.gps_time = np.asarray(src.gps_time)
    out.red, out.green, out.blue = np.asarray(src.red), np.asarray(src.green), np.asarray(src.blue)
    out.write(os.path.join(OUT, "cloud.laz"))

    m = np.eye(4)
    m[:3, :3] = r_ee.T @ r_el
    m[:3, 3] = s_ecef
    truth = {
        "what": "autzen_trim.laz in a made-up pole-mounted sensor's frame (scripts/make_autzen_trim_case.py)",
        "sensor": {
            "lat_deg": s_lat,
            "lon_deg": s_lon,
            "h_m": s_h,
            "yaw_deg": YAW_DEG,
            "pitch_deg": PITCH_DEG,
            "roll_deg": ROLL_DEG,
            "mount_height_m": MOUNT_HEIGHT_M,
        },
        "pole_base": {"index": pole, "lat_deg": s_lat, "lon_deg": s_lon, "h_m": float(h[pole])},
        "lidar_to_ecef": m.tolist(),
        "pyproj_version": pyproj.__version__,
        "proj_version": pyproj.proj_version_str,
    }
    with open(os.path.join(OUT, "truth.json"), "w") as f:
        json.dump(truth, f, indent=1)
        f.write("\n")
    print(f"pole {pole} at {s_lat:.7f}, {s_lon:.7f}, ground {h[pole]:.2f} m; {len(lidar)} points")


if __name__ == "__main__":
    main()
