"""Benchmark of lidar preparation at the default options: las2ply, statistical outlier
removal (`--SOR 10 6`), normals (`--normals_method radius`, 0.2 m), and PCL's outlier removal
side by side.

    python benchmarks/lidar_prep.py                 # 10 million points
    python benchmarks/lidar_prep.py --points 1000000 --repeats 3
    python benchmarks/lidar_prep.py --las SCENE/Input/Lidar/scan_01.las --repeats 3

Generates a cloud (hilly terrain with buildings, 0.1 % outliers, colour and
intensity; Lambert-93 coordinates, 1 mm LAS records) in a temporary folder, or
takes `--las`, then runs each stage in its own Python process so that the peak
resident memory (`VmHWM`) is that stage's alone. The options are the pipeline's
defaults (`rdc.options.PipelineOptions`).

Where PCL's `pcl_outlier_removal` is installed (Debian's `pcl-tools`; `--pcl EXE`
to name it, `--pcl none` to skip), it filters the same float32 PLY (as a PCD file)
with `-method statistical` and the same k and multiplier: PCL's
`StatisticalOutlierRemoval`, which the original ran (`CloudSOR`). Reported: PCL's
own time for the filter (its log line; loading and saving excluded, as rdc's
reading is), the ratio of rdc's time to it, and the agreement of the two, point by
point (the share of points both classify alike, the points each removes alone).
With `--repeats N` the SOR stages run N times each and the medians are reported.

Prints one JSON object: per stage the seconds, points per second and peak memory,
and whether the targets are met (las2ply >= 5 M points/s, SOR + normals on 10 M
points <= 60 s, peak <= 3 GB).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import PROJECT_ROOT, cpu_s, median, peak_rss_mb

ORIGIN = np.array([651_000.0, 6_862_000.0, 40.0])  # Lambert-93, metres
TARGET_LAS2PLY_POINTS_PER_S = 5e6
TARGET_SOR_PLUS_NORMALS_S = 60.0
TARGET_PEAK_MB = 3 * 1024
PCL_EXECUTABLE = "pcl_outlier_removal"
PCL_CONVERTER = "pcl_convert_pcd_ascii_binary"
_PCL_FILTER_LINE = re.compile(r"Computing filtered cloud.*?\[done, ([0-9.]+) ms : (\d+) points")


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


def _defaults() -> dict[str, Any]:
    """The pipeline's default SOR and normals options."""
    from rdc.options import PipelineOptions

    options = PipelineOptions()
    k, std = options.SOR
    return {
        "sor_k": int(k),
        "sor_std": float(std),
        "normals_method": options.normals_method.value,
        "normals_radius_m": options.normals_radius,
        "normals_neighbours": options.normals_neighbours,
    }


def write_pcd(path: Path, xyz: np.ndarray) -> None:
    """`xyz` (float32) as a binary PCD file (PCL's format), in the same order."""
    xyz = np.ascontiguousarray(xyz, dtype="<f4")
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
        "SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(xyz)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(xyz)}\nDATA binary\n"
    )
    path.write_bytes(header.encode("ascii") + xyz.tobytes())


def read_pcd_xyz(path: Path) -> np.ndarray:
    """The x y z float32 columns of a binary PCD file with only those fields."""
    data = path.read_bytes()
    end = data.index(b"DATA binary\n") + len(b"DATA binary\n")
    header = {line.split()[0]: line.split()[1:] for line in data[:end].split(b"\n") if line}
    if header[b"FIELDS"] != [b"x", b"y", b"z"]:
        raise ValueError(f"{path}: fields {header[b'FIELDS']!r}, expected x y z")
    n = int(header[b"POINTS"][0])  # PCL pads the file to a page after the points
    return np.frombuffer(data[end : end + 12 * n], dtype="<f4").reshape(n, 3)


