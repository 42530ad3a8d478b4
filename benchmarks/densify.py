"""Benchmark of step 7 on a CPU: the CPU multi-view stereo against the sparse cloud.

A rendered scene with exact poses (the textured pit of `tests/sfm/rendered_scene.py`:
a floor and four sloped walls seen from a 4 x 3 grid of cameras 6 m above it), its
model built from the true poses with sparse points on the true surface, at
`--width` x `--height` (default 1920 x 1080). Step 7 runs on it in a fresh process
(so that its peak memory is its own) twice: `--dense_method cpu` at
`--dense_max_image_size` (default: the option's default) and `--dense_method sparse`.

Prints one JSON object, for each method: `s_per_image` (the step's wall time over
the images), `cpu_s_per_image`, `peak_rss_mb` (the process's peak resident memory,
Python and the libraries included), `points`, `coverage` (the share of the images'
pixels, at `--max_image_size`'s size, that a cloud point projects into: 1 for a cloud
covering every view), and against the true surface `abs_rel_median` (|height error| /
the camera's distance, along the vertical) and `outliers` (the share more than 5 % off).

Usage: `python benchmarks/densify.py [--width W --height H] [--dense_max_image_size N]`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from _common import max_rss_mb

from rdc.options import DenseMethod, PipelineOptions, default_of

HEIGHT_M = 6.0


def _scene(root: Path, width: int, height: int) -> None:
    from rdc.formats.colmap_model import write_model
    from rdc.layout import Layout
    from tests.sfm.rendered_scene import render_scene
    from tests.sfm.test_cpu_mvs import true_model

    layout = Layout.from_folders(root / "in", root / "ws", root / "r", root / "c")
    focal = 300.0 * width / 320
    scene = render_scene(
        layout.workspace.colmap_img_root, grid=(4, 3), size=(width, height), focal=focal
    )
    write_model(true_model(scene), layout.workspace.georef_full)


def _run(root: str, method: str, max_image_size: int) -> dict[str, Any]:
    """Step 7 on the scene in `root` (in a worker process): time, memory, the cloud's scores."""
    import pycolmap

    from rdc.formats.cloud_io import read_ply
    from rdc.layout import Layout
    from rdc.sfm.step import run_densification
    from rdc.steps import Context
    from tests.sfm.test_cpu_mvs import surface_z

    base = Path(root)
    layout = Layout.from_folders(base / "in", base / "ws", base / "r", base / "c")
    options = PipelineOptions(dense_method=DenseMethod(method), dense_max_image_size=max_image_size)
    started, cpu = time.perf_counter(), time.process_time()
    ply, _ = run_densification(Context(options, layout))
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    peak_mb = max_rss_mb()
    xyz = read_ply(ply).xyz.astype(np.float64)
    rec = pycolmap.Reconstruction(layout.workspace.georef_full)
    images = rec.num_reg_images()
    covered = total = 0
    for image in rec.images.values():
        camera = image.camera
        scale = min(1.0, max_image_size / max(camera.width, camera.height))
        width, height = round(camera.width * scale), round(camera.height * scale)
        cam = xyz @ image.cam_from_world().rotation.matrix().T + image.cam_from_world().translation
        front = cam[:, 2] > 0
        uv = np.asarray(camera.img_from_cam(cam[front])) * scale
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        hit = np.zeros((height, width), dtype=bool)
        hit[uv[inside, 1].astype(int), uv[inside, 0].astype(int)] = True
        covered, total = covered + int(hit.sum()), total + width * height
    rel = np.abs(xyz[:, 2] - surface_z(xyz[:, :2])) / (HEIGHT_M - surface_z(xyz[:, :2]))
    return {
        "images": images,
        "s_per_image": round(wall / images, 3),
        "cpu_s_per_image": round(cpu / images, 3),
        "peak_rss_mb": round(peak_mb, 1),
        "points": len(xyz),
        "coverage": round(covered / total, 4),
        "abs_rel_median": float(np.median(rel)),
        "outliers": float(np.mean(rel > 0.05)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1920)
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument(
        "--dense_max_image_size", type=int, default=default_of("dense_max_image_size")
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rdc_densify_") as tmp:
        started = time.perf_counter()
        _scene(Path(tmp), args.width, args.height)
        result: dict[str, Any] = {
            "size": f"{args.width}x{args.height}",
            "dense_max_image_size": args.dense_max_image_size,
            "scene_s": round(time.perf_counter() - started, 1),
        }
        for method in ("cpu", "sparse"):
            with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
                result[method] = pool.submit(_run, tmp, method, args.dense_max_image_size).result()
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
