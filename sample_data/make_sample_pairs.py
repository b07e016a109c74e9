#!/usr/bin/env python3
"""Reference pairs for a simulated site at N McCarran Blvd & Evans Ave, Reno NV (the
dissertation's case study): two VLP-32C sensors on the NE and SW corners with known poses,
GNSS-surveyed features around them, two basemap clicks and one mis-click.

All geodesy is PROJ's (pyproj), independent of tiepoint's own code, so fitting these files
checks tiepoint end to end. Deterministic; regenerate with

    pip install pyproj==3.7.2
    python3 sample_data/make_sample_pairs.py

Writes sample_data/{ne,sw}_pairs.csv and sample_data/{ne,sw}_truth.json.
"""
import json
import math
import os
import random

import pyproj

HERE = os.path.dirname(os.path.abspath(__file__))
# Intersection centre; the ground is ~1370 m above the WGS 84 ellipsoid.
CENTRE = (39.544560, -119.809000, 1370.0)
GNSS_SIGMA_H, GNSS_SIGMA_V = 0.010, 0.015   # survey rover, 1 sigma (Trimble R2 class)
CLICK_SIGMA = 0.02                          # picking the feature in the cloud, 1 sigma
MAP_SIGMA_H = 0.30                          # clicking on an orthophoto, 1 sigma


def topocentric(lat0, lon0, h0):
    return pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}")


to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


def rpy_matrix(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), radians; maps LiDAR axes into ENU."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]


def matvec(m, v):
    return [sum(m[r][c] * v[c] for c in range(3)) for r in range(3)]


def transpose(m):
    return [[m[c][r] for c in range(3)] for r in range(3)]


