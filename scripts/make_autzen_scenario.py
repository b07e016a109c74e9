#!/usr/bin/env python3
"""Make the "Autzen roadside sensor" test scenario from real data.

Input: PDAL's Autzen test data (BSD, see LICENSE.PDAL.txt): `autzen-thin-srs.las` (real aerial
LiDAR, 10,653 points with RGB, a user-defined NAD83(HARN) Lambert Conformal Conic CRS in
international feet, z in feet), its WKT `autzen-srs.wkt`, and the orthophoto of the same area as
Web Mercator XYZ tiles `autzen_ortho_xyz/18/{x}/{y}.jpg` (the LAS colours were sampled from it).

Output: tests/fixtures/autzen_sensor/
  cloud.las          the same points, in the same order, in a made-up pole-mounted sensor's frame
                     (metres; LAS 1.2 point format 2: RGB kept, intensity 0, no CRS / GeoKeys).
  truth.json         the sensor pose, LiDAR -> ECEF matrix, 8 pairing features, 20 check points.
  imagery_check.json the orthophoto-alignment figures (written only when Pillow is installed).
  README.md          what all this is, the conventions, the figures, the licence.
  LICENSE.PDAL.txt   the data's licence, copied.

The scenario's truth (internally consistent by construction, and stated in truth.json):
  * horizontal: each LAS point's (x, y) in feet goes through pyproj
    Transformer.from_crs(<autzen-srs.wkt>, "EPSG:4979", always_xy=True) to WGS 84 lon/lat; the
    operation PROJ picks is checked against EXPECTED_OPERATION below (the script stops if another
    PROJ picks another one: the truth would move by ~1.3 m).
  * vertical: h = z * 0.3048, TAKEN AS the WGS 84 ellipsoidal height (the real z is orthometric
    in feet; the scenario simply declares it ellipsoidal so that every number is consistent).
  * geodetic -> ECEF with pyproj (EPSG:4979 -> EPSG:4978), ECEF -> local ENU at the sensor
    (ellipsoidal normal), ENU -> sensor frame by the inverse of the mounting rotation.
  * mounting: R_enu_from_lidar = Rz(yaw) . Ry(pitch) . Rx(roll) (right-handed, degrees) -- the
    convention of tiepoint-core's `pose` module, so a correct fit reports these very angles:
    yaw = angle of the LiDAR +x axis from East, counter-clockwise (towards North); pitch about
    the rotated y axis; roll about the LiDAR x axis. p_enu = R_enu_from_lidar . p_lidar.
  * the sensor (LiDAR origin) is 6.0 m straight up (ellipsoidal normal) from a ground-class LAS
    point on the north kerb of the road south of Autzen Stadium (the pole's base).

Deterministic: fixed seed, fixed LAS creation date, floats written with repr(). Run from anywhere:

    python3 scripts/make_autzen_scenario.py [--data /work/shared/data/autzen]
    # with `pip install pillow` it also re-does the orthophoto check (imagery_check.json);
    # without Pillow it keeps the committed imagery_check.json and says so.

Needs pyproj (3.7.2 used), laspy (2.7.0), numpy; Pillow only for the imagery check.
"""
import argparse
import datetime
import hashlib
import json
import math
import os
import shutil
import sys

import laspy
import numpy as np
import pyproj

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
OUT = os.path.join(REPO, "tests", "fixtures", "autzen_sensor")
DEFAULT_DATA = "/work/shared/data/autzen"

SEED = 20261215
FT = 0.3048  # international foot, m

# The pole's base: the ground-class (2) LAS point nearest this spot (north kerb of the road
# south of Autzen Stadium, at the crosswalk below the south entrance plaza).
POLE_SPOT_LAT, POLE_SPOT_LON = 44.05651, -123.06915
EXPECTED_POLE_INDEX = 4104
MOUNT_HEIGHT_M = 6.0
YAW_DEG, PITCH_DEG, ROLL_DEG = 37.0, 1.5, -0.8

# The operation PROJ 9.5.1 (pyproj 3.7.2) picks for this WKT -> EPSG:4979, with always_xy.
EXPECTED_OPERATION = "NAD83(HARN) to WGS 84 (3)"

# Pairing-feature selection (see select_features): octants, rings, thresholds.
FEATURE_MIN_M, FEATURE_SPLIT_M, FEATURE_MAX_M = 20.0, 130.0, 250.0
PEAK_RADIUS_M = 12.0  # a feature is higher than every other point within this radius
GROUND_K = 5  # local ground: median height of the 5 nearest ground-class points (horizontally)
MIN_ABOVE_GROUND_M = 2.5
MIN_SEPARATION_M = 50.0
# Descriptions written after looking at each selected point on the orthophoto (z18).
FEATURE_WHAT = {
    7720: "top of the stadium's south grandstand / press box (~41 m up; the photo draws it ~30 m north-east of here)",
    7438: "top of the stadium bowl's outer wall, east side, by the south-east concourse (~8 m up)",
    7802: "south edge of the flat roof of the low building south-east of the entrance plaza (~3 m up)",
    7581: "crown of a tree in the woods south-east, beyond the gravel car park",
    6479: "crown of a tree on the creek bank south of the road",
    4446: "crown of a lone tree clump in the meadow south-west",
    4246: "crown of a tree on the creek bank west of the footbridge",
    4253: "east edge of the indoor practice facility's roof (~21 m up)",
}
FEATURE_RULE = (
    "In each compass octant around the sensor (45° sectors centred on N, NE, ..., NW) the most "
    f"prominent local height peak: a point higher than every other point within {PEAK_RADIUS_M:.0f} m "
    f"horizontally (with at least one there), standing at least {MIN_ABOVE_GROUND_M} m above its local "
    f"ground (the median height of the {GROUND_K} nearest ground-class points), its prominence being "
    "its height above the highest of those neighbours. For a spread of distances the rings alternate: "
    f"the N, E, S, W octants take a peak {FEATURE_MIN_M:.0f}-{FEATURE_SPLIT_M:.0f} m from the sensor, the "
    f"NE, SE, SW, NW octants one {FEATURE_SPLIT_M:.0f}-{FEATURE_MAX_M:.0f} m away (the other ring when "
    f"that one has none). Octants in the order N, NE, E, ...; a peak within {MIN_SEPARATION_M:.0f} m of "
    "a feature already chosen is skipped; ties go to the lower index. Distances and bearings are "
    "horizontal, in the ENU plane at the sensor."
)
N_CHECK_POINTS = 20  # = the cells of CHECK_GRID
CHECK_GRID = (5, 4)  # cells along the LAS x (easting) and y (northing) of the source rectangle

