#!/usr/bin/env python3
"""Map many captures to one partitioned GeoParquet dataset on a Dask cluster.

    python examples/dask_apply.py CAPTURE_OR_FOLDER... --out DATASET
        [--calib CALIB.json] [--scheduler tcp://HOST:8786] [--workers 2]
        [--frames-per-task N] [--crs wgs84|utm|enu]

Every capture X.pcap (a folder is searched for .pcap, .pcapng and ROS 2 bags: folders with a
metadata.yaml) is mapped through --calib, or else through its own calibration beside it:
X.calib.json, then X.calibration.json. Ouster captures find their metadata X.json beside
them as in the CLI. Two captures with one name (a/x.pcap, b/x.pcap) cannot share a
partition: the second is reported as failed.

One task per capture, or per N frames of a big capture (--frames-per-task). Each task
writes DATASET/capture=X/frames-AAAAAA-BBBBBB.parquet (GeoParquet 1.1, a row group per
frame), so pyarrow, DuckDB, GeoPandas and Spark read the folder as one dataset with a
`capture` column (Hive partitioning). Each file is written atomically: a task that fails
or is killed leaves nothing half-written, and a rerun overwrites it.

Without --scheduler a LocalCluster of --workers processes runs on this machine; with it,
the tasks go to that cluster, whose workers need `pip install ./python` (the same
tiepoint version) and a path to the captures and DATASET (a shared file system).

Progress is Dask's own (`distributed.progress`); the dashboard's address is printed. A
capture that fails is reported by name with its reason and the others go on; a capture
with any failed part is left out of the dataset whole; the exit status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

CAPTURE_SUFFIXES = {".pcap", ".pcapng", ".db3", ".mcap"}


def find_captures(paths: list[Path]) -> list[Path]:
    """The captures named, and those in the folders named (sorted, not recursive); a ROS 2
    bag is a folder with its metadata.yaml."""
    def is_bag(p: Path) -> bool:
        return p.is_dir() and (p / "metadata.yaml").is_file()

    found = []
    for p in paths:
        if p.is_dir() and not is_bag(p):
            found += sorted(
                c for c in p.iterdir()
                if (c.is_file() and c.suffix.lower() in CAPTURE_SUFFIXES) or is_bag(c)
            )
        else:
            found.append(p)
    return found


def capture_name(capture: Path) -> str:
    """The partition's name: the file's stem, or a bag's folder name."""
    if capture.is_dir():
        return capture.name
    if capture.name == "metadata.yaml" or (
        capture.suffix.lower() in (".db3", ".mcap") and (capture.parent / "metadata.yaml").is_file()
    ):
        return capture.parent.name
    return capture.stem


def calibration_for(capture: Path, name: str, calib: Path | None) -> Path:
    if calib is not None:
        return calib
    # A bag's calibration lies beside its folder, also when the bag is named by a file in it.
    in_bag = not capture.is_dir() and capture_name(capture) != capture.stem
    folder = capture.parent.parent if in_bag else capture.parent
    for candidate in (f"{name}.calib.json", f"{name}.calibration.json"):
        if (folder / candidate).is_file():
            return folder / candidate
    raise FileNotFoundError(
        f"{capture}: no calibration (give --calib, or put {name}.calib.json beside it)"
    )


def part_name(start, stop) -> str:
    return "frames-all.parquet" if start is None else f"frames-{start:06d}-{stop:06d}.parquet"


def map_part(name: str, capture: str, calib: str, out_dir: str, start, stop, crs: str) -> dict:
    """One task: frames start..stop of a capture (None..None: all) into its partition."""
    import tiepoint

    began = time.perf_counter()
    part = Path(out_dir) / f"capture={name}"
    part.mkdir(parents=True, exist_ok=True)
    out = part / part_name(start, stop)
    points = tiepoint.apply(calib, capture, out, frames=(start, stop), crs=crs)
    return {"capture": name, "file": str(out), "points": points,
            "seconds": time.perf_counter() - began}


def plan(captures: list[Path], calib: Path | None, frames_per_task: int | None):
    """(name, capture, calibration, start, stop) per task; a capture that cannot be planned
    (no calibration, unreadable, a name another capture has) is reported as failed."""
    tasks, failed, named = [], [], {}
    for c in captures:
        name = capture_name(c)
        try:
            if name in named:
                raise ValueError(
                    f"{c}: {named[name]} has the same name `{name}`, and each capture needs its "
                    "own partition: rename one, or map them in two runs"
                )
            named[name] = c
            cal = calibration_for(c, name, calib)
            if frames_per_task:
                import tiepoint

                n = len(tiepoint.open(c))
                for a in range(0, n, frames_per_task):
                    tasks.append((name, c, cal, a, min(a + frames_per_task, n)))
            else:
                tasks.append((name, c, cal, None, None))
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as e:  # noqa: BLE001 - a panic too; reported by name below
            failed.append((name, f"{e}"))
    return tasks, failed


def clear_partition(out: Path, name: str) -> None:
    """Removes what an earlier run wrote for this capture, so a rerun (even split another
    way) replaces it rather than adding to it."""
    for old in (out / f"capture={name}").glob("frames-*.parquet"):
        old.unlink()


def positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: give 1 or more frames per task")
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", type=Path, help="captures, or folders of captures")
    ap.add_argument("--out", required=True, type=Path, help="the dataset folder")
    ap.add_argument("--calib", type=Path, help="one calibration for every capture")
    ap.add_argument("--scheduler", help="a running cluster's scheduler address")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster processes")
    ap.add_argument("--frames-per-task", type=positive, help="split big captures")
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
    for name in {t[0] for t in tasks}:
        clear_partition(out, name)
    failed_parts = {}
    done = {}
    try:
        futures = [
            client.submit(map_part, name, str(c.resolve()), str(cal.resolve()), str(out), a, b,
                          args.crs, key=f"tiepoint-{name}-{a}-{b}", pure=False)
            for name, c, cal, a, b in tasks
        ]
        if futures:
            progress(futures)
            print(file=sys.stderr)
        for (name, _, _, a, b), f in zip(tasks, futures):
            try:
                r = f.result()
                d = done.setdefault(name, {"points": 0, "seconds": 0.0, "files": 0})
                d["points"] += r["points"]
                d["seconds"] += r["seconds"]
                d["files"] += 1
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as e:  # noqa: BLE001 - a panic too; the rest go on
                frames = "" if a is None else f" (frames {a}..{b})"
                failed_parts.setdefault(name, []).append(f"{e}{frames}")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    # A capture with a failed part is not in the dataset at all: half a capture reads as a
    # whole one to whoever queries it.
    for name, whys in failed_parts.items():
        done.pop(name, None)
        clear_partition(out, name)
        failed.append((name, "; ".join(whys)))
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
