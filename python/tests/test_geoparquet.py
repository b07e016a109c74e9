"""GeoParquet from `apply`, read back by its consumers: pyarrow, GeoPandas (through
pyproj's PROJJSON reader) and DuckDB's spatial extension."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from pyproj import CRS

import tiepoint
from conftest import SITE


def duckdb_with_spatial():
    """DuckDB with the spatial extension from its PyPI package (no download)."""
    import duckdb
    import duckdb_extension_spatial

    ext = next(Path(duckdb_extension_spatial.__file__).parent.glob("extensions/*/spatial.duckdb_extension"))
    con = duckdb.connect(config={"allow_unsigned_extensions": "true"})
    con.execute(f"LOAD '{ext}'")
    return con


@pytest.fixture(scope="module")
def mapped(tmp_path_factory, calibrations, cli):
    out = tmp_path_factory.mktemp("geoparquet")
    cal = tiepoint.Calibration.load(calibrations["ne"])
    files = {}
    for crs in ("wgs84", "utm", "enu"):
        files[crs] = out / f"ne-{crs}.parquet"
        tiepoint.apply(cal, SITE / "ne.pcap", files[crs], crs=crs)
    cli("apply", "--calib", calibrations["ne"], SITE / "ne.pcap", "-o", out / "cli.parquet")
    cli("apply", "--calib", calibrations["ne"], SITE / "ne.pcap", "-o", out / "cli.csv")
    files["cli"] = out / "cli.parquet"
    files["csv"] = out / "cli.csv"
    return cal, files


def test_the_file_is_geoparquet_1_1_with_a_row_group_per_frame(mapped):
    cal, files = mapped
    f = pq.ParquetFile(files["wgs84"])
    frames = len(tiepoint.open(SITE / "ne.pcap"))
    assert f.metadata.num_row_groups == frames
    for g in range(frames):
        col = f.read_row_group(g, columns=["frame"]).column("frame").to_numpy()
        assert (col == g).all()
    geo = json.loads(f.schema_arrow.metadata[b"geo"])
    assert geo["version"] == "1.1.0" and geo["primary_column"] == "geometry"
    column = geo["columns"]["geometry"]
    assert column["encoding"] == "WKB" and column["geometry_types"] == ["Point Z"]
    assert CRS.from_json_dict(column["crs"]) == CRS.from_epsg(4979)
    table = f.read()
    assert table.column_names == [
        "lon_deg", "lat_deg", "h_m", "x", "y", "z", "intensity", "ring", "azimuth_deg",
        "time_us", "return", "frame", "geometry",
    ]
    lon = table.column("lon_deg").to_numpy()
    lat = table.column("lat_deg").to_numpy()
    h = table.column("h_m").to_numpy()
    assert column["bbox"] == [lon.min(), lat.min(), h.min(), lon.max(), lat.max(), h.max()]
    assert str(table.schema.field("ring").type) == "uint16"
    assert str(table.schema.field("return").type) == "uint8"
    # The CLI writes the same file, and the same numbers as its CSV (to the CSV's digits).
    assert pq.read_table(files["cli"]).equals(table)
    csv = pd.read_csv(files["csv"])
    np.testing.assert_allclose(lon, csv["lon_deg"], atol=5.1e-10, rtol=0)
    np.testing.assert_allclose(lat, csv["lat_deg"], atol=5.1e-10, rtol=0)
    np.testing.assert_allclose(h, csv["h_m"], atol=5.1e-5, rtol=0)
    np.testing.assert_allclose(table.column("time_us").to_numpy(), csv["time_us"], atol=0.051, rtol=0)
    np.testing.assert_array_equal(table.column("ring").to_numpy(), csv["ring"])
    # And the mapping is the package's.
    xyz = np.column_stack([table.column(a).to_numpy() for a in "xyz"])
    np.testing.assert_array_equal(cal.to_geodetic(xyz), np.column_stack([lon, lat, h]))


def test_geopandas_reads_points_and_crs(mapped):
    import geopandas as gpd

    cal, files = mapped
    df = gpd.read_parquet(files["wgs84"])
    assert df.crs.to_epsg() == 4979
    assert (df.geometry.geom_type == "Point").all() and df.geometry.has_z.all()
    np.testing.assert_array_equal(df.geometry.x.to_numpy(), df["lon_deg"].to_numpy())
    np.testing.assert_array_equal(df.geometry.y.to_numpy(), df["lat_deg"].to_numpy())
    np.testing.assert_array_equal(df.geometry.z.to_numpy(), df["h_m"].to_numpy())
    utm = gpd.read_parquet(files["utm"])
    assert utm.crs.is_projected and utm.crs.to_2d() == CRS.from_epsg(cal.utm_epsg)
    assert len(utm.crs.axis_info) == 3 and utm.crs.axis_info[2].direction == "up"
    enu = gpd.read_parquet(files["enu"])
    assert "local ENU" in enu.crs.name and enu.crs.axis_info[0].direction == "east"
    lat, lon, _ = cal.origin
    assert f"lat {lat:.9f}°" in enu.crs.name and f"lon {lon:.9f}°" in enu.crs.name


def test_duckdb_spatial_reads_st_point_geometry(mapped):
    _, files = mapped
    con = duckdb_with_spatial()
    path = str(files["wgs84"])
    kind = con.execute(f"SELECT typeof(geometry) FROM read_parquet('{path}') LIMIT 1").fetchone()[0]
    assert kind.startswith("GEOMETRY"), kind
    bad, n = con.execute(
        "SELECT count(*) FILTER (WHERE ST_GeometryType(geometry)::VARCHAR <> 'POINT' "
        "OR ST_X(geometry) <> lon_deg OR ST_Y(geometry) <> lat_deg OR ST_Z(geometry) <> h_m), "
        f"count(*) FROM read_parquet('{path}')"
    ).fetchone()
    assert n > 0 and bad == 0
    # A spatial query: the points within a box around the sensor, as numpy counts them.
    cal = mapped[0]
    lon0, lat0 = cal.sensor["lon_deg"], cal.sensor["lat_deg"]
    d = 2e-4  # about 20 m
    inside = con.execute(
        f"SELECT count(*) FROM read_parquet('{path}') WHERE ST_Intersects(geometry, "
        f"ST_MakeEnvelope({lon0 - d}, {lat0 - d}, {lon0 + d}, {lat0 + d}))"
    ).fetchone()[0]
    t = pq.read_table(path, columns=["lon_deg", "lat_deg"])
    lon, lat = t.column(0).to_numpy(), t.column(1).to_numpy()
    expected = int(((abs(lon - lon0) <= d) & (abs(lat - lat0) <= d)).sum())
    assert inside == expected and 0 < inside < n
