"""The package against the CLI and PROJ: the same decoders, mappings, fits and sentences."""

import json
import os
import warnings

import numpy as np
import pandas as pd
import pytest
from pyproj import CRS, Transformer

import tiepoint
from conftest import FIXTURES, ROOT, SITE

OUSTER = FIXTURES / "ouster" / "OS-1-32-G_v2.1.1_1024x10.pcap"
HESAI = FIXTURES / "hesai" / "xt32"  # a ROS 2 bag of Pandar XT32 packets


def extracted(cli, tmp_path, capture, frame, *options):
    """`tiepoint extract --frame K -o F.csv` read back as columns."""
    out = tmp_path / f"{capture.name}-{frame}.csv"
    cli("extract", capture, "--frame", frame, "-o", out, *options)
    table = pd.read_csv(out)
    return {name: table[name].to_numpy(dtype=float) for name in table.columns}


@pytest.mark.parametrize("capture", [SITE / "ne.pcap", OUSTER, HESAI], ids=["velodyne", "ouster", "hesai-ros2-bag"])
def test_frames_equal_tiepoint_extract(cli, tmp_path, capture):
    source = tiepoint.open(capture)
    assert len(source) >= 1 and source.is_capture
    k = min(1, len(source) - 1)
    frame = source.frame(k)
    reference = extracted(cli, tmp_path, capture, k)
    n = len(reference["x"])
    assert n > 1000
    for axis in "xyz":
        assert frame[axis].dtype == np.float64 and len(frame[axis]) == n
        # The CSV has 4 decimals.
        np.testing.assert_allclose(frame[axis], reference[axis], atol=5.1e-5, rtol=0)
    for name, atol in [("intensity", 0), ("ring", 0), ("azimuth_deg", 5.1e-4), ("time_us", 5.1e-4), ("return", 0)]:
        if name in frame:
            np.testing.assert_allclose(frame[name].astype(float), reference[name], atol=atol, rtol=0)
        else:
            assert np.isnan(reference[name]).all(), name
    assert frame["ring"].dtype == np.uint16
    meta = source.frames()
    assert len(meta) == len(source)
    assert meta[k]["points"] == n
    assert source.frame(-1)["x"].shape == source.frame(len(source) - 1)["x"].shape


def test_ros_frame_and_options_are_the_clis(cli, tmp_path):
    source = tiepoint.open(SITE / "ne.pcap", ros=True)
    frame = source.frame(0)
    reference = extracted(cli, tmp_path, SITE / "ne.pcap", 0, "--ros")
    np.testing.assert_allclose(frame["x"], reference["x"], atol=5.1e-5, rtol=0)
    # An option that is not for the file is said, not ignored.
    table = next((ROOT / "crates" / "tiepoint-cloud" / "src" / "hesai" / "calibration").glob("*.csv"))
    s = tiepoint.open(SITE / "ne.pcap", laser_table=table)
    assert any("laser_table=" in w and "was not used" in w for w in s.warnings), s.warnings
    # Metadata makes it an Ouster capture, which this is not: said, with the packets found.
    with pytest.raises(tiepoint.TiepointError, match="Ouster metadata"):
        tiepoint.open(SITE / "ne.pcap", metadata=OUSTER.with_suffix(".json"))


def lidar_points(n=20000, seed=7):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-80, 80, n), rng.uniform(-80, 80, n), rng.uniform(-8, 4, n)])