def matmul(a, b):
    return [[sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


def enu_from_ecef_rotation(lat, lon):
    sl, cl = math.sin(math.radians(lat)), math.cos(math.radians(lat))
    so, co = math.sin(math.radians(lon)), math.cos(math.radians(lon))
    return [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]]


# Features in the intersection's ENU frame (metres): kind, E, N, height above ground.
# Roads run N-S (McCarran) and E-W (Evans); corners at |E|, |N| ~ 11 m.
FEATURES = [
    ("signal pole NE", 10.2, 10.8, 0.0), ("signal pole NW", -10.5, 10.1, 0.0),
    ("signal pole SE", 10.9, -10.4, 0.0), ("signal pole SW", -10.1, -10.9, 0.0),
    ("light pole N1", 12.4, 36.0, 0.0), ("light pole N2", -12.6, 58.5, 0.0),
    ("light pole S1", 12.2, -41.0, 0.0), ("light pole S2", -12.5, -63.0, 0.0),
    ("light pole E1", 38.0, 12.3, 0.0), ("light pole W1", -44.0, -12.4, 0.0),
    ("stop sign E", 22.5, -8.6, 0.0), ("stop sign W", -24.0, 8.8, 0.0),
    ("speed sign N", -9.0, 30.5, 0.0), ("speed sign S", 9.2, -28.0, 0.0),
    ("building corner NE", 30.0, 31.0, 0.0), ("building corner NW", -33.5, 27.0, 0.0),
    ("building corner SE", 27.5, -34.0, 0.0), ("building corner SW", -29.0, -30.5, 0.0),
    ("kerb corner NE", 14.8, 14.5, 0.15), ("kerb corner SW", -15.0, -14.6, 0.15),
    ("hydrant E", 48.0, -13.0, 0.0), ("hydrant W", -52.0, 13.5, 0.0),
    ("cabinet NE", 16.5, 19.0, 0.0), ("cabinet SW", -18.0, -17.5, 0.0),
    ("bollard N", 3.0, 24.0, 0.0), ("bollard S", -3.0, -22.0, 0.0),
]

SENSORS = {
    # name: (E, N offset from the centre, height above ground, roll, pitch, yaw in degrees)
    "ne": (11.6, 11.9, 2.74, 0.9, -1.6, 213.0),
    "sw": (-11.8, -11.5, 2.83, -0.7, 1.2, 38.5),
}
RANGE_M = 70.0


def main():
    rng = random.Random(2021)
    centre_frame = topocentric(*CENTRE)
    for name, (se, sn, height, roll_d, pitch_d, yaw_d) in SENSORS.items():
        lon_s, lat_s, h_s = centre_frame.transform(se, sn, height, direction="INVERSE")
        sensor_frame = topocentric(lat_s, lon_s, h_s)
        r_enu_from_lidar = rpy_matrix(*(math.radians(a) for a in (roll_d, pitch_d, yaw_d)))
        r_lidar_from_enu = transpose(r_enu_from_lidar)

        rows = []
        visible = []
        for label, fe, fn, fh in FEATURES:
            lon, lat, h = centre_frame.transform(fe, fn, fh, direction="INVERSE")
            enu_s = sensor_frame.transform(lon, lat, h)
            if math.hypot(enu_s[0], enu_s[1]) > RANGE_M:
                continue
            visible.append((label, lat, lon, h, enu_s))
        for k, (label, lat, lon, h, enu_s) in enumerate(visible):
            lidar = matvec(r_lidar_from_enu, enu_s)
            lidar = [v + rng.gauss(0.0, CLICK_SIGMA) for v in lidar]
            if k < 2:
                # Basemap clicks: no height, 0.3 m horizontal error; kept as check points.
                source, role, sig_h, sig_v, with_h = "map", "check", MAP_SIGMA_H, None, False
            elif k in (5, 11):
                source, role, sig_h, sig_v, with_h = "gnss", "check", GNSS_SIGMA_H, GNSS_SIGMA_V, True
            else:
                source, role, sig_h, sig_v, with_h = "gnss", "fit", GNSS_SIGMA_H, GNSS_SIGMA_V, True
            de, dn = rng.gauss(0.0, sig_h), rng.gauss(0.0, sig_h)
            du = rng.gauss(0.0, sig_v) if sig_v else 0.0
            if k == 8:
                # A mis-click: the operator picked the neighbouring pole top, 1.6 m away.
                lidar = [lidar[0] + 1.3, lidar[1] - 0.9, lidar[2] + 0.2]
            # Survey error applied on the ground, through the sensor's frame.
            lon_m, lat_m, h_m = sensor_frame.transform(
                enu_s[0] + de, enu_s[1] + dn, enu_s[2] + du, direction="INVERSE")
            rows.append({
                "id": f"{name.upper()}{k + 1:02d}", "label": label,
                "x": lidar[0], "y": lidar[1], "z": lidar[2],
                "lat": lat_m, "lon": lon_m, "h": h_m if with_h else None,
                "source": source, "enabled": "true",
                "sigma_h": sig_h, "sigma_v": sig_v, "role": role,
            })

        with open(os.path.join(HERE, f"{name}_pairs.csv"), "w") as f:
            f.write(f"# Simulated reference pairs, sensor {name.upper()} at N McCarran Blvd & Evans Ave, Reno NV.\n")
            f.write("# LiDAR x y z: metres in the Velodyne frame (+y away from the cable, +z up).\n")
            f.write("# lat lon: WGS 84 degrees; h: ellipsoidal height, metres (empty for basemap clicks).\n")
            f.write("# Made by sample_data/make_sample_pairs.py; truth in the matching _truth.json.\n")
            f.write("id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role\n")
            for r in rows:
                vals = [r["id"], r["label"], f"{r['x']:.4f}", f"{r['y']:.4f}", f"{r['z']:.4f}",
                        f"{r['lat']:.10f}", f"{r['lon']:.10f}",
                        "" if r["h"] is None else f"{r['h']:.4f}", r["source"], r["enabled"],
                        f"{r['sigma_h']}", "" if r["sigma_v"] is None else f"{r['sigma_v']}", r["role"]]
                f.write(",".join(vals) + "\n")

        # Truth: ecef_from_lidar = [R_ecef_from_enu(sensor) R_enu_from_lidar | ECEF(sensor)].
        x0, y0, z0 = to_ecef.transform(lon_s, lat_s, h_s)
        r_ecef = matmul(transpose(enu_from_ecef_rotation(lat_s, lon_s)), r_enu_from_lidar)
        ecef_from_lidar = [r_ecef[0] + [x0], r_ecef[1] + [y0], r_ecef[2] + [z0], [0.0, 0.0, 0.0, 1.0]]
        truth = {
            "sensor": {"lat_deg": lat_s, "lon_deg": lon_s, "h_m": h_s,
                       "roll_deg": roll_d, "pitch_deg": pitch_d, "yaw_deg": yaw_d,
                       "height_above_ground_m": height},
            "ecef_from_lidar": ecef_from_lidar,
            "mis_click_id": f"{name.upper()}09",
            "noise": {"click_sigma_m": CLICK_SIGMA, "gnss_sigma_h_m": GNSS_SIGMA_H,
                      "gnss_sigma_v_m": GNSS_SIGMA_V, "map_sigma_h_m": MAP_SIGMA_H},
        }
        with open(os.path.join(HERE, f"{name}_truth.json"), "w") as f:
            json.dump(truth, f, indent=2)
            f.write("\n")
        print(name, len(rows), "pairs")


if __name__ == "__main__":
    main()
