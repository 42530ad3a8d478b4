"""Benchmark of ground-truth creation (step 10): seconds per frame and peak memory.

A procedural site (a displaced terrain grid and box buildings, about 1 million
triangles, used as the occlusion mesh), a 5-million-point lidar cloud sampled
on it, and 1920 x 1080 OPENCV frames of a drone flying over it at 35 m,
looking 40 degrees down. In the same run, with the same worker processes:

- `raycast_s_per_frame`: the occlusion depth alone (Embree ray casting of
  every pixel): the bound no mesh-based depth renderer beats;
- `s_per_frame`: the whole ground truth (ray casting, frustum culling,
  projection, occlusion test, z-buffer, boundary band, writing both gzip
  files, depth and occlusion depth, as step 10 does), wall-clock time over
  frames; `s_per_frame_depth_only` without the occlusion depth file;
- `peak_rss_mb`: the peak of the summed resident memory of the parent and its
  workers, sampled every 50 ms (shared copy-on-write pages count once per
  process, so this overestimates);
- `cpu_s_per_frame`, `raycast_cpu_s_per_frame`: the workers' CPU seconds per
  frame, which other programs on a busy machine do not inflate; their ratio
  is the cost of everything but ray casting, and `cpu_s_per_frame / workers`
  what a frame takes on an idle machine.

Prints one JSON object. Usage: `python benchmarks/gt_creation.py [--frames N]`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pycolmap

PROJECT_ROOT = Path(__file__).resolve().parents[1]
if str(PROJECT_ROOT) not in sys.path:  # run from a checkout without installing rdc
    sys.path.insert(0, str(PROJECT_ROOT))

from rdc.gt.demo_scene import (  # noqa: E402
    box_triangles,
    look_at,
    sample_surface,
    terrain_triangles,
)
from rdc.gt.ground_truth import (  # noqa: E402
    CameraSpec,
    FrameJob,
    GroundTruthOptions,
    GroundTruthRenderer,
    build_renderer,
    create_ground_truth,
    default_workers,
    init_worker,
)
from rdc.gt.mesh_io import TriangleMesh  # noqa: E402

SITE_M = 300.0
GRID = 700  # 699^2 x 2 = 977k terrain triangles
POINTS = 5_000_000
WIDTH, HEIGHT = 1920, 1080


def make_site(seed: int = 0) -> tuple[TriangleMesh, np.ndarray]:
    """(occlusion mesh, (N, 3) float32 lidar points) of the procedural site."""
    rng = np.random.default_rng(seed)
    vertices, faces = terrain_triangles(SITE_M, SITE_M / (GRID - 1), 4.0, seed)
    ground = vertices[faces]
    boxes = []
    for _ in range(200):
        centre = rng.uniform(-0.4 * SITE_M, 0.4 * SITE_M, 2)
        size = rng.uniform(4, 15, 2)
        height = rng.uniform(3, 20)
        lower = np.array([*(centre - size / 2), -2.0])
        upper = np.array([*(centre + size / 2), height])
        boxes.append(box_triangles(lower, upper))
    triangles = np.concatenate([ground, *boxes])
    area = (
        np.linalg.norm(
            np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1
        ).sum()
        / 2
    )
    xyz, _ = sample_surface(triangles, POINTS / area, 0.015, rng)
    mesh = TriangleMesh(triangles.reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3))
    return mesh, xyz.astype(np.float32)


def make_jobs(frames: int) -> list[FrameJob]:
    """Frames of a straight flight across the site, OPENCV 1920 x 1080, 40 degrees down."""
    focal = 0.8 * WIDTH
    params = (focal, focal, WIDTH / 2, HEIGHT / 2, -0.05, 0.01, 0.0005, -0.0003)
    camera = CameraSpec("OPENCV", WIDTH, HEIGHT, params)
    jobs = []
    for i, x in enumerate(np.linspace(-100, 100, frames)):
        centre = np.array([x, -60.0 + 0.2 * i, 35.0])
        target = centre + np.array([0.0, 35.0 / np.tan(np.radians(40)), -35.0])
        pose = look_at(centre, target)
        jobs.append(FrameJob(f"bench/frame_{i:05d}.jpg", camera, pose[:, :3], pose[:, 3]))
    return jobs


class MemorySampler:
    """Peak of the summed VmRSS of this process and its children, sampled in a thread."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self.peak_kb = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _rss_kb(pid: int) -> int:
        try:
            with open(f"/proc/{pid}/status") as status:
                for line in status:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1])
        except OSError:
            pass
        return 0

    def _tree(self) -> list[int]:
        pids = [os.getpid()]
        try:
            children = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").read_text()
            pids += [int(p) for p in children.split()]
        except OSError:
            pass
        return pids

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak_kb = max(self.peak_kb, sum(self._rss_kb(p) for p in self._tree()))
            time.sleep(self.period_s)

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


