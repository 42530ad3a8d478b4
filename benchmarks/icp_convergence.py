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
from pathlib import Path
from typing import Any

import numpy as np
from _common import median_s

from rdc.formats.cloud_io import read_ply
from rdc.formats.meshlab import read_project
from rdc.lidar.align_scans import ScanAlignment, align_scans
from rdc.lidar.icp import IcpOptions, IcpResult, apply_transform
from rdc.lidar.registration import rdc_registration
from rdc.options import default_of

MODES = {"level_tolerance": IcpOptions(), "absolute_only": IcpOptions(level_tolerance=0.0)}


def _corners(points: np.ndarray) -> np.ndarray:
    low, high = points.min(axis=0), points.max(axis=0)
    return np.array(list(itertools.product(*zip(low, high, strict=True))), dtype=np.float64)


def _apart(transforms: dict[str, np.ndarray], corners: np.ndarray) -> float:
    """The largest distance between where the two modes' transforms put `corners`."""
    a, b = (apply_transform(transforms[mode], corners) for mode in MODES)
    return float(np.linalg.norm(a - b, axis=1).max())


def _summary(result: IcpResult, timing: dict[str, Any]) -> dict[str, Any]:
    return {
        **timing,
        "iterations": sum(level.iterations for level in result.levels),
        "iterations_per_level": [level.iterations for level in result.levels],
        "scale": result.scale,
        "rms_residual_m": result.rms_residual_m,
    }


def scans(workspace: Path, repeats: int) -> dict[str, Any]:
    """Step 1's alignment of the last scan onto those before it, in both modes."""
    unaligned = workspace / "lidar_unaligned.mlp"
    corners = _corners(read_ply(read_project(unaligned).meshes[-1].path).xyz.astype(np.float64))
    out: dict[str, Any] = {}
    last: dict[str, ScanAlignment] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for mode, options in MODES.items():

            def align(_: int, mode: str = mode, options: IcpOptions = options) -> None:
                last[mode] = align_scans(unaligned, Path(tmp) / f"{mode}.mlp", options=options)[-1]

            timing = median_s(align, repeats)
            icp = last[mode].icp
            assert icp is not None
            out[mode] = _summary(icp, timing)
    out["largest_difference_m"] = _apart({m: a.project_from_mesh for m, a in last.items()}, corners)
    return out


def registration(workspace: Path, repeats: int) -> dict[str, Any]:
    """Step 8's registration of the dense cloud onto the lidar, in both modes."""
    cloud = workspace / "Thorough" / "georef_dense.ply"
    corners = _corners(read_ply(cloud).xyz.astype(np.float64))
    k, std = default_of("SOR")
    out: dict[str, Any] = {}
    results: dict[str, IcpResult] = {}
    for mode, options in MODES.items():
        register = rdc_registration(cloud, workspace / "lidar.mlp", (k, std), options)

        def run(_: int, mode: str = mode, register: Any = register) -> None:
            results[mode] = register(np.eye(4))

        timing = median_s(run, repeats)
        out[mode] = _summary(results[mode], timing)
    out["largest_difference_m"] = _apart(
        {m: r.target_from_source for m, r in results.items()}, corners
    )
    out["scale_difference"] = abs(results["level_tolerance"].scale - results["absolute_only"].scale)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", type=Path, required=True, help="a finished demo's folder")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    workspace = args.demo / "workspace"
    for needed in ("lidar_unaligned.mlp", "lidar.mlp", "Thorough/georef_dense.ply"):
        if not (workspace / needed).is_file():
            parser.error(
                f"{workspace / needed}: not found; give --demo a folder made by "
                "main_pipeline.py --demo DIR (with a lidar of two scans or more)"
            )
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, not {args.repeats}")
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
