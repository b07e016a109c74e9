#!/usr/bin/env python3
"""Times Open3D (PyPI open3d-cpu 0.20) on the same point-to-plane job as benches/icp.rs:
normals of the target (KNN 12 within 1 m, as ours), then registration_icp point-to-plane with
a Huber kernel (0.05 m) and a 1 m correspondence gate. Reads the two clouds as little-endian
f64 (x, y, z) files; prints one JSON line: seconds (normals + ICP, median of the runs), the
correction as a 4 × 4 matrix, and the iterations' fitness / RMSE."""
import json
import sys
import time

import numpy as np
import open3d as o3d

source_path, target_path, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
source = np.fromfile(source_path, dtype="<f8").reshape(-1, 3)
target = np.fromfile(target_path, dtype="<f8").reshape(-1, 3)
times = []
for _ in range(runs):
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
    start = time.perf_counter()
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=1.0, max_nn=12))
    result = o3d.pipelines.registration.registration_icp(
        src,
        tgt,
        1.0,
        np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(
            o3d.pipelines.registration.HuberLoss(k=0.05)
        ),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=60),
    )
    times.append(time.perf_counter() - start)
times.sort()
print(
    json.dumps(
        {
            "seconds": times[len(times) // 2],
            "matrix": np.asarray(result.transformation).tolist(),
            "fitness": result.fitness,
            "rmse": result.inlier_rmse,
        }
    )
)
