#!/usr/bin/env python3
"""Times velodyne-decoder (PyPI 3.1.0, C++ core) decoding every scan of a capture, for the
side-by-side figure in benches/decode.rs. Prints one JSON line: seconds, scans, points."""
import json
import sys
import time

import velodyne_decoder as vd

path, model, calibration = sys.argv[1], sys.argv[2], sys.argv[3]
config = vd.Config(model=getattr(vd.Model, model))
config.calibration = vd.get_bundled_calibration(calibration)
start = time.perf_counter()
scans = points = 0
for _stamp, cloud in vd.read_pcap(path, config):
    scans += 1
    points += len(cloud)
print(json.dumps({"seconds": time.perf_counter() - start, "scans": scans, "points": points}))
