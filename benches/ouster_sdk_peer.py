#!/usr/bin/env python3
"""Times ouster-sdk (PyPI 1.0.1, C++ core) decoding every scan of an Ouster capture to XYZ,
for the side-by-side figure in benches/decode.rs. Prints one JSON line: seconds, scans,
points (non-zero returns)."""
import json
import sys
import time

from ouster.sdk import open_source
import ouster.sdk.core as core

path, meta = sys.argv[1], sys.argv[2]
start = time.perf_counter()
source = open_source(path, meta=[meta], index=False)
info = source.sensor_info[0]
lut = core.XYZLut(info)
fields = [core.ChanField.RANGE]
scans = points = 0
for frame in source:
    scan = frame[0]
    if scan is None:
        continue
    if not fields[1:] and core.ChanField.RANGE2 in scan.fields:
        fields.append(core.ChanField.RANGE2)
    for f in fields:
        rng = scan.field(f)
        xyz = lut(rng)
        points += int((rng != 0).sum())
    scans += 1
print(json.dumps({"seconds": time.perf_counter() - start, "scans": scans, "points": points}))