CHECK_RULE = (
    "The source LAS rectangle (its x, y) cut into a %d x %d grid; in each cell one point drawn with "
    "numpy default_rng(seed), never a pairing feature or the pole's base." % CHECK_GRID
)
CREATION_DATE = datetime.date(2026, 12, 15)
IMAGERY_ZOOM = 18
IMAGERY_SAMPLES = 500
IMAGERY_SEARCH_PX = 10


# ----------------------------------------------------------------------------------------------
def rot_enu_from_lidar(yaw_deg, pitch_deg, roll_deg):
    """Rz(yaw) . Ry(pitch) . Rx(roll), angles in degrees (tiepoint-core pose.rs convention)."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]])
    return rz @ ry @ rx


def rot_enu_from_ecef(lat_deg, lon_deg):
    """Rows: East, North, Up unit vectors (ellipsoidal normal) in ECEF."""
    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    return np.array(
        [
            [-math.sin(lo), math.cos(lo), 0.0],
            [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
            [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
        ]
    )


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        h.update(f.read())
    return h.hexdigest()


def pairwise_within(p, q, radius):
    """For each row of p, indices of rows of q within `radius` (horizontal, 2-D)."""
    out = []
    for a in range(0, len(p), 512):
        d = np.hypot(p[a : a + 512, None, 0] - q[None, :, 0], p[a : a + 512, None, 1] - q[None, :, 1])
        out.extend(np.nonzero(row <= radius)[0] for row in d)
    return out


# ----------------------------------------------------------------------------------------------
def to_geodetic(src, wkt):
    crs = pyproj.CRS.from_wkt(wkt)
    t = pyproj.Transformer.from_crs(crs, "EPSG:4979", always_xy=True)
    x, y = np.asarray(src.x, dtype=float), np.asarray(src.y, dtype=float)
    h = np.asarray(src.z, dtype=float) * FT
    lon, lat, h_out = t.transform(x, y, h)
    op = t.get_last_used_operation()
    if EXPECTED_OPERATION not in op.description:
        sys.exit(f"PROJ chose '{op.description}', not '{EXPECTED_OPERATION}': the truth would move")
    if not np.array_equal(h_out, h):
        sys.exit("the transformation changed the heights")
    # The recorded pipeline alone reproduces it (so truth.json's string is the whole story).
    # (3-D: the Helmert step acts at the point's height, ~1e-4 mm per 300 m; then pops it back.)
    lon2, lat2, _ = pyproj.Transformer.from_pipeline(op.definition).transform(x, y, h)
    if max(np.abs(lon2 - lon).max(), np.abs(lat2 - lat).max()) > 1e-12:
        sys.exit("the recorded pipeline does not reproduce the transformation")
    # The alternative PROJ also offers ("(1)", a null shift, accuracy 2 m): for the imagery check.
    null = None
    for cand in pyproj.transformer.TransformerGroup(crs, "EPSG:4979", always_xy=True).transformers:
        if "NAD83(HARN) to WGS 84 (1)" in cand.description:
            null = cand
            break
    return lon, lat, h, op, null


def select_features(e, n, h, dist, az, ground_h):
    """The 8 pairing features: in each compass octant (N, NE, ..., NW: 45° sectors centred on
    those bearings) the most prominent local height peak, where a peak is a point higher than
    every other point within PEAK_RADIUS_M (and with at least one such neighbour), standing at
    least MIN_ABOVE_GROUND_M above its local ground, and its prominence is its height above the
    highest of those neighbours. Rings alternate for a spread of distances: the N, E, S, W
    octants take a peak 20-130 m from the sensor, the NE, SE, SW, NW octants one 130-250 m away
    (each falls back to the other ring when its own has none). A peak within MIN_SEPARATION_M
    of an already chosen feature (octants taken in order N, NE, E, ...) is skipped. Ties: lower
    index."""
    pts = np.c_[e, n]
    cand = np.nonzero((dist >= FEATURE_MIN_M) & (dist <= FEATURE_MAX_M))[0]
    nbrs = pairwise_within(pts[cand], pts, PEAK_RADIUS_M)
    peaks = []
    for i, k in zip(cand, nbrs):
        k = k[k != i]
        if len(k) == 0 or not np.isfinite(ground_h[i]):
            continue
        if h[i] <= h[k].max() or h[i] - ground_h[i] < MIN_ABOVE_GROUND_M:
            continue
        peaks.append((int(i), float(h[i] - h[k].max())))
    chosen = []
    for octant in range(8):
        centre = 45.0 * octant
        near_first = octant % 2 == 0
        in_oct = [(i, p) for i, p in peaks if (az[i] - centre + 22.5) % 360.0 < 45.0]
        rings = [
            [(i, p) for i, p in in_oct if dist[i] < FEATURE_SPLIT_M],
            [(i, p) for i, p in in_oct if dist[i] >= FEATURE_SPLIT_M],
        ]
        if not near_first:
            rings.reverse()
        pick = None
        for ring in rings:
            ring = [
                (i, p)
                for i, p in ring
                if all(math.hypot(e[i] - e[j], n[i] - n[j]) >= MIN_SEPARATION_M for j, _ in chosen)
            ]
            if ring:
                pick = min(ring, key=lambda ip: (-ip[1], ip[0]))
                break
        if pick is None:
            sys.exit(f"no pairing feature in octant {centre}°")
        chosen.append((pick[0], pick[1]))
    return chosen


def select_check_points(src_x, src_y, exclude, rng):
    """20 check points: the source rectangle (LAS x, y) cut into a 5 x 4 grid; one point drawn
    (seeded) in each cell, never a pairing feature or the pole's base."""
    nx, ny = CHECK_GRID
    x0, x1, y0, y1 = src_x.min(), src_x.max(), src_y.min(), src_y.max()
    cx = np.minimum(((src_x - x0) / (x1 - x0) * nx).astype(int), nx - 1)
    cy = np.minimum(((src_y - y0) / (y1 - y0) * ny).astype(int), ny - 1)
    picks = []
    for j in range(ny):
        for i in range(nx):
            members = [int(k) for k in np.nonzero((cx == i) & (cy == j))[0] if int(k) not in exclude]
            picks.append(members[int(rng.integers(len(members)))])
    assert len(picks) == N_CHECK_POINTS
    return picks


