"""examples/dask_apply.py on a LocalCluster of 2 workers over 4 captures of 3 makes (and
one that fails): the dataset equals the CLI's output per capture, DuckDB reads it."""

import shutil
import subprocess
import sys

import pyarrow as pa
import pyarrow.parquet as pq

from conftest import FIXTURES, ROOT, SITE
from test_geoparquet import duckdb_with_spatial

OUSTER = FIXTURES / "ouster" / "OS-1-32-G_v2.1.1_1024x10.pcap"


def test_dask_example_maps_every_capture_and_reports_the_failed_one(tmp_path, calibrations, cli):
    site = tmp_path / "captures"
    site.mkdir()
    shutil.copy(SITE / "ne.pcap", site / "ne.pcap")
    shutil.copy(SITE / "sw.pcap", site / "sw.pcap")
    shutil.copy(OUSTER, site / "os1.pcap")
    shutil.copy(OUSTER.with_suffix(".json"), site / "os1.json")  # its sensor metadata
    shutil.copytree(FIXTURES / "hesai" / "xt32", site / "xt32")  # a ROS 2 bag
    shutil.copy(SITE / "ne.pcap", site / "broken.pcap")
    for name, cal in [("ne", "ne"), ("sw", "sw"), ("os1", "ne"), ("xt32", "sw")]:
        shutil.copy(calibrations[cal], site / f"{name}.calib.json")
    (site / "broken.calib.json").write_text("{}")  # fails in its worker
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copy(SITE / "sw.pcap", other / "ne.pcap")  # a second `ne`: its own name is needed
    dataset = tmp_path / "dataset"
    # A first run split otherwise, whose files the second must replace, not add to.
    first = subprocess.run(
        [sys.executable, ROOT / "examples" / "dask_apply.py", site / "ne.pcap", "--out", dataset,
         "--workers", "1"],
        capture_output=True, text=True, timeout=600,
    )
    assert first.returncode == 0, first.stderr
    assert (dataset / "capture=ne" / "frames-all.parquet").is_file()
    run = subprocess.run(
        [sys.executable, ROOT / "examples" / "dask_apply.py", site, other / "ne.pcap",
         "--out", dataset, "--workers", "2", "--frames-per-task", "3"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 1, run.stderr
    assert "FAILED broken" in run.stderr and "4 captures mapped" in run.stderr, run.stderr
    assert "FAILED ne: " in run.stderr and "same name `ne`" in run.stderr, run.stderr
    assert not (dataset / "capture=ne" / "frames-all.parquet").exists()
    con = duckdb_with_spatial()
    counts = dict(con.execute(
        f"SELECT capture, count(*) FROM read_parquet('{dataset}/**/*.parquet', "
        "hive_partitioning = true) GROUP BY capture"
    ).fetchall())
    assert set(counts) == {"ne", "sw", "os1", "xt32"}
    kind = con.execute(
        f"SELECT typeof(geometry) FROM read_parquet('{dataset}/**/*.parquet') LIMIT 1"
    ).fetchone()[0]
    assert kind.startswith("GEOMETRY"), kind
    for name in counts:
        reference = tmp_path / f"{name}.parquet"
        capture = site / name if name == "xt32" else site / f"{name}.pcap"
        cli("apply", "--calib", site / f"{name}.calib.json", capture, "-o", reference)
        parts = sorted((dataset / f"capture={name}").glob("frames-*.parquet"))
        assert len(parts) >= 1
        ours = pa.concat_tables([pq.read_table(p) for p in parts])
        theirs = pq.read_table(reference)
        assert ours.equals(theirs), name
        assert counts[name] == theirs.num_rows
    assert not (dataset / "capture=broken").exists() or not list((dataset / "capture=broken").glob("*.parquet"))