def test_to_geodetic_equals_tiepoint_apply_and_pyproj(cli, tmp_path, calibrations):
    cal = tiepoint.Calibration.load(calibrations["ne"])
    source = tiepoint.open(SITE / "ne.pcap")
    f = source.frame(0)
    xyz = np.column_stack([f["x"], f["y"], f["z"]])
    mapped = cal.to_geodetic(xyz)
    assert mapped.shape == xyz.shape and mapped.dtype == np.float64
    out = tmp_path / "frame0.csv"
    cli("apply", "--calib", calibrations["ne"], SITE / "ne.pcap", "--frames", "0..1", "-o", out)
    ref = pd.read_csv(out)
    # The CSV has 1e-9° and 0.1 mm.
    np.testing.assert_allclose(mapped[:, 0], ref["lon_deg"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(mapped[:, 1], ref["lat_deg"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(mapped[:, 2], ref["h_m"], atol=1.01e-4, rtol=0)

    # PROJ: the ECEF matrix, then EPSG:4978 -> EPSG:4979.
    pts = lidar_points()
    m = cal.ecef_from_lidar
    ecef = pts @ m[:3, :3].T + m[:3, 3]
    to_geo = Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)
    lon, lat, h = to_geo.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])
    ours = cal.to_geodetic(pts)
    np.testing.assert_allclose(ours[:, 0], lon, atol=1e-9, rtol=0)
    np.testing.assert_allclose(ours[:, 1], lat, atol=1e-9, rtol=0)
    np.testing.assert_allclose(ours[:, 2], h, atol=1e-5, rtol=0)

    # UTM through PROJ, ENU through the matrix; float32 input and strided views too.
    to_utm = Transformer.from_crs("EPSG:4979", CRS.from_epsg(cal.utm_epsg).to_3d(), always_xy=True)
    e, n, hu = to_utm.transform(lon, lat, h)
    utm = cal.to_utm(pts)
    np.testing.assert_allclose(utm[:, 0], e, atol=1e-4, rtol=0)
    np.testing.assert_allclose(utm[:, 1], n, atol=1e-4, rtol=0)
    np.testing.assert_allclose(utm[:, 2], hu, atol=1e-5, rtol=0)
    enu = cal.to_enu(pts)
    me = cal.enu_from_lidar
    np.testing.assert_allclose(enu, pts @ me[:3, :3].T + me[:3, 3], atol=1e-9, rtol=0)
    p32 = pts.astype(np.float32)
    np.testing.assert_allclose(cal.to_geodetic(p32), cal.to_geodetic(p32.astype(np.float64)), atol=0, rtol=0)
    fortran = np.asfortranarray(pts)
    np.testing.assert_array_equal(cal.to_geodetic(fortran), ours)
    # A packed record's field: a stride of 25 bytes, unaligned; converted, not misread.
    rec = np.zeros(len(pts), dtype=[("xyz", "<f8", 3), ("tag", "u1")])
    rec["xyz"] = pts
    np.testing.assert_array_equal(cal.to_geodetic(rec["xyz"]), ours)
    np.testing.assert_array_equal(cal.to_geodetic(pts[::2]), ours[::2])
    np.testing.assert_array_equal(cal.to_geodetic(pts[:10].tolist()), ours[:10])
    assert cal.to_geodetic(np.empty((0, 3))).shape == (0, 3)


def test_fit_equals_tiepoint_fit(cli, calibrations):
    pairs = ROOT / "sample_data" / "ne_pairs.csv"
    ours = tiepoint.fit(pairs)
    theirs = json.loads(calibrations["ne"].read_text())
    assert json.loads(ours.to_json()) == theirs
    # A DataFrame and the CSV text give the same document.
    frame = pd.read_csv(pairs, comment="#", dtype={"id": str, "label": str, "source": str})
    assert json.loads(tiepoint.fit(frame).to_json()) == theirs
    assert json.loads(tiepoint.fit(pairs.read_text()).to_json()) == theirs
    loaded = tiepoint.Calibration.load(calibrations["ne"])
    assert loaded.model == "rigid" and loaded.lidar_frame == "velodyne"
    assert 0 < loaded.rmse_m["horizontal"] < 1.0
    lat, lon, h = loaded.origin
    assert abs(lat - 39.5) < 1 and abs(lon + 119.8) < 1
    assert set(loaded.sensor) >= {"lat_deg", "lon_deg", "h_m", "heading_deg"}
    assert tiepoint.Calibration.from_json(loaded.to_json()).to_json() == loaded.to_json()


def test_bad_input_raises_with_the_clis_sentences(tmp_path, calibrations):
    missing = tmp_path / "nope.pcap"
    with pytest.raises(tiepoint.TiepointError, match="nope.pcap"):
        tiepoint.open(missing)
    junk = tmp_path / "junk.pcap"
    junk.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(tiepoint.TiepointError, match="junk.pcap"):
        tiepoint.open(junk)
    # Truncated mid-packet: the frames before the cut are read, the cut is said.
    cut = tmp_path / "cut.pcap"
    cut.write_bytes((SITE / "ne.pcap").read_bytes()[:1_500_017])
    s = tiepoint.open(cut)
    assert len(s) >= 1 and s.frame(0)["x"].size > 0
    with pytest.raises(IndexError):
        s.frame(len(s))
    with pytest.raises(tiepoint.TiepointError, match="model"):
        tiepoint.open(SITE / "ne.pcap", model="VLP-99")
    with pytest.raises(tiepoint.TiepointError):
        tiepoint.Calibration.from_json("{}")
    with pytest.raises(tiepoint.TiepointError) as missing_calibration:
        tiepoint.Calibration.load(tmp_path / "missing.json")
    # The cause is said once, not once by the error and again by its source.
    said = str(missing_calibration.value)
    assert said.count("No such file") == 1, said
    with pytest.raises(tiepoint.TiepointError, match="origin or a ground height"):
        tiepoint.fit(ROOT / "sample_data" / "ne_pairs.csv", origin=(39.5, -119.8, 1370), ground_orthometric=1400)
    with pytest.raises(tiepoint.TiepointError, match="origin="):
        tiepoint.fit(ROOT / "sample_data" / "ne_pairs.csv", origin=(39.5, -119.8, 1e7))
    cal = tiepoint.Calibration.load(calibrations["ne"])
    with pytest.raises(tiepoint.TiepointError, match=r"\(N, 3\)"):
        cal.to_geodetic(np.zeros((4, 2)))
    with pytest.raises(tiepoint.TiepointError):
        cal.to_geodetic("not numbers")
    # A mistyped coordinate is named with its line, never a hang.
    text = (ROOT / "sample_data" / "ne_pairs.csv").read_text().splitlines()
    rows = [i for i, l in enumerate(text) if l and not l.startswith("#") and not l.startswith("id,")]
    fields = text[rows[2]].split(",")
    fields[5] = "3950.1"  # a latitude without its decimal point
    text[rows[2]] = ",".join(fields)
    # Comments count: the line is the text's own.
    with pytest.raises(tiepoint.TiepointError, match=f"line {rows[2] + 1}:"):
        tiepoint.fit("\n".join(text) + "\n")
    with pytest.raises(tiepoint.TiepointError, match="model"):
        tiepoint.fit(ROOT / "sample_data" / "ne_pairs.csv", model="projective")
    with pytest.raises(tiepoint.TiepointError, match="sensor_height="):
        tiepoint.fit(ROOT / "sample_data" / "ne_pairs.csv", model="horizontal", sensor_height=1e6)
    with pytest.raises(tiepoint.TiepointError, match=r"\.parquet"):
        tiepoint.apply(cal, SITE / "ne.pcap", tmp_path / "out.txt")
    with pytest.raises(tiepoint.TiepointError, match="frames"):
        tiepoint.apply(cal, SITE / "ne.pcap", tmp_path / "out.csv", frames="5..2")
    assert not (tmp_path / "out.csv").exists()
    # Hostile bytes: every file raises or opens; none crashes the interpreter.
    rng = np.random.default_rng(1)
    head = (SITE / "ne.pcap").read_bytes()[:4096]
    for i in range(40):
        data = bytearray(head)
        for j in rng.integers(0, len(data), 64):
            data[j] = rng.integers(0, 256)
        path = tmp_path / f"fuzz{i}.pcap"
        path.write_bytes(bytes(data[: rng.integers(1, len(data))]))
        try:
            s = tiepoint.open(path)
            for k in range(len(s)):
                s.frame(k)
        except tiepoint.TiepointError:
            pass


def test_apply_progress_and_cancel(tmp_path, calibrations):
    cal = tiepoint.Calibration.load(calibrations["ne"])
    seen = []
    n = tiepoint.apply(cal, SITE / "ne.pcap", tmp_path / "all.csv", progress=lambda k, p: seen.append((k, p)))
    assert n > 0 and seen and seen[-1][1] == n

    def stop(k, points):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        tiepoint.apply(cal, SITE / "ne.pcap", tmp_path / "stopped.parquet", progress=stop)
    assert not (tmp_path / "stopped.parquet").exists()
    assert not [p for p in os.listdir(tmp_path) if "partial" in p]


def test_track_tables_map_row_by_row(tmp_path, calibrations, cli):
    table = tmp_path / "tracks.csv"
    table.write_text("track,x,y,z\n1,10.5,2.0,-1.5\n2,-3.25,40.0,0.5\n")
    cal = tiepoint.Calibration.load(calibrations["ne"])
    assert tiepoint.apply(cal, table, tmp_path / "py.csv") == 2
    cli("apply", "--calib", calibrations["ne"], table, "-o", tmp_path / "cli.csv")
    assert (tmp_path / "py.csv").read_text() == (tmp_path / "cli.csv").read_text()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tiepoint.apply(cal, SITE / "ne.pcap", tmp_path / "w.csv", frames=range(0, 1))
    # Rows that cannot be mapped are left out with the CLI's warning; capture options refused.
    table.write_text("track,x,y,z\n1,10.5,2.0,-1.5\n2,nan,40.0,0.5\n")
    with pytest.warns(UserWarning, match="line 3"):
        assert tiepoint.apply(cal, table, tmp_path / "py2.csv") == 1
    with pytest.raises(tiepoint.TiepointError, match="is a table"):
        tiepoint.apply(cal, table, tmp_path / "py3.csv", frames=(0, 1))


def test_align_equals_tiepoint_align_and_refuses_in_words(cli, tmp_path):
    """`tiepoint.align` places the sample site's NE capture on its imagery as the CLI does,
    and a cloud on the imagery of another place raises the CLI's sentence."""
    near = (39.54456, -119.809)
    out = tmp_path / "ne.json"
    cli(
        "align", SITE / "ne.pcap", "--basemap", SITE / "tiles", "--near", f"{near[0]},{near[1]}",
        "--level", "--ground-ellipsoidal", "1370", "-o", out,
    )
    theirs = json.loads(out.read_text())
    cal, info = tiepoint.align(
        SITE / "ne.pcap", basemap=SITE / "tiles", near=near, ground_ellipsoidal=1370.0
    )
    ours = json.loads(cal.to_json())
    for k in ("lat_deg", "lon_deg", "h_m", "heading_deg"):
        assert ours["sensor"][k] == pytest.approx(theirs["sensor"][k], abs=1e-9), k
    assert 0 < info["sigma_east_m"] < 0.1 and 0 < info["sigma_yaw_deg"] < 0.1
    assert info["pairs_csv"].count("\n") == 13  # the header and 12 image pairs
    with pytest.raises(tiepoint.TiepointError, match="give two map pairs"):
        tiepoint.align(
            SITE / "ne.pcap",
            basemap=FIXTURES / "autzen" / "autzen_ortho_z14-18.mbtiles",
            near=(44.0567, -123.0688),
        )


def test_fit_levels_from_a_capture_as_the_cli_does(cli, tmp_path):
    pairs = SITE / "ne_starter_pairs.csv"
    out = tmp_path / "levelled.json"
    cli("fit", "--pairs", pairs, "--model", "horizontal", "--sensor-height", "2.89",
        "--level-from", SITE / "ne.pcap", "-o", out)
    theirs = json.loads(out.read_text())
    ours = json.loads(
        tiepoint.fit(pairs, "horizontal", sensor_height=2.89, level=SITE / "ne.pcap").to_json()
    )
    assert ours["levelling"]["roll_deg"] == pytest.approx(theirs["levelling"]["roll_deg"], abs=1e-12)
    assert ours["enu_from_lidar"] == theirs["enu_from_lidar"]


def test_autopair_finds_what_tiepoint_autopair_finds(cli, tmp_path):
    """`tiepoint.autopair` on the sample site's NE capture from its five starter pairs: the
    CLI's finds, to the same confidences, and pairs that fit."""
    starters, survey = SITE / "ne_starter_pairs.csv", SITE / "survey.csv"
    out = tmp_path / "found.csv"
    theirs = json.loads(
        cli("autopair", "--pairs", starters, "--survey", survey, SITE / "ne.pcap", "-o", out,
            "--json").stdout
    )
    ours = tiepoint.autopair(SITE / "ne.pcap", pairs=starters, survey=survey)
    assert len(ours["accepted"]) >= 30
    assert [p["id"] for p in ours["accepted"]] == [p["id"] for p in theirs["accepted"]]
    for a, b in zip(ours["accepted"], theirs["accepted"]):
        assert a["confidence"] == pytest.approx(b["confidence"], abs=1e-12)
        assert a["lidar_m"] == pytest.approx(b["lidar_m"], abs=1e-9)
    assert ours["pairs_csv"] == out.read_text()
    cal = json.loads(tiepoint.fit(ours["pairs_csv"]).to_json())
    assert len(cal["pairs"]) == 5 + len(ours["accepted"])
    with pytest.raises(tiepoint.TiepointError, match="between 0 and 1"):
        tiepoint.autopair(SITE / "ne.pcap", pairs=starters, survey=survey, min_confidence=2)
    with pytest.raises(tiepoint.TiepointError, match="not within its"):
        tiepoint.autopair(SITE / "ne.pcap", pairs=starters, survey=survey, frames="5000..")
    # The capture options of `open`: the model given is the one detected, so the same finds;
    # one that does not fit the capture is a sentence.
    same = tiepoint.autopair(SITE / "ne.pcap", pairs=starters, survey=survey, model="VLP-32C")
    assert [p["id"] for p in same["accepted"]] == [p["id"] for p in ours["accepted"]]
    with pytest.raises(tiepoint.TiepointError):
        tiepoint.autopair(SITE / "ne.pcap", pairs=starters, survey=survey, model="no-such")
