#!/usr/bin/env python3
"""An elevation layer (Terrarium PNG tiles) made from the real LiDAR ground of PDAL's Autzen
data, for the map-only scenario of tests/fixtures/autzen_sensor (issue 18).

Input: `autzen-thin-srs.las` (PDAL, BSD): its ground-class (2) points, put on WGS 84 with the
same PROJ pipeline as the scenario (tests/fixtures/autzen_sensor/truth.json,
`pyproj_transformation`), their height h = z · 0.3048 declared ellipsoidal as the scenario
declares it; the layer holds heights above sea level, H = h − N with PROJ's EGM96 undulation N
(vgridshift with Debian's egm96_15.gtx), so that H + N through tiepoint's geoid gives h back.

Output: tests/fixtures/autzen_elevation/17/{x}/{y}.png — Terrarium-encoded (R·256 + G + B/256
− 32768 m) XYZ tiles at zoom 17 (~0.86 m a pixel here) covering 300 m around the sensor; each
pixel centre's height is the inverse-distance-squared mean of the ground points within 60 m
(the thin cloud has a ground point every ~20 m; at a ground point the mean is that point).

    apt-get download proj-data && dpkg -x proj-data_*.deb proj-data
    pip install pyproj==3.7.2 laspy==2.7.0 numpy pillow
    python3 scripts/make_autzen_elevation.py --data /work/shared/data/autzen \\
        --gtx proj-data/usr/share/proj/egm96_15.gtx
"""
import argparse
import json
import math
import os

import laspy
import numpy as np
import pyproj
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
OUT = os.path.join(REPO, "tests", "fixtures", "autzen_elevation")
ZOOM = 17
RADIUS_M = 300.0
SEARCH_M = 60.0

ap = argparse.ArgumentParser()
ap.add_argument("--data", default="/work/shared/data/autzen")
ap.add_argument("--gtx", default="/usr/share/proj/egm96_15.gtx")
args = ap.parse_args()

truth = json.load(open(os.path.join(REPO, "tests/fixtures/autzen_sensor/truth.json")))
las = laspy.read(os.path.join(args.data, "autzen-thin-srs.las"))
ground = np.asarray(las.classification) == 2
x, y, z = (np.asarray(v, dtype=np.float64)[ground] for v in (las.x, las.y, las.z))
to_wgs84 = pyproj.Transformer.from_pipeline(truth["pyproj_transformation"])
lon, lat, _ = to_wgs84.transform(x, y, np.zeros_like(x))
h = z * 0.3048
geoid = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 "
    "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
    f"+step +proj=vgridshift +grids={os.path.abspath(args.gtx)} +multiplier=1 "
    "+step +proj=unitconvert +xy_in=rad +xy_out=deg +step +proj=axisswap +order=2,1"
)
_, _, n_plus = geoid.transform(lat, lon, np.zeros_like(lat))
orthometric = h - n_plus

# Ground points in a local metric plane about the sensor (equirectangular: fine over 300 m).
lat0, lon0 = truth["sensor"]["lat_deg"], truth["sensor"]["lon_deg"]
m_lat = 111_132.954 - 559.822 * math.cos(2 * math.radians(lat0))
m_lon = 111_412.84 * math.cos(math.radians(lat0))
ge = (lon - lon0) * m_lon
gn = (lat - lat0) * m_lat


def world_px(lat_deg, lon_deg, zoom):
    s = 256.0 * 2**zoom
    x = (lon_deg + 180.0) / 360.0 * s
    y = (1.0 - math.asinh(math.tan(math.radians(lat_deg))) / math.pi) / 2.0 * s
    return x, y


def lat_lon(px, py, zoom):
    s = 256.0 * 2**zoom
    lon_deg = px / s * 360.0 - 180.0
    lat_deg = np.degrees(np.arctan(np.sinh(np.pi * (1.0 - 2.0 * py / s))))
    return lat_deg, lon_deg


dlat, dlon = RADIUS_M / m_lat, RADIUS_M / m_lon
x0, y0 = world_px(lat0 + dlat, lon0 - dlon, ZOOM)
x1, y1 = world_px(lat0 - dlat, lon0 + dlon, ZOOM)
tiles = [(tx, ty) for tx in range(int(x0 // 256), int(x1 // 256) + 1) for ty in range(int(y0 // 256), int(y1 // 256) + 1)]
worst_gap = 0.0
for tx, ty in tiles:
    i, j = np.meshgrid(np.arange(256), np.arange(256))
    plat, plon = lat_lon(tx * 256 + i + 0.5, ty * 256 + j + 0.5, ZOOM)
    pe = ((plon - lon0) * m_lon).ravel()
    pn = ((plat - lat0) * m_lat).ravel()
    out = np.empty(pe.size)
    for a in range(0, pe.size, 4096):
        d2 = (pe[a:a + 4096, None] - ge[None, :]) ** 2 + (pn[a:a + 4096, None] - gn[None, :]) ** 2
        w = np.where(d2 < SEARCH_M**2, 1.0 / np.maximum(d2, 1e-6), 0.0)
        nearest = np.argmin(d2, axis=1)
        worst_gap = max(worst_gap, float(np.sqrt(d2.min(axis=1)).max()))
        s = w.sum(axis=1)
        out[a:a + 4096] = np.where(s > 0, (w * orthometric[None, :]).sum(axis=1) / np.where(s > 0, s, 1), orthometric[nearest])
    v = np.clip(np.round((out + 32768.0) * 256.0), 0, 2**24 - 1).astype(np.uint32).reshape(256, 256)
    rgb = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=-1).astype(np.uint8)
    folder = os.path.join(OUT, str(ZOOM), str(tx))
    os.makedirs(folder, exist_ok=True)
    Image.fromarray(rgb, "RGB").save(os.path.join(folder, f"{ty}.png"), optimize=True)
base = truth["pole_base"]
print(f"{len(tiles)} tiles at zoom {ZOOM} from {ground.sum()} ground points; farthest pixel from a ground point {worst_gap:.1f} m")
print(f"pole base: {base['h_m']:.3f} m declared ellipsoidal")