# ----------------------------------------------------------------------------------------------
def imagery_check(data, lon, lat, rgb, null_lonlat, rng, probe_ids):
    """Compare each sampled point's LAS colour with the orthophoto pixel at its truth lon/lat."""
    from PIL import Image  # only here: the rest of the script needs no Pillow
    import PIL

    z = IMAGERY_ZOOM
    world = 256.0 * 2**z
    tiles = {}

    def tile(tx, ty):
        if (tx, ty) not in tiles:
            p = os.path.join(data, "autzen_ortho_xyz", str(z), str(tx), f"{ty}.jpg")
            tiles[(tx, ty)] = np.asarray(Image.open(p).convert("RGB"), dtype=float) if os.path.exists(p) else None
        return tiles[(tx, ty)]

    def pixel(px, py):
        # Pixel (i, j) of the global z-level image covers [i, i+1) x [j, j+1); j counted from
        # the north; tile = floor(/256).
        i, j = math.floor(px), math.floor(py)
        t = tile(i // 256, j // 256)
        return None if t is None else t[j % 256, i % 256]

    def bilinear(px, py):
        u, v = px - 0.5, py - 0.5  # pixel centres at i + 0.5
        i, j = math.floor(u), math.floor(v)
        a, b = u - i, v - j
        q = [pixel(i + di + 0.5, j + dj + 0.5) for dj in (0, 1) for di in (0, 1)]
        if any(c is None for c in q):
            return None
        return (q[0] * (1 - a) + q[1] * a) * (1 - b) + (q[2] * (1 - a) + q[3] * a) * b

    def web_mercator_px(lo, la):
        x = (lo + 180.0) / 360.0 * world
        y = (1.0 - np.log(np.tan(np.radians(la)) + 1.0 / np.cos(np.radians(la))) / math.pi) / 2.0 * world
        return x, y

    # The pixel maths agrees with PROJ's EPSG:3857.
    merc = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    mx, my = merc.transform(lon[:100], lat[:100])
    r_eq = 2 * math.pi * 6378137.0
    px_p, py_p = (np.asarray(mx) / r_eq + 0.5) * world, (0.5 - np.asarray(my) / r_eq) * world
    px_f, py_f = web_mercator_px(lon[:100], lat[:100])
    assert max(np.abs(px_p - px_f).max(), np.abs(py_p - py_f).max()) < 1e-4

    idx = np.sort(rng.choice(len(lon), IMAGERY_SAMPLES, replace=False))
    res_m = 2 * math.pi * 6378137.0 / world * math.cos(math.radians(float(np.mean(lat[idx]))))

    def analyse(lo, la):
        px, py = web_mercator_px(lo[idx], la[idx])

        def cost(dx, dy, sampler):
            d = []
            for k in range(len(idx)):
                c = sampler(px[k] + dx, py[k] + dy)
                if c is not None:
                    d.append(np.abs(c - rgb[idx[k]]).mean())
            return float(np.mean(d)), len(d)

        at0, used = cost(0, 0, pixel)
        grid = {}
        for dy in range(-IMAGERY_SEARCH_PX, IMAGERY_SEARCH_PX + 1):
            for dx in range(-IMAGERY_SEARCH_PX, IMAGERY_SEARCH_PX + 1):
                grid[(dx, dy)] = cost(dx, dy, pixel)[0]
        (bx, by), best = min(grid.items(), key=lambda kv: (kv[1], abs(kv[0][0]) + abs(kv[0][1])))
        fine = {}
        for sy in range(-10, 11):
            for sx in range(-10, 11):
                fx, fy = bx + sx / 10.0, by + sy / 10.0
                fine[(fx, fy)] = cost(fx, fy, bilinear)[0]
        (fx, fy), fbest = min(fine.items(), key=lambda kv: kv[1])
        ring10 = [v for (dx, dy), v in grid.items() if max(abs(dx), abs(dy)) == IMAGERY_SEARCH_PX]
        return {
            "points_compared": used,
            "mean_abs_diff_at_truth": at0,
            "mean_abs_diff_at_truth_bilinear": cost(0, 0, bilinear)[0],
            "best_offset_px": [bx, by],
            "best_offset_m_east_north": [bx * res_m, -by * res_m],
            "mean_abs_diff_at_best": best,
            "subpixel_best_offset_px": [fx, fy],
            "subpixel_best_offset_m_east_north": [fx * res_m, -fy * res_m],
            "mean_abs_diff_at_subpixel_best": fbest,
            "mean_abs_diff_at_10px_ring": float(np.mean(ring10)),
        }

    truth = analyse(lon, lat)
    null = analyse(*null_lonlat) if null_lonlat is not None else None

    # Relief-displacement probe: the press box's highest returns against its white roof.
    ppx, ppy = web_mercator_px(lon[probe_ids], lat[probe_ids])
    frac = {}
    for dy in range(-80, 81, 2):
        for dx in range(-80, 81, 2):
            v = [pixel(a + dx, b + dy) for a, b in zip(ppx, ppy)]
            frac[(dx, dy)] = float(np.mean([c is not None and c.mean() > 180 for c in v]))
    top = max(frac.values())
    at_top = np.array([k for k, v in frac.items() if v == top], dtype=float)
    cdx, cdy = at_top.mean(axis=0)
    relief = {
        "what": "the %d returns >= 35 m above local ground within 150 m of the cloud's highest point "
        "(the stadium's south grandstand / press box); the fraction of them on bright (mean RGB > 180) "
        "pixels, i.e. on the white press-box roof as the photo draws it, for shifts of +-80 px (step 2); "
        "the shift given is the centroid of the shifts reaching the highest fraction" % len(probe_ids),
        "points": int(len(probe_ids)),
        "fraction_bright_at_truth": frac[(0, 0)],
        "fraction_bright_at_best": top,
        "best_shift_px": [float(cdx), float(cdy)],
        "best_shift_m_east_north": [float(cdx * res_m), float(-cdy * res_m)],
        "best_shift_m": float(math.hypot(cdx, cdy) * res_m),
        "mean_height_above_ground_m": None,
    }
    shuffled = float(np.mean(np.abs(rgb[idx] - rgb[rng.permutation(idx)]).mean(axis=1)))
    return {
        "what": "for each sampled LAS point, |orthophoto pixel (z%d XYZ tile, nearest pixel) at the "
        "truth lon/lat + offset - the point's LAS RGB|, averaged over R, G, B (0-255) and the points; "
        "offset searched over +-%d px (integer, nearest pixel), then +-1 px around the best in 0.1 px "
        "steps with bilinear sampling. An offset (dE, dN) means the imagery that best matches the "
        "LAS colours lies dE east, dN north of the truth position. Pixel (i, j) covers "
        "[i, i+1) x [j, j+1) of the global 256*2^z Web Mercator image, j from the north."
        % (IMAGERY_ZOOM, IMAGERY_SEARCH_PX),
        "seed": SEED,
        "samples": IMAGERY_SAMPLES,
        "zoom": z,
        "ground_resolution_m_per_px": res_m,
        "pillow_version": PIL.__version__,
        "truth": truth,
        "if_nad83harn_equalled_wgs84": null,
        "baseline_shuffled_colours": shuffled,
        "relief_probe": relief,
    }


# ----------------------------------------------------------------------------------------------
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA, help="folder with the Autzen data (default %(default)s)")
    args = ap.parse_args()
    data = args.data
    las_path = os.path.join(data, "autzen-thin-srs.las")
    wkt = open(os.path.join(data, "autzen-srs.wkt")).read()
    src = laspy.read(las_path)
    npts = len(src.points)
    cls = np.asarray(src.classification)
    rgb = np.c_[src.red, src.green, src.blue].astype(float)
    src_x, src_y = np.asarray(src.x, dtype=float), np.asarray(src.y, dtype=float)

    lon, lat, h, op, null_t = to_geodetic(src, wkt)

    # --- the sensor ---------------------------------------------------------------------------
    geod = pyproj.Geod(ellps="WGS84")
    ground = np.nonzero(cls == 2)[0]
    _, _, d_spot = geod.inv(np.full(len(ground), POLE_SPOT_LON), np.full(len(ground), POLE_SPOT_LAT), lon[ground], lat[ground])
    pole = int(ground[np.argmin(d_spot)])
    assert pole == EXPECTED_POLE_INDEX, pole
    s_lat, s_lon, s_h = float(lat[pole]), float(lon[pole]), float(h[pole]) + MOUNT_HEIGHT_M

    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    s_ecef = np.array(to_ecef.transform(s_lon, s_lat, s_h))
    ecef = np.c_[to_ecef.transform(lon, lat, h)]
    r_ee = rot_enu_from_ecef(s_lat, s_lon)
    r_el = rot_enu_from_lidar(YAW_DEG, PITCH_DEG, ROLL_DEG)
    enu = (ecef - s_ecef) @ r_ee.T
    lidar = enu @ r_el  # p_lidar = R_enu_from_lidar^T p_enu, row-wise

    lidar_to_ecef = np.eye(4)
    lidar_to_ecef[:3, :3] = r_ee.T @ r_el
    lidar_to_ecef[:3, 3] = s_ecef
    lidar_to_enu = np.eye(4)
    lidar_to_enu[:3, :3] = r_el
    y_axis = r_el[:, 1]
    heading = math.degrees(math.atan2(y_axis[0], y_axis[1])) % 360.0

    # --- cloud.las ----------------------------------------------------------------------------
    os.makedirs(OUT, exist_ok=True)
    hdr = laspy.LasHeader(point_format=2, version="1.2")
    hdr.scales = np.array([0.001, 0.001, 0.001])
    hdr.offsets = np.array([0.0, 0.0, 0.0])
    hdr.system_identifier = "tiepoint scenario"
    hdr.generating_software = "make_autzen_scenario.py"
    hdr.creation_date = CREATION_DATE
    out = laspy.LasData(hdr)
    q = np.round(lidar / 0.001)
    assert np.abs(q).max() < 2**31
    out.X, out.Y, out.Z = (q[:, k].astype(np.int32) for k in range(3))
    out.intensity = np.zeros(npts, dtype=np.uint16)
    out.return_number = np.asarray(src.return_number)
    out.number_of_returns = np.asarray(src.number_of_returns)
    out.classification = cls
    out.red, out.green, out.blue = np.asarray(src.red), np.asarray(src.green), np.asarray(src.blue)
    cloud_path = os.path.join(OUT, "cloud.las")
    out.write(cloud_path)

    back = laspy.read(cloud_path)
    assert len(back.vlrs) == 0 and back.header.point_format.id == 2 and len(back.points) == npts
    assert np.array_equal(np.asarray(back.red), np.asarray(src.red))
    lid_q = np.c_[np.asarray(back.x), np.asarray(back.y), np.asarray(back.z)].astype(float)

    # --- round trip: cloud.las -> lidar_to_ecef -> pyproj ECEF -> geodetic vs the truth ---------
    ecef_back = lid_q @ lidar_to_ecef[:3, :3].T + lidar_to_ecef[:3, 3]
    to_geo = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)
    lon_b, lat_b, h_b = to_geo.transform(ecef_back[:, 0], ecef_back[:, 1], ecef_back[:, 2])
    _, _, d_horiz = geod.inv(lon, lat, lon_b, lat_b)
    d_vert = np.abs(h_b - h)
    d_3d = np.hypot(d_horiz, d_vert)
    quant = np.linalg.norm(lid_q - lidar, axis=1)
    round_trip = {
        "what": "cloud.las coordinates (as read back, 1 mm quantisation) -> lidar_to_ecef -> pyproj "
        "EPSG:4978->EPSG:4979, against the truth lat/lon/h of every point",
        "points": npts,
        "max_horizontal_m": float(d_horiz.max()),
        "max_vertical_m": float(d_vert.max()),
        "max_3d_m": float(d_3d.max()),
        "rms_3d_m": float(np.sqrt(np.mean(d_3d**2))),
        "max_quantisation_m": float(quant.max()),
        "within_1mm": bool(d_3d.max() < 1e-3),
    }
    if not round_trip["within_1mm"]:
        sys.exit(f"round trip failed: {round_trip}")

    # --- features -----------------------------------------------------------------------------
    e, n = enu[:, 0], enu[:, 1]
    dist = np.hypot(e, n)
    az = np.degrees(np.arctan2(e, n)) % 360.0  # compass bearing from the sensor (ENU at the sensor)
    pts = np.c_[e, n]
    ground_h = np.full(npts, np.nan)
    need = np.nonzero(dist <= FEATURE_MAX_M + PEAK_RADIUS_M)[0]

    def local_ground(ids):
        for i in ids:
            k = ground[ground != i]
            d = np.hypot(e[k] - e[i], n[k] - n[i])
            ground_h[i] = np.median(h[k[np.argsort(d, kind="stable")[:GROUND_K]]])

    local_ground(need)
    chosen = select_features(e, n, h, dist, az, ground_h)
    feature_ids = [i for i, _ in chosen]
    if sorted(feature_ids) != sorted(FEATURE_WHAT):
        sys.exit(f"the selection changed ({feature_ids}): look at the new points and update FEATURE_WHAT")
    rng = np.random.default_rng(SEED)
    check_ids = select_check_points(src_x, src_y, set(feature_ids) | {pole}, rng)
    local_ground(np.array(check_ids))

    def record(i, what, extra=None):
        r = {
            "index": int(i),
            "lidar": [float(v) for v in lid_q[i]],
            "lat_deg": float(lat[i]),
            "lon_deg": float(lon[i]),
            "h_m": float(h[i]),
            "what": what,
            "distance_m": float(dist[i]),
            "azimuth_deg": float(az[i]),
            "above_local_ground_m": None if not np.isfinite(ground_h[i]) else float(h[i] - ground_h[i]),
            "rgb": [int(v) for v in rgb[i]],
        }
        if extra:
            r.update(extra)
        return r

    octants = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]
    features = [
        record(i, FEATURE_WHAT[i], {"octant": octants[k], "prominence_m": p}) for k, (i, p) in enumerate(chosen)
    ]

    def check_what(i):
        g = ground_h[i]
        above = "" if not np.isfinite(g) else f", {h[i] - g:.1f} m above local ground"
        return ("ground return (class 2)" if cls[i] == 2 else "non-ground return") + above

    checks = [record(i, check_what(i)) for i in check_ids]

    # --- map view / bounding box ----------------------------------------------------------------
    work_lat = np.r_[lat[feature_ids], s_lat]
    work_lon = np.r_[lon[feature_ids], s_lon]
    map_view = {
        "lat_deg": float((work_lat.min() + work_lat.max()) / 2),
        "lon_deg": float((work_lon.min() + work_lon.max()) / 2),
        "zoom": 17,
        "what": "centre of the box around the sensor and the 8 pairing features; z17 shows them all "
        "(z15 the whole cloud)",
    }
    bbox = {
        "min_lat_deg": float(lat.min()),
        "min_lon_deg": float(lon.min()),
        "max_lat_deg": float(lat.max()),
        "max_lon_deg": float(lon.max()),
    }

    conventions = (
        "Frames: ECEF = WGS 84 geocentric (EPSG:4978), metres; geodetic = WGS 84 lat/lon/ellipsoidal "
        "height (EPSG:4979); ENU = local East-North-Up at the sensor (its origin the LiDAR origin, "
        "Up along the ellipsoidal normal); LiDAR = the sensor frame of cloud.las, metres, right-handed. "
        "p_enu = R_enu_from_lidar . p_lidar with R_enu_from_lidar = Rz(yaw) . Ry(pitch) . Rx(roll) "
        "(active, right-handed rotations about the ENU z, y, x axes; angles in degrees): yaw = angle "
        "of the LiDAR +x axis from East, counter-clockwise towards North; pitch about the rotated y "
        "axis (Ry(pitch) maps +x to (cos p, 0, -sin p): a positive pitch tips the +x axis down); "
        "roll about the LiDAR x axis. This is tiepoint-core's pose convention "
        "(crates/tiepoint-core/src/pose.rs). heading_deg = compass bearing of the LiDAR +y axis, "
        "clockwise from true North. lidar_to_ecef: p_ecef = M[:3,:3] . p_lidar + M[:3,3], row-major. "
        "Truth positions: LAS (x, y) ft -> pyproj (the pipeline below) -> WGS 84 lon/lat; "
        "h = z_ft * 0.3048 taken as the ellipsoidal height (a declared convention: the source z is "
        "really orthometric). The sensor is 6.0 m up the ellipsoidal normal from the pole base "
        "(a ground-class LAS point). distance_m / azimuth_deg: horizontal distance and compass bearing "
        "from the sensor in its ENU plane. lidar: the coordinates as stored in cloud.las (1 mm grid); "
        "lat/lon/h: the exact truth of the source point (they differ by the quantisation, < 0.9 mm)."
    )
    truth = {
        "scenario": "Autzen Stadium (Eugene, Oregon) roadside sensor: real PDAL aerial LiDAR moved into "
        "a made-up pole-mounted sensor frame; see README.md",
        "sensor": {
            "lat_deg": s_lat,
            "lon_deg": s_lon,
            "h_m": s_h,
            "yaw_deg": YAW_DEG,
            "pitch_deg": PITCH_DEG,
            "roll_deg": ROLL_DEG,
            "heading_deg": heading,
            "mount_height_m": MOUNT_HEIGHT_M,
            "ecef_m": [float(v) for v in s_ecef],
        },
        "pole_base": {
            "index": pole,
            "lat_deg": float(lat[pole]),
            "lon_deg": float(lon[pole]),
            "h_m": float(h[pole]),
            "lidar": [float(v) for v in lid_q[pole]],
            "what": "ground return on the north kerb of the road south of the stadium, at the crosswalk",
        },
        "conventions": conventions,
        "height_convention": "h_m = LAS z (international feet) * 0.3048, declared WGS 84 ellipsoidal",
        "pyproj_transformation": op.definition,
        "pyproj_transformation_name": op.description,
        "pyproj_transformation_accuracy_m": op.accuracy,
        "pyproj_version": pyproj.__version__,
        "proj_version": pyproj.proj_version_str,
        "source_crs_wkt": wkt.strip(),
        "source_las_sha256": sha256(las_path),
        "lidar_to_ecef": [[float(v) for v in row] for row in lidar_to_ecef],
        "lidar_to_enu_at_sensor": [[float(v) for v in row] for row in lidar_to_enu],
        "pairing_features": features,
        "pairing_feature_rule": FEATURE_RULE,
        "check_points": checks,
        "check_point_rule": CHECK_RULE,
        "map_view": map_view,
        "cloud_bbox": bbox,
        "round_trip": round_trip,
        "seed": SEED,
    }
    with open(os.path.join(OUT, "truth.json"), "w") as f:
        json.dump(truth, f, indent=1)
        f.write("\n")

    # --- imagery check --------------------------------------------------------------------------
    img_path = os.path.join(OUT, "imagery_check.json")
    try:
        import PIL  # noqa: F401

        have_pil = True
    except ImportError:
        have_pil = False
    if have_pil:
        null_lonlat = None
        if null_t is not None:
            nlon, nlat, _ = null_t.transform(src_x, src_y, h)
            null_lonlat = (np.asarray(nlon), np.asarray(nlat))
        top = int(np.argmax(h))
        near_top = np.nonzero(np.hypot(e - e[top], n - n[top]) <= 150.0)[0]
        local_ground(near_top)
        probe = near_top[h[near_top] - ground_h[near_top] >= 35.0]
        img = imagery_check(data, lon, lat, rgb, null_lonlat, np.random.default_rng(SEED + 1), probe)
        img["relief_probe"]["mean_height_above_ground_m"] = float(np.mean(h[probe] - ground_h[probe]))
        with open(img_path, "w") as f:
            json.dump(img, f, indent=1)
            f.write("\n")
        print("imagery check: redone")
    elif os.path.exists(img_path):
        print("imagery check: Pillow not installed, kept the committed imagery_check.json")
    img = json.load(open(img_path)) if os.path.exists(img_path) else None

    shutil.copyfile(os.path.join(data, "LICENSE.PDAL.txt"), os.path.join(OUT, "LICENSE.PDAL.txt"))
    write_readme(truth, img, cloud_path)
    print(json.dumps({"sensor": truth["sensor"], "round_trip": round_trip}, indent=1))
    for r in features:
        print(f"  feature {r['index']:5d} {r['octant']:>2} {r['distance_m']:6.1f} m az {r['azimuth_deg']:5.1f}° "
              f"+{r['above_local_ground_m']:.1f} m  {r['what']}")