def _rows(xyz: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(xyz, dtype="<f4").view(np.dtype((np.void, 12))).ravel()


def _pcl_sor(folder: Path, xyz: np.ndarray, executable: str, k: int, std: float) -> dict[str, Any]:
    """PCL's statistical outlier removal of `xyz`, and how it agrees with rdc's (saved by the
    `sor` stage in `sor_inliers.npy`)."""
    write_pcd(folder / "cloud.pcd", xyz)
    command = [executable, str(folder / "cloud.pcd"), str(folder / "pcl_kept.pcd")]
    command += ["-method", "statistical", "-mean_k", str(k), "-std_dev_mul", str(std)]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    found = _PCL_FILTER_LINE.search(done.stdout + done.stderr)
    if found is None:
        raise RuntimeError(f"no filter time in {executable}'s output:\n{done.stdout}")
    seconds = float(found.group(1)) / 1000.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    # PCL writes LZF-compressed PCD: its converter makes it plain binary
    converter = str(Path(executable).with_name(PCL_CONVERTER))
    if not Path(converter).is_file():
        converter = shutil.which(PCL_CONVERTER) or PCL_CONVERTER
    binary = folder / "pcl_kept_binary.pcd"
    subprocess.run(
        [converter, str(folder / "pcl_kept.pcd"), str(binary), "1"], capture_output=True, check=True
    )
    kept = read_pcd_xyz(binary)
    pcl_inliers = np.isin(_rows(xyz), _rows(kept))
    rdc_inliers = np.load(folder / "sor_inliers.npy")
    n = len(xyz)
    return {
        "seconds": round(seconds, 3),
        "process_wall_s": round(wall, 3),
        "process_cpu_s": round(children.ru_utime + children.ru_stime, 3),
        "peak_rss_mb": round(children.ru_maxrss / 1024.0, 1),
        "points_per_s": round(n / seconds),
        "removed": int(n - np.count_nonzero(pcl_inliers)),
        "kept_points_matched": int(np.count_nonzero(pcl_inliers)) == len(kept),
        "agreement": round(float(np.mean(pcl_inliers == rdc_inliers)), 6),
        "kept_by_both_share_of_kept_by_either": round(
            float(np.sum(pcl_inliers & rdc_inliers) / max(1, np.sum(pcl_inliers | rdc_inliers))),
            6,
        ),
        "removed_by_rdc_only": int(np.sum(~rdc_inliers & pcl_inliers)),
        "removed_by_pcl_only": int(np.sum(rdc_inliers & ~pcl_inliers)),
        "removed_by_both": int(np.sum(~rdc_inliers & ~pcl_inliers)),
    }


def run_stage(stage: str, folder: Path, system: str, pcl: str | None = None) -> dict[str, Any]:
    """One stage, timed, in this process (called in a fresh subprocess)."""
    from rdc.formats.cloud_io import read_ply
    from rdc.lidar.filtering import statistical_outliers
    from rdc.lidar.las2ply import las_to_ply
    from rdc.lidar.normals import estimate_normals

    defaults = _defaults()
    baseline = peak_rss_mb()
    cpu_start = cpu_s()
    extra: dict[str, Any]
    if stage == "las2ply":
        start = time.perf_counter()
        result = las_to_ply([folder / "cloud.las"], folder / "out", system=system)
        seconds = time.perf_counter() - start
        n = result.clouds[0].point_count
        extra = {"max_float32_error_m": result.clouds[0].max_error_m}
    else:
        xyz = read_ply(folder / "out" / "cloud.ply").xyz
        n = len(xyz)
        if stage == "pcl_sor":
            assert pcl is not None
            return _pcl_sor(folder, xyz, pcl, defaults["sor_k"], defaults["sor_std"])
        cpu_start = cpu_s()
        start = time.perf_counter()
        if stage == "sor":
            sor = statistical_outliers(xyz, k=defaults["sor_k"], std_ratio=defaults["sor_std"])
            seconds = time.perf_counter() - start
            np.save(folder / "sor_inliers.npy", sor.inliers)
            extra = {"removed": sor.removed}
        else:
            normals = estimate_normals(
                xyz,
                method=defaults["normals_method"],
                k=defaults["normals_neighbours"],
                radius_m=defaults["normals_radius_m"],
            )
            seconds = time.perf_counter() - start
            extra = {"upward_fraction": float(np.mean(normals[:, 2] >= 0))}
    return {
        "points": n,
        "seconds": round(seconds, 3),
        "cpu_seconds": round(cpu_s() - cpu_start, 3),
        "points_per_s": round(n / seconds),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "import_rss_mb": round(baseline, 1),
        **extra,
    }


def _run_in_process(
    stage: str, folder: Path, system: str, pcl: str | None
) -> dict[str, Any] | None:
    """`run_stage` in a fresh Python process; None (and the error on stderr) when it failed."""
    command = [sys.executable, __file__, "--stage", stage, "--folder", str(folder)]
    command += ["--system", system, "--pcl", pcl or "none"]
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
        return None
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def _median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median time, with every run's seconds."""
    ordered = sorted(runs, key=lambda r: r["seconds"])
    chosen = dict(ordered[(len(ordered) - 1) // 2])
    chosen["seconds"] = median((r["seconds"] for r in runs), 3)
    chosen["runs_s"] = [r["seconds"] for r in runs]
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--points", type=int, default=10_000_000, help="cloud size")
    parser.add_argument("--las", type=Path, help="use this LAS file instead of generating one")
    parser.add_argument("--system", default="epsg:2154", help="the CRS of --las")
    parser.add_argument(
        "--pcl",
        default=shutil.which(PCL_EXECUTABLE),
        help=f"PCL's {PCL_EXECUTABLE} (default: the one on the PATH; 'none' to skip)",
    )
    parser.add_argument("--repeats", type=int, default=1, help="runs of each SOR (median)")
    parser.add_argument(
        "--stage", choices=["las2ply", "sor", "normals", "pcl_sor"], help=argparse.SUPPRESS
    )
    parser.add_argument("--folder", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    pcl = None if args.pcl in (None, "none") else args.pcl
    if args.stage is not None:
        print(json.dumps(run_stage(args.stage, args.folder, args.system, pcl)))
        return 0

    with tempfile.TemporaryDirectory(prefix="rdc_lidar_bench_") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        if args.las is not None:
            shutil.copyfile(args.las, folder / "cloud.las")
        else:
            xyz, colors = generate_cloud(args.points)
            write_las(folder / "cloud.las", xyz, colors)
            del xyz, colors
        generation_s = time.perf_counter() - start
        report: dict[str, Any] = {
            "benchmark": "lidar_prep",
            "input": str(args.las) if args.las is not None else "generated",
            "options": _defaults(),
            "cpus": os.cpu_count(),
            "load_average_1min_before": round(os.getloadavg()[0], 2),
            "generation_s": round(generation_s, 1),
        }
        repeats = {"sor": args.repeats, "pcl_sor": args.repeats}
        stages = ["las2ply", "sor", "normals"] + (["pcl_sor"] if pcl is not None else [])
        for stage in stages:
            runs = [_run_in_process(stage, folder, args.system, pcl)]
            runs += [_run_in_process(stage, folder, args.system, pcl)
                     for _ in range(repeats.get(stage, 1) - 1)]  # fmt: skip
            done = [r for r in runs if r is not None]
            report[stage] = _median_of(done) if len(done) == len(runs) else {"error": "see stderr"}
        report["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    las2ply, sor, normals = (report[s] for s in ("las2ply", "sor", "normals"))
    if all("seconds" in s for s in (las2ply, sor, normals)):
        n = report["points"] = las2ply["points"]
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
    pcl_sor = report.get("pcl_sor", {})
    if "seconds" in pcl_sor and "seconds" in sor:
        report["sor_time_ratio_rdc_to_pcl"] = round(sor["seconds"] / pcl_sor["seconds"], 3)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
