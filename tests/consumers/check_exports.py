#!/usr/bin/env python3
"""Independent checks of tiepoint's exports and data mapping with PROJ (pyproj), laspy and
Python's XML parser. Called by tests/exports.rs with a folder holding:

  lidar.csv            x,y,z LiDAR points (the input)
  pdal.json            the PDAL pipeline export
  mapped_wgs84.csv     tiepoint apply --crs wgs84 output (lon_deg,lat_deg,h_m,x,y,z,...)
  mapped_utm.csv       tiepoint apply --crs utm output
  mapped.las, mapped.laz   tiepoint apply LAS/LAZ output (EPSG:4979)
  calib.kml            the KML export (altitudes above sea level, EGM96)
  utm_epsg.txt         the UTM EPSG code tiepoint chose

Prints one line per check and exits non-zero on the first failure.
    pip install pyproj==3.7.2 laspy==2.7.0 lazrs
"""
import csv
import json
import os
import sys
import xml.etree.ElementTree as ET

import laspy
import pyproj

d = sys.argv[1]


def fail(msg):
    print("FAIL", msg)
    sys.exit(1)


def rows(name):
    with open(os.path.join(d, name)) as f:
        r = csv.DictReader(f)
        return list(r)


lidar = [(float(r["x"]), float(r["y"]), float(r["z"])) for r in rows("lidar.csv")]

# PDAL: filters.transformation's 16 numbers are row-major and multiply column vectors; then
# filters.reprojection EPSG:4978 -> EPSG:4979. Done here with pyproj, compared with apply.
pipeline = json.load(open(os.path.join(d, "pdal.json")))["pipeline"]
stages = {s["type"]: s for s in pipeline if isinstance(s, dict)}
m = [float(v) for v in stages["filters.transformation"]["matrix"].split()]
if len(m) != 16:
    fail("PDAL matrix does not have 16 numbers")
rep = stages["filters.reprojection"]
if (rep["in_srs"], rep["out_srs"]) != ("EPSG:4978", "EPSG:4979"):
    fail(f"PDAL reprojection is {rep['in_srs']} -> {rep['out_srs']}")
to_geo = pyproj.Transformer.from_crs(rep["in_srs"], rep["out_srs"], always_xy=True)
mapped = rows("mapped_wgs84.csv")
worst_deg = worst_h = 0.0
for (x, y, z), r in zip(lidar, mapped):
    X = m[0] * x + m[1] * y + m[2] * z + m[3]
    Y = m[4] * x + m[5] * y + m[6] * z + m[7]
    Z = m[8] * x + m[9] * y + m[10] * z + m[11]
    lon, lat, h = to_geo.transform(X, Y, Z)
    worst_deg = max(worst_deg, abs(lon - float(r["lon_deg"])), abs(lat - float(r["lat_deg"])))
    worst_h = max(worst_h, abs(h - float(r["h_m"])))
print(f"pdal+pyproj vs apply: {len(lidar)} points, worst {worst_deg:.2e} deg, {worst_h * 1e3:.3f} mm in height")
if worst_deg > 2e-9 or worst_h > 1e-3:
    fail("PDAL pipeline (via pyproj) and tiepoint apply disagree")

# UTM: pyproj's EPSG:326zz of the same lon/lat.
epsg = int(open(os.path.join(d, "utm_epsg.txt")).read())
to_utm = pyproj.Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True)
worst = 0.0
for g, u in zip(mapped, rows("mapped_utm.csv")):
    e, n = to_utm.transform(float(g["lon_deg"]), float(g["lat_deg"]))
    worst = max(worst, abs(e - float(u["easting_m"])), abs(n - float(u["northing_m"])))
print(f"UTM EPSG:{epsg} vs pyproj: worst {worst * 1e3:.3f} mm")
if worst > 1e-3:
    fail("UTM coordinates disagree with PROJ")

# LAS / LAZ: the CRS record says EPSG:4979 and the points match the CSV to the scales.
for name in ["mapped.las", "mapped.laz"]:
    las = laspy.read(os.path.join(d, name))
    crs = las.header.parse_crs()
    if crs is None or crs.to_epsg() != 4979:
        fail(f"{name}: CRS is {crs!r}, expected EPSG:4979")
    if tuple(las.header.scales) != (1e-7, 1e-7, 0.001):
        fail(f"{name}: scales {tuple(las.header.scales)}")
    if len(las.points) != len(mapped):
        fail(f"{name}: {len(las.points)} points, the CSV has {len(mapped)}")
    wd = max(max(abs(float(a) - float(r["lon_deg"])), abs(float(b) - float(r["lat_deg"]))) for a, b, r in zip(las.x, las.y, mapped))
    wh = max(abs(float(c) - float(r["h_m"])) for c, r in zip(las.z, mapped))
    print(f"{name}: EPSG:{crs.to_epsg()}, {len(las.points)} points, worst {wd:.1e} deg, {wh * 1e3:.2f} mm")
    if wd > 1.01e-7 or wh > 1.01e-3:
        fail(f"{name}: coordinates differ from the CSV beyond the scales")

# KML: well-formed, the KML 2.2 namespace, coordinates lon,lat,alt; altitudes absolute above
# mean sea level (EGM96): the LiDAR's altitude is its ellipsoidal height (in its description)
# minus PROJ's EGM96 undulation near the site (tests/fixtures/geoid_egm96_proj.csv, Reno).
root = ET.parse(os.path.join(d, "calib.kml")).getroot()
ns = {"k": "http://www.opengis.net/kml/2.2"}
if root.tag != "{http://www.opengis.net/kml/2.2}kml":
    fail(f"KML root is {root.tag}")
coords = [c.text.split() for c in root.iterfind(".//k:coordinates", ns)]
modes = {m.text for m in root.iterfind(".//k:altitudeMode", ns)}
for cs in coords:
    for c in cs:
        lon, lat, _alt = (float(v) for v in c.split(","))
        if not (-180 <= lon <= 180 and -90 <= lat <= 90) or abs(lat) < abs(lon) * 0.1:
            fail(f"KML coordinate {c} is not lon,lat,alt")
print(f"KML: {len(coords)} geometries, altitude modes {sorted(modes)}")
if modes != {"absolute"}:
    fail("KML altitude mode: every pair of the sample calibration has a height")
lidar_mark = next(p for p in root.iterfind(".//k:Placemark", ns) if p.find("k:name", ns).text == "LiDAR")
h_ell = float(lidar_mark.find("k:description", ns).text.split("h ")[1].split(" m")[0])
alt = float(lidar_mark.find(".//k:coordinates", ns).text.split(",")[2])
fixture = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "geoid_egm96_proj.csv")
reno = next(r for r in csv.DictReader(open(fixture)) if r["lat_deg"] == "39.529612")
n_proj = float(reno["undulation_m"])
print(f"KML: LiDAR at {alt:.3f} m above sea level, {h_ell:.3f} m ellipsoidal; PROJ's EGM96 undulation near the site {n_proj:.3f} m")
# The sensor is ~2 km from the fixture's Reno point: the geoid differs by centimetres there.
if abs(alt - (h_ell - n_proj)) > 0.2:
    fail(f"KML altitude {alt} is not the ellipsoidal height {h_ell} minus the undulation {n_proj}")
print("OK")
