#!/usr/bin/env python3
"""`Calibration.to_geodetic` on 10 M points beside numpy + pyproj, in the same run.

    python3 benches/to_geodetic.py [--points 10000000] [--repeat 3]

The peer is what an analyst writes without tiepoint: the calibration's ECEF matrix applied
with numpy, then PROJ's EPSG:4978 -> EPSG:4979 (pyproj's Transformer, always_xy). Both get
the same float64 (N, 3) array; the best of `--repeat` runs of each is compared. Prints
`RATIO to_geodetic numpy-pyproj <peer seconds / ours>` and the largest difference between
the two results (degrees, metres).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from pyproj import Transformer

import tiepoint

ROOT = Path(__file__).resolve().parents[1]


def calibration() -> tiepoint.Calibration:
    return tiepoint.fit(ROOT / "sample_data" / "ne_pairs.csv")


def best(f, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cal = calibration()
    rng = np.random.default_rng(0)
    n = args.points
    xyz = np.empty((n, 3))
    xyz[:, 0] = rng.uniform(-120, 120, n)
    xyz[:, 1] = rng.uniform(-120, 120, n)
    xyz[:, 2] = rng.uniform(-8, 6, n)
    m = cal.ecef_from_lidar
    to_geo = Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)

    def peer():
        ecef = xyz @ m[:3, :3].T + m[:3, 3]
        lon, lat, h = to_geo.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])
        return np.column_stack([lon, lat, h])

    ours_s, ours = best(lambda: cal.to_geodetic(xyz), args.repeat)
    peer_s, theirs = best(peer, args.repeat)
    d = np.abs(ours - theirs).max(axis=0)
    print(f"points {n}, best of {args.repeat}")
    print(f"tiepoint Calibration.to_geodetic: {ours_s:.3f} s ({n / ours_s / 1e6:.1f} M points/s)")
    print(f"numpy + pyproj:                   {peer_s:.3f} s ({n / peer_s / 1e6:.1f} M points/s)")
    print(f"largest difference: lon {d[0]:.2e}°, lat {d[1]:.2e}°, h {d[2]:.2e} m")
    print(f"RATIO to_geodetic numpy-pyproj {peer_s / ours_s:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
