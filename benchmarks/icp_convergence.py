"""Benchmark of the ICP's stopping rule (`IcpOptions.level_tolerance`), side by side on a
finished demo's clouds: each level stopping once an update moves the points by less than
a ten-thousandth of its voxel (the default) against the absolute tolerances alone
(`level_tolerance` 0, before: 1e-7 rad, 1e-6 m and 1e-7 in scale, which the finest level
seldom met).

Two ICPs of the pipeline, each in both modes, one after the other in this process:

- `scans` (step 1): the lidar's second and later scans aligned onto the first
  (`rdc.lidar.align_scans`, on `Workspace/lidar_unaligned.mlp`);
- `registration` (step 8): the reconstruction's dense cloud, cleaned by the default
  `--SOR`, registered with scale onto the lidar (`rdc.lidar.registration.rdc_registration`
  from the georegistered start).

Reported per ICP and mode: wall seconds (median of `--repeats`), iterations per level and
in all, and between the modes the largest difference in where the moved cloud's points
land (metres, over its bounding box's corners) and in scale.

Usage: `python benchmarks/icp_convergence.py --demo DIR [--repeats N]`, DIR made by
`main_pipeline.py --demo DIR` (or `benchmarks/e2e.py --out DIR`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import median

from rdc.formats.cloud_io import read_ply
from rdc.formats.meshlab import read_project
from rdc.frames import similarity_scale
from rdc.lidar.align_scans import align_scans
from rdc.lidar.icp import IcpOptions, IcpResult
from rdc.lidar.registration import rdc_registration
from rdc.options import default_of

MODES = {"level_tolerance": IcpOptions(), "absolute_only": IcpOptions(level_tolerance=0.0)}


def _corners(points: np.ndarray) -> np.ndarray:
    low, high = points.min(axis=0), points.max(axis=0)
    return np.array(list(itertools.product(*zip(low, high, strict=True))), dtype=np.float64)


def _moved(transform: np.ndarray, corners: np.ndarray) -> np.ndarray:
    return corners @ transform[:3, :3].T + transform[:3, 3]


def _summary(result: IcpResult, seconds: list[float]) -> dict[str, Any]:
    return {
        "s": median(seconds, 2),
        "runs_s": [round(s, 2) for s in seconds],
        "iterations": sum(level.iterations for level in result.levels),
        "iterations_per_level": [level.iterations for level in result.levels],
        "scale": result.scale,
        "rms_residual_m": result.rms_residual_m,
    }


def _align(unaligned: Path, out: Path, options: IcpOptions) -> tuple[IcpResult, np.ndarray]:
    """Step 1's alignment of the scans: the last scan's ICP and its placement."""
    last = align_scans(unaligned, out, options=options)[-1]
    assert last.icp is not None
    return last.icp, last.project_from_mesh


def scans(workspace: Path, repeats: int) -> dict[str, Any]:
    unaligned = workspace / "lidar_unaligned.mlp"
    project = read_project(unaligned)
    corners = _corners(read_ply(project.meshes[-1].path).xyz.astype(np.float64))
    out: dict[str, Any] = {}
    placed = {}
    with tempfile.TemporaryDirectory() as tmp:
        for mode, options in MODES.items():
            seconds = []
            for _ in range(repeats):
                started = time.perf_counter()
                result, placed[mode] = _align(unaligned, Path(tmp) / f"{mode}.mlp", options)
                seconds.append(time.perf_counter() - started)
            out[mode] = _summary(result, seconds)
    a, b = (_moved(placed[m], corners) for m in MODES)
    out["largest_difference_m"] = float(np.linalg.norm(a - b, axis=1).max())
    return out


def registration(workspace: Path, repeats: int) -> dict[str, Any]:
    cloud = workspace / "Thorough" / "georef_dense.ply"
    corners = _corners(read_ply(cloud).xyz.astype(np.float64))
    k, std = default_of("SOR")
    out: dict[str, Any] = {}
    results = {}
    for mode, options in MODES.items():
        register = rdc_registration(cloud, workspace / "lidar.mlp", (k, std), options)
        seconds = []
        for _ in range(repeats):
            started = time.perf_counter()
            results[mode] = register(np.eye(4))
            seconds.append(time.perf_counter() - started)
        out[mode] = _summary(results[mode], seconds)
    a, b = (_moved(results[m].target_from_source, corners) for m in MODES)
    out["largest_difference_m"] = float(np.linalg.norm(a - b, axis=1).max())
    out["scale_difference"] = abs(
        similarity_scale(results["level_tolerance"].target_from_source)
        - similarity_scale(results["absolute_only"].target_from_source)
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", type=Path, required=True, help="a finished demo's folder")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    workspace = args.demo / "workspace"
    report: dict[str, Any] = {
        "demo": str(args.demo),
        "scans": scans(workspace, args.repeats),
        "registration": registration(workspace, args.repeats),
    }
    for job in ("scans", "registration"):
        base, new = report[job]["absolute_only"], report[job]["level_tolerance"]
        report[job]["time_ratio"] = round(new["s"] / base["s"], 3) if base["s"] else None
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
