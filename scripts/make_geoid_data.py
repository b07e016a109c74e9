#!/usr/bin/env python3
"""The EGM96 geoid grid tiepoint bundles, and the PROJ references its test compares with.

EGM96 (NGA/NASA, public domain) as the 15-arc-minute grid PROJ uses, `egm96_15.gtx`, from
Debian's `proj-data` package. Re-run to regenerate both files:

    apt-get download proj-data && dpkg -x proj-data_*.deb proj-data
    pip install pyproj==3.7.2 numpy
    python3 scripts/make_geoid_data.py proj-data/usr/share/proj/egm96_15.gtx

Writes
- crates/tiepoint-core/data/egm96_15.f32: the grid's undulations as little-endian f32, rows
  from 90°S to 90°N every 0.25°, 1440 columns from 180°W every 0.25° (the column after
  179.75°E is 180°W again) — the GTX file's values in the GTX file's order, without its
  header;
- tests/fixtures/geoid_egm96_proj.csv: PROJ's undulation (vgridshift with that grid,
  bilinear) at 1,000 random points, the grid's nodes near the poles and the antimeridian,
  and some named places.
"""
import csv
import os
import random
import struct
import sys

import numpy as np
import pyproj

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
gtx = sys.argv[1] if len(sys.argv) > 1 else "/usr/share/proj/egm96_15.gtx"
raw = open(gtx, "rb").read()
lat0, lon0, dlat, dlon = struct.unpack(">4d", raw[:32])
rows, cols = struct.unpack(">2i", raw[32:40])
assert (lat0, lon0, dlat, dlon, rows, cols) == (-90.0, -180.0, 0.25, 0.25, 721, 1440), (
    lat0, lon0, dlat, dlon, rows, cols)
grid = np.frombuffer(raw[40:], dtype=">f4").reshape(rows, cols)
out = os.path.join(ROOT, "crates/tiepoint-core/data/egm96_15.f32")
with open(out, "wb") as f:
    f.write(grid.astype("<f4").tobytes())

shift = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 "
    "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
    f"+step +proj=vgridshift +grids={os.path.abspath(gtx)} +multiplier=1 "
    "+step +proj=unitconvert +xy_in=rad +xy_out=deg +step +proj=axisswap +order=2,1"
)
rng = random.Random(20261215)
points = [
    (44.0565089, -123.0691500),  # Autzen stadium, Eugene OR
    (39.529612, -119.8138),  # Reno NV (the sample site's city)
    (27.9881, 86.9250),  # Everest
    (-8.0, 147.0),  # New Guinea (a high of the geoid)
    (4.7, 78.8),  # south of India (its low)
    (51.4779, -0.0015),  # Greenwich
    (-33.8568, 151.2153),  # Sydney
]
for lat in [-90.0, -89.9, -89.75, 0.0, 89.75, 89.9, 90.0]:
    for lon in [-180.0, -179.999, -179.875, 0.0, 179.75, 179.875, 179.999, 180.0]:
        points.append((lat, lon))
for _ in range(1000):
    points.append((rng.uniform(-90, 90), rng.uniform(-180, 180)))
with open(os.path.join(ROOT, "tests/fixtures/geoid_egm96_proj.csv"), "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["lat_deg", "lon_deg", "undulation_m"])
    for lat, lon in points:
        _, _, h = shift.transform(lat, lon, 0.0)
        w.writerow([repr(lat), repr(lon), repr(h)])
print(f"wrote {out} ({os.path.getsize(out)} bytes) and {len(points)} reference points")
