"""Benchmark of lidar preparation: las2ply, statistical outlier removal (k=10), normals (k=8).

    python benchmarks/lidar_prep.py                 # 10 million points
    python benchmarks/lidar_prep.py --points 1000000

Generates a cloud (hilly terrain with buildings, 0.1 % outliers, colour and
intensity; Lambert-93 coordinates, 1 mm LAS records) in a temporary folder,
then runs each stage in its own Python process so that the peak resident memory
(`ru_maxrss`) is that stage's alone. Prints one JSON object: per stage the
seconds, points per second and peak memory, and whether the targets are met
(las2ply >= 5 M points/s, SOR + normals on 10 M points <= 60 s, peak <= 3 GB).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PROJECT_ROOT = Path(__file__).resolve().parents[1]
if str(PROJECT_ROOT) not in sys.path:
    sys.path.insert(0, str(PROJECT_ROOT))

ORIGIN = np.array([651_000.0, 6_862_000.0, 40.0])  # Lambert-93, metres
TARGET_LAS2PLY_POINTS_PER_S = 5e6
TARGET_SOR_PLUS_NORMALS_S = 60.0
TARGET_PEAK_MB = 3 * 1024


def generate_cloud(n_points: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 points in Lambert-93 and (N, 3) uint16 colours, ~40 points per m²."""
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n_points / 40.0))
    n_outliers = n_points // 1000
    n_walls = n_points // 5
    n_ground = n_points - n_outliers - n_walls
    x, y = rng.uniform(0, side, (2, n_ground))
    z = 3 * np.sin(x / 23) * np.cos(y / 31) + 0.5 * np.sin(0.2 * x + 0.1 * y) + 0.01 * x
    parts = [np.column_stack([x, y, z])]
    # walls of buildings on a 30 m grid: vertical planes x = const or y = const
    cell = rng.integers(0, max(1, int(side // 30)), (2, n_walls)) * 30.0 + 10.0
    along = rng.uniform(0, 12, n_walls)
    height = rng.uniform(0, 8, n_walls)
    facing_x = rng.random(n_walls) < 0.5
    wx = np.where(facing_x, cell[0], cell[0] + along)
    wy = np.where(facing_x, cell[1] + along, cell[1])
    parts.append(np.column_stack([wx, wy, height]))
    parts.append(rng.uniform([0, 0, -20], [side, side, 60], (n_outliers, 3)))
    xyz = np.vstack(parts)
    xyz += rng.normal(0, 0.01, xyz.shape)
    xyz += ORIGIN
    colors = rng.integers(0, 65535, (len(xyz), 3), dtype=np.uint16)
    return xyz, colors


def write_las(path: Path, xyz: np.ndarray, colors: np.ndarray) -> None:
    import laspy
    import pyproj

    header = laspy.LasHeader(version="1.2", point_format=3)
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(xyz.min(axis=0))
    header.add_crs(pyproj.CRS.from_epsg(2154))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.red, las.green, las.blue = colors[:, 0], colors[:, 1], colors[:, 2]
    las.intensity = (np.arange(len(xyz)) % 4096).astype(np.uint16)
    las.write(path)


def _peak_mb() -> float:
    """Peak resident memory of this process (MB).

    `VmHWM` from /proc, since `ru_maxrss` survives `exec` and would report the
    parent's peak; `ru_maxrss` elsewhere.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_stage(stage: str, folder: Path) -> dict[str, float]:
    """One stage, timed, in this process (called in a fresh subprocess)."""
    from rdc.lidar.filtering import statistical_outliers
    from rdc.lidar.io import read_ply
    from rdc.lidar.las2ply import las_to_ply
    from rdc.lidar.normals import estimate_normals

    baseline = _peak_mb()
    cpu_start = _cpu_s()
    if stage == "las2ply":
        start = time.perf_counter()
        result = las_to_ply([folder / "cloud.las"], folder / "out", system="epsg:2154")
        seconds = time.perf_counter() - start
        n = result.clouds[0].point_count
        extra = {"max_float32_error_m": result.clouds[0].max_error_m}
    else:
        xyz = read_ply(folder / "out" / "cloud.ply").xyz
        n = len(xyz)
        cpu_start = _cpu_s()
        start = time.perf_counter()
        if stage == "sor":
            sor = statistical_outliers(xyz, k=10, std_ratio=6.0)
            extra = {"removed": float(sor.removed)}
        else:
            normals = estimate_normals(xyz, method="neighbours", k=8)
            extra = {"upward_fraction": float(np.mean(normals[:, 2] >= 0))}
        seconds = time.perf_counter() - start
    return {
        "seconds": round(seconds, 3),
        "cpu_seconds": round(_cpu_s() - cpu_start, 3),
        "points_per_s": round(n / seconds),
        "peak_rss_mb": round(_peak_mb(), 1),
        "import_rss_mb": round(baseline, 1),
        **extra,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--points", type=int, default=10_000_000, help="cloud size")
    parser.add_argument("--stage", choices=["las2ply", "sor", "normals"], help=argparse.SUPPRESS)
    parser.add_argument("--folder", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.stage is not None:
        print(json.dumps(run_stage(args.stage, args.folder)))
        return 0

    with tempfile.TemporaryDirectory(prefix="rdc_lidar_bench_") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        xyz, colors = generate_cloud(args.points)
        write_las(folder / "cloud.las", xyz, colors)
        n = len(xyz)
        del xyz, colors
        generation_s = time.perf_counter() - start
        env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
        report: dict[str, object] = {
            "benchmark": "lidar_prep",
            "points": n,
            "cpus": os.cpu_count(),
            "load_average_1min_before": round(os.getloadavg()[0], 2),
            "generation_s": round(generation_s, 1),
        }
        for stage in ("las2ply", "sor", "normals"):
            done = subprocess.run(
                [sys.executable, __file__, "--stage", stage, "--folder", str(folder)],
                env=env,
                capture_output=True,
                text=True,
                check=False,
            )
            if done.returncode != 0:
                report[stage] = {"error": done.stderr.strip().splitlines()[-1:]}
                continue
            report[stage] = json.loads(done.stdout.strip().splitlines()[-1])
        report["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    stages = [report[s] for s in ("las2ply", "sor", "normals")]
    if all(isinstance(s, dict) and "seconds" in s for s in stages):
        las2ply, sor, normals = stages
        assert isinstance(las2ply, dict) and isinstance(sor, dict) and isinstance(normals, dict)
        sor_plus_normals = sor["seconds"] + normals["seconds"]
        peak = max(s["peak_rss_mb"] for s in (las2ply, sor, normals))
        report["sor_plus_normals_s"] = round(sor_plus_normals, 2)
        report["sor_plus_normals_s_per_10M"] = round(sor_plus_normals * 1e7 / n, 2)
        report["peak_rss_mb"] = peak
        report["targets_met"] = {
            "las2ply_5M_points_per_s": las2ply["points_per_s"] >= TARGET_LAS2PLY_POINTS_PER_S,
            "sor_plus_normals_60s_per_10M": sor_plus_normals * 1e7 / n <= TARGET_SOR_PLUS_NORMALS_S,
            "peak_3GB": peak <= TARGET_PEAK_MB,
        }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