def write_readme(truth, img, cloud_path):
    s = truth["sensor"]
    rt = truth["round_trip"]
    L = []
    w = L.append
    w("# Autzen roadside sensor — a test scenario from real data\n")
    w("Real aerial LiDAR of Autzen Stadium (Eugene, Oregon; PDAL's `autzen-thin-srs.las`, 10,653 points with")
    w("RGB) moved into the frame of a **made-up** pole-mounted roadside sensor, with the exact truth of")
    w("where that sensor is, so that a fit from clicked or surveyed pairs can be checked against it. The")
    w("real orthophoto of the same area (the one the LAS colours come from) is the basemap.\n")
    w("Regenerate everything (deterministic; Pillow only for the imagery check, which is otherwise kept):\n")
    w("```sh")
    w("pip install pyproj==3.7.2 laspy==2.7.0 numpy pillow   # pillow: optional")
    w("python3 scripts/make_autzen_scenario.py --data /work/shared/data/autzen")
    w("```\n")
    w("Data: PDAL test/data (`autzen-thin-srs.las`, `autzen-srs.wkt`, the orthophoto derived from")
    w("`autzen.jpg`), © Hobu, Inc., BSD licence — see `LICENSE.PDAL.txt` in this folder.\n")
    w("## Files\n")
    w("| file | what |")
    w("|---|---|")
    w(f"| `cloud.las` | LAS 1.2, point format 2, {rt['points']:,} points in the source order, sensor frame in metres (scale 0.001, offset 0), RGB as in the source (8-bit values 0–255 in the 16-bit fields), intensity 0, return numbers and classification (1/2) kept, no GPS time, no VLRs (no CRS). {os.path.getsize(cloud_path):,} bytes, sha256 `{sha256(cloud_path)}` |")
    w("| `truth.json` | sensor pose, `lidar_to_ecef`, pole base, 8 pairing features, 20 check points, map view, cloud bounding box, the PROJ pipeline, the round-trip figures |")
    w("| `imagery_check.json` | the orthophoto-alignment figures below |")
    w("| `LICENSE.PDAL.txt` | the data's licence |\n")
    w("## The sensor\n")
    w(f"- position (LiDAR origin): {s['lat_deg']:.9f}° N, {-s['lon_deg']:.9f}° W, h = {s['h_m']:.4f} m — "
      f"{s['mount_height_m']} m up the ellipsoidal normal from the pole base, LAS point {truth['pole_base']['index']} "
      f"(a ground return on the north kerb of the road south of the stadium, at the crosswalk below the south entrance plaza)")
    w(f"- attitude: yaw {s['yaw_deg']}°, pitch {s['pitch_deg']}°, roll {s['roll_deg']}° "
      f"(heading of +y {s['heading_deg']:.3f}°)\n")
    w("## Conventions (the scenario's truth)\n")
    w("- **Rotation:** `p_enu = R · p_lidar`, `R = Rz(yaw)·Ry(pitch)·Rx(roll)` — tiepoint-core's own")
    w("  convention (`crates/tiepoint-core/src/pose.rs`), so a correct fit reports these angles. yaw: angle")
    w("  of the LiDAR +x axis from East, counter-clockwise (towards North) — +x points at a compass bearing")
    w("  of about 53°; pitch about the rotated y axis (positive tips +x down); roll about the LiDAR x axis.")
    w("  ENU is the local East-North-Up frame at the sensor itself (Up = ellipsoidal normal).")
    w("- **Horizontal:** LAS (x, y) in international feet → pyproj `Transformer.from_crs(<autzen-srs.wkt>,")
    w(f"  \"EPSG:4979\", always_xy=True)`; PROJ {truth['proj_version']} picks *{EXPECTED_OPERATION}*")
    w(f"  (a Helmert shift, stated accuracy {truth['pyproj_transformation_accuracy_m']} m); its pipeline is `pyproj_transformation`")
    w("  in truth.json. The script stops if another PROJ picks another operation.")
    w("- **Heights:** `h = z_ft × 0.3048`, **declared** to be the WGS 84 ellipsoidal height. The source z is")
    w("  really orthometric (the geoid is some 20 m below the ellipsoid here); the scenario ignores that on")
    w("  purpose — every number in it is consistent with this declaration.")
    w("- geodetic → ECEF (pyproj EPSG:4979 → EPSG:4978) → ENU at the sensor → LiDAR by `Rᵀ`.")
    w("- `lidar_to_ecef`: 4×4, row-major, `p_ecef = M[:3,:3]·p_lidar + M[:3,3]`.")
    w("- In each feature/check point `lidar` is the coordinate as stored in cloud.las (1 mm grid);")
    w("  `lat_deg`/`lon_deg`/`h_m` are the exact truth of the source point. `distance_m`/`azimuth_deg`:")
    w("  horizontal distance and compass bearing from the sensor (its ENU plane).\n")
    w("## Pairing features\n")
    w(truth["pairing_feature_rule"] + "\n")
    w("| index | octant | distance m | bearing ° | above ground m | prominence m | what |")
    w("|---:|---|---:|---:|---:|---:|---|")
    for r in truth["pairing_features"]:
        w(f"| {r['index']} | {r['octant']} | {r['distance_m']:.1f} | {r['azimuth_deg']:.1f} | "
          f"{r['above_local_ground_m']:.1f} | {r['prominence_m']:.1f} | {r['what']} |")
    w("")
    w("The cloud is thin (one point per ~140 m², ~12 m apart), so a \"feature\" is a single point: the")
    w("highest return of a roof, a grandstand or a tree crown, not a crisp corner.\n")
    w("Check points: " + truth["check_point_rule"] + "\n")
    w("## Does the truth line up with the imagery?\n")
    if img is None:
        w("Not checked (run the script with Pillow installed).\n")
    else:
        t = img["truth"]
        nl = img["if_nad83harn_equalled_wgs84"]
        w(f"{img['samples']} seeded random points; for each, the z{img['zoom']} XYZ tile pixel at the truth")
        w("lat/lon (Web Mercator pixel maths, checked against PROJ's EPSG:3857; y from the north) against the")
        w(f"point's LAS RGB; mean absolute difference over R, G, B (0–255). Ground resolution "
          f"{img['ground_resolution_m_per_px']:.4f} m/px; Pillow {img['pillow_version']}.\n")
        w("| truth used | mean \\|Δ\\| at the truth | best offset (±10 px) | \\|Δ\\| there | sub-pixel best offset | \\|Δ\\| there |")
        w("|---|---:|---:|---:|---:|---:|")

        def row(name, a):
            be, bn = a["best_offset_m_east_north"]
            se, sn = a["subpixel_best_offset_m_east_north"]
            w(f"| {name} | {a['mean_abs_diff_at_truth']:.2f} | {be:+.2f} m E, {bn:+.2f} m N | "
              f"{a['mean_abs_diff_at_best']:.2f} | {se:+.2f} m E, {sn:+.2f} m N | {a['mean_abs_diff_at_subpixel_best']:.2f} |")

        row("**this scenario** (PROJ's Helmert, as above)", t)
        if nl:
            row("for comparison: NAD83(HARN) = WGS 84 (null shift)", nl)
        w("")
        w(f"For scale: {t['mean_abs_diff_at_10px_ring']:.2f} on average at a 10 px (~4.3 m) offset, "
          f"{img['baseline_shuffled_colours']:.2f} with the colours shuffled among the points.\n")
        w("The truth lines up with the orthophoto to a fraction of a pixel (< 0.5 m): the orthophoto was")
        w("warped to Web Mercator with the same NAD83(HARN) → WGS 84 Helmert shift. Had the scenario taken")
        w("NAD83(HARN) as WGS 84, the imagery would sit ~1.3 m off, which this check sees clearly.\n")
        rp = img["relief_probe"]
        tall = [r for r in truth["pairing_features"] if r["above_local_ground_m"] > 15.0]
        se, sn = rp["best_shift_m_east_north"]
        w("**What this check does not show.** The LAS colours were sampled from this very photo at each point's")
        w("(x, y), so the check confirms the datum and pixel maths of the chain, not that the photo is a true")
        w("orthophoto. It is not: elevated things are drawn displaced (relief displacement). The stadium's")
        w(f"press box (its top ~{rp['mean_height_above_ground_m']:.0f} m above the ground) is drawn "
          f"~{rp['best_shift_m']:.0f} m from where the LiDAR")
        w(f"has it: of its {rp['points']} highest returns {rp['fraction_bright_at_truth'] * 100:.0f}% fall on "
          f"its white roof in the photo as they are, {rp['fraction_bright_at_best'] * 100:.0f}% when shifted")
        w(f"{se:.0f} m E, {sn:.0f} m N. Lower roofs and trees are displaced less, roughly in proportion to their")
        w("height (by eye, the practice facility's roof edge, ~21 m up, by some 10 m); ground-level detail")
        w("should not be (not measurable here: the LiDAR has no intensity of its own to compare). So a")
        w("*map click* on the top of a tall feature is not its truth position: simulate map clicks from the")
        w("truth lat/lon, or expect metres of residual on the tall pairing features ("
          + ", ".join(f"{r['index']}: {r['above_local_ground_m']:.0f} m up" for r in tall) + ").\n")
    w("## Round trip\n")
    w(f"All {rt['points']:,} points, as read back from cloud.las (1 mm quantisation, at most "
      f"{rt['max_quantisation_m'] * 1000:.3f} mm), through `lidar_to_ecef` and pyproj EPSG:4978 → EPSG:4979,")
    w(f"against their truth lat/lon/h: max horizontal {rt['max_horizontal_m'] * 1000:.3f} mm, max vertical "
      f"{rt['max_vertical_m'] * 1000:.3f} mm, max 3-D {rt['max_3d_m'] * 1000:.3f} mm (RMS "
      f"{rt['rms_3d_m'] * 1000:.3f} mm) — within 1 mm.\n")
    with open(os.path.join(OUT, "README.md"), "w") as f:
        f.write("\n".join(L))


if __name__ == "__main__":
    main()
