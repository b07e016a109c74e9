#!/usr/bin/env python3
"""Map many captures to one partitioned GeoParquet dataset on a Dask cluster.

    python examples/dask_apply.py CAPTURE_OR_FOLDER... --out DATASET
        [--calib CALIB.json] [--scheduler tcp://HOST:8786] [--workers 2]
        [--frames-per-task N] [--crs wgs84|utm|enu]

Every capture X.pcap (a folder is searched for .pcap, .pcapng and ROS 2 .db3/.mcap) is
mapped through --calib, or else through its own calibration beside it: X.calib.json, then
X.calibration.json. Ouster captures find their metadata X.json beside them as in the CLI.

One task per capture, or per N frames of a big capture (--frames-per-task). Each task
writes DATASET/capture=X/frames-AAAAAA-BBBBBB.parquet (GeoParquet 1.1, a row group per
frame), so pyarrow, DuckDB, GeoPandas and Spark read the folder as one dataset with a
`capture` column (Hive partitioning). Each file is written atomically: a task that fails
or is killed leaves nothing half-written, and a rerun overwrites it.

Without --scheduler a LocalCluster of --workers processes runs on this machine; with it,
the tasks go to that cluster, whose workers need `pip install ./python` (the same
tiepoint version) and a path to the captures and DATASET (a shared file system).

Progress is Dask's own (`distributed.progress`); the dashboard's address is printed. A
capture that fails is reported by name with its reason and the others go on; the exit
status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

CAPTURE_SUFFIXES = {".pcap", ".pcapng", ".db3", ".mcap"}


def find_captures(paths: list[Path]) -> list[Path]:
    """The captures named, and those in the folders named (sorted, not recursive)."""
    found = []
    for p in paths:
        if p.is_dir() and not (p / "metadata.yaml").is_file():
            found += sorted(c for c in p.iterdir() if c.suffix.lower() in CAPTURE_SUFFIXES)
        else:
            found.append(p)
    return found


def calibration_for(capture: Path, calib: Path | None) -> Path:
    if calib is not None:
        return calib
    for name in (f"{capture.stem}.calib.json", f"{capture.stem}.calibration.json"):
        if (capture.parent / name).is_file():
            return capture.parent / name
    raise FileNotFoundError(
        f"{capture}: no calibration (give --calib, or put {capture.stem}.calib.json beside it)"
    )


def map_part(capture: str, calib: str, out_dir: str, start, stop, crs: str) -> dict:
    """One task: frames start..stop of a capture (None..None: all) into its partition."""
    import tiepoint

    began = time.perf_counter()
    name = Path(capture).stem
    part = Path(out_dir) / f"capture={name}"
    part.mkdir(parents=True, exist_ok=True)
    label = "all" if start is None else f"{start:06d}-{stop:06d}"
    out = part / f"frames-{label}.parquet"
    points = tiepoint.apply(calib, capture, out, frames=(start, stop), crs=crs)
    return {"capture": name, "file": str(out), "points": points,
            "seconds": time.perf_counter() - began}


def plan(captures: list[Path], calib: Path | None, frames_per_task: int | None):
    """(capture, calibration, start, stop) per task; a capture that cannot be planned is
    reported as failed."""
    tasks, failed = [], []
    for c in captures:
        try:
            cal = calibration_for(c, calib)
            if frames_per_task:
                import tiepoint

                n = len(tiepoint.open(c))
                for a in range(0, n, frames_per_task):
                    tasks.append((c, cal, a, min(a + frames_per_task, n)))
            else:
                tasks.append((c, cal, None, None))
        except Exception as e:  # noqa: BLE001 - reported by name below
            failed.append((c.stem, f"{e}"))
    return tasks, failed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", type=Path, help="captures, or folders of captures")
    ap.add_argument("--out", required=True, type=Path, help="the dataset folder")
    ap.add_argument("--calib", type=Path, help="one calibration for every capture")
    ap.add_argument("--scheduler", help="a running cluster's scheduler address")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster processes")
    ap.add_argument("--frames-per-task", type=int, help="split big captures")
    ap.add_argument("--crs", default="wgs84", choices=["wgs84", "utm", "enu"])
    args = ap.parse_args(argv)

    from dask.distributed import Client, LocalCluster, progress

    captures = find_captures(args.inputs)
    tasks, failed = plan(captures, args.calib, args.frames_per_task)
    out = args.out.resolve()
    cluster = None
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True)
        client = Client(cluster)
    print(f"dask dashboard: {client.dashboard_link}", file=sys.stderr)
    began = time.perf_counter()
    try:
        futures = [
            client.submit(map_part, str(c.resolve()), str(cal.resolve()), str(out), a, b,
                          args.crs, key=f"tiepoint-{c.stem}-{a}-{b}", pure=False)
            for c, cal, a, b in tasks
        ]
        if futures:
            progress(futures)
            print(file=sys.stderr)
        done = {}
        for (c, _, a, b), f in zip(tasks, futures):
            try:
                r = f.result()
                d = done.setdefault(r["capture"], {"points": 0, "seconds": 0.0, "files": 0})
                d["points"] += r["points"]
                d["seconds"] += r["seconds"]
                d["files"] += 1
            except Exception as e:  # noqa: BLE001 - reported by name, the rest go on
                frames = "" if a is None else f" (frames {a}..{b})"
                failed.append((c.stem + frames, f"{e}"))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - began
    for name, d in sorted(done.items()):
        print(f"{name}: {d['points']} points in {d['files']} file(s), "
              f"{d['seconds']:.2f} s of work", file=sys.stderr)
    for name, why in failed:
        print(f"FAILED {name}: {why}", file=sys.stderr)
    total = sum(d["points"] for d in done.values())
    print(f"{len(done)} captures mapped ({total} points) to {out} in {wall:.1f} s; "
          f"{len(failed)} failed", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