_RENDERER: list[GroundTruthRenderer] = []


def children_cpu_s() -> float:
    """User + system CPU seconds of the (waited-for) child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _raycast_only(job: FrameJob) -> int:
    occlusion = _RENDERER[0].occlusion_depth(job.camera.camera(), job.rotation, job.translation)
    return int(np.isfinite(occlusion).sum())


def _frustum_points(job: FrameJob) -> int:
    return _RENDERER[0].render_job(job).points_in_frustum


def time_raycast(renderer: GroundTruthRenderer, jobs: list[FrameJob], workers: int) -> float:
    """Wall-clock seconds of ray casting every job with `workers` forked processes."""
    _RENDERER[:] = [renderer]
    start = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(workers, initializer=init_worker) as pool:
        list(pool.imap_unordered(_raycast_only, jobs, chunksize=1))
        pool.close()
        pool.join()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args(argv)

    with MemorySampler() as memory:
        start = time.perf_counter()
        mesh, xyz = make_site()
        setup_s = time.perf_counter() - start
        options = GroundTruthOptions(tolerance_m=0.01, boundary_radius_m=0.01)
        start = time.perf_counter()
        renderer = build_renderer(xyz, [mesh], options)
        index_s = time.perf_counter() - start
        del xyz
        jobs = make_jobs(args.frames)
        # warm-up: ray cache, page faults (not timed)
        renderer.render_job(jobs[0])
        cpu = children_cpu_s()
        raycast_s = time_raycast(renderer, jobs, args.workers)
        raycast_cpu = children_cpu_s() - cpu
        with tempfile.TemporaryDirectory(prefix="rdc_gt_bench_") as folder:
            cpu = children_cpu_s()
            start = time.perf_counter()
            create_ground_truth(
                jobs,
                renderer,
                Path(folder) / "depth",
                Path(folder) / "occlusion",
                workers=args.workers,
            )
            total_s = time.perf_counter() - start
            total_cpu = children_cpu_s() - cpu
            written_mb = sum(p.stat().st_size for p in Path(folder).rglob("*.gz")) / 2**20
        with tempfile.TemporaryDirectory(prefix="rdc_gt_bench_") as folder:
            cpu = children_cpu_s()
            start = time.perf_counter()
            create_ground_truth(jobs, renderer, Path(folder) / "depth", workers=args.workers)
            depth_only_s = time.perf_counter() - start
            depth_only_cpu = children_cpu_s() - cpu
        start = time.perf_counter()
        single = renderer.render_job(jobs[len(jobs) // 2])
        single_s = time.perf_counter() - start
        start = time.perf_counter()
        renderer.occlusion_depth(
            jobs[len(jobs) // 2].camera.camera(),
            jobs[len(jobs) // 2].rotation,
            jobs[len(jobs) // 2].translation,
        )
        single_raycast_s = time.perf_counter() - start
    result = {
        "frames": args.frames,
        "workers": args.workers,
        "width": WIDTH,
        "height": HEIGHT,
        "points": len(renderer.index),
        "triangles": renderer.scene.num_triangles,
        "s_per_frame": total_s / args.frames,
        "raycast_s_per_frame": raycast_s / args.frames,
        "ratio_to_raycast": total_s / raycast_s,
        "s_per_frame_depth_only": depth_only_s / args.frames,
        "ratio_to_raycast_depth_only": depth_only_s / raycast_s,
        "peak_rss_mb": memory.peak_kb / 1024,
        "cpu_s_per_frame": total_cpu / args.frames,
        "raycast_cpu_s_per_frame": raycast_cpu / args.frames,
        "cpu_ratio_to_raycast": total_cpu / raycast_cpu,
        "cpu_ratio_to_raycast_depth_only": depth_only_cpu / raycast_cpu,
        "idle_machine_s_per_frame_estimate": total_cpu / args.frames / args.workers,
        "load_average_1min": os.getloadavg()[0],
        "one_frame_in_process_s": single_s,
        "one_frame_raycast_in_process_s": single_raycast_s,
        "points_in_frustum_one_frame": single.points_in_frustum,
        "gt_pixels_one_frame": single.valid_pixels,
        "written_mb_per_frame": written_mb / args.frames,
        "site_setup_s": setup_s,
        "index_and_scene_build_s": index_s,
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
        "pycolmap": pycolmap.__version__,
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
