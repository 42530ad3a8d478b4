"""Benchmark of ground-truth creation (step 10): seconds per frame and peak memory.

Two sites:

- `--scene DIR`, a synthetic scene (`python -m rdc.cli.synthetic --preset medium
  --out DIR`, the reference for this benchmark): its whole lidar (every scan,
  in the world frame of its truth), an occlusion mesh made from it as step 9
  makes it (radius normals, voxel subsampling and trimmed Poisson at
  `--mesh_resolution`, lidar splats with `--splats`; built once and kept in
  `--mesh_cache`), and frames spread evenly over its videos, at their true
  poses with their own cameras;
- without `--scene`, a procedural site built in seconds: a displaced terrain
  grid and box buildings (about 1 million triangles, used as the occlusion
  mesh), a 5-million-point cloud sampled on it, and 1920 x 1080 OPENCV frames
  of a drone flying over it at 35 m, looking 40 degrees down.

In the same run, with the same worker processes:

- `raycast_s_per_frame`: the occlusion depth alone (Embree ray casting of
  every pixel): the bound no mesh-based depth renderer beats;
- `s_per_frame`: the whole ground truth (ray casting, frustum culling,
  projection, occlusion test, z-buffer, boundary band, writing both gzip
  files, depth and occlusion depth, as step 10 does), wall-clock time over
  frames; `s_per_frame_depth_only` without the occlusion depth file;
- `peak_rss_mb`: the peak of the summed resident memory of the parent and its
  workers during ground-truth creation, sampled every 50 ms (shared
  copy-on-write pages count once per process, so this overestimates); the
  occlusion mesh's construction is measured apart (`mesh_build_*`);
- `cpu_s_per_frame`, `raycast_cpu_s_per_frame`: the workers' CPU seconds per
  frame, which other programs on a busy machine do not inflate; their ratio
  is the cost of everything but ray casting, and `cpu_s_per_frame / workers`
  what a frame takes on an idle machine.

Prints one JSON object. Usage:
`python benchmarks/gt_creation.py [--scene DIR [--mesh_cache DIR]] [--frames N]`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap
from _common import MemorySampler, children_cpu_s

from rdc.cli import entry_point
from rdc.errors import RdcError
from rdc.formats.cloud_io import read_las
from rdc.formats.mesh import TriangleMesh, read_mesh, write_mesh
from rdc.gt.ground_truth import (
    CameraSpec,
    FrameJob,
    GroundTruthOptions,
    GroundTruthRenderer,
    build_renderer,
    create_ground_truth,
    default_workers,
    init_worker,
)
from rdc.gt.occlusion_mesh import poisson_occlusion_mesh
from rdc.gt.splats import create_splats
from rdc.lidar.filtering import voxel_means
from rdc.lidar.normals import estimate_normals
from rdc.options import default_of
from rdc.synthetic.truth import SceneTruth, load_truth
from tests.gt.demo_scene import (
    box_triangles,
    look_at,
    sample_surface,
    terrain_triangles,
)

SITE_M = 300.0
GRID = 700  # 699^2 x 2 = 977k terrain triangles
POINTS = 5_000_000
WIDTH, HEIGHT = 1920, 1080


@dataclass
class Site:
    """What ground truth is made from: lidar points, occluding meshes, frames."""

    xyz: np.ndarray
    """(N, 3) float32 lidar points, world frame."""
    occluders: list[TriangleMesh]
    jobs: list[FrameJob]
    info: dict[str, Any] = field(default_factory=dict)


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


def procedural_site(frames: int) -> Site:
    """The procedural site (module docstring) and `frames` frames over it."""
    mesh, xyz = make_site()
    return Site(xyz, [mesh], make_jobs(frames), {"site": "procedural"})


def scene_lidar(scene_dir: Path, truth: SceneTruth) -> np.ndarray:
    """(N, 3) float32 points of every scan of a synthetic scene, in its truth's world frame.

    Each scan is moved by its `true_from_written_world` (the offset the second
    scan was given), as step 8's alignment of the scans would.
    """
    parts = []
    for scan in truth.scene["lidar"]:
        xyz = read_las(scene_dir / "Input" / scan["path"]).xyz(truth.centroid)
        true_from_written = np.asarray(scan["true_from_written_world"], dtype=np.float64)
        parts.append(
            (xyz @ true_from_written[:3, :3].T + true_from_written[:3, 3]).astype(np.float32)
        )
    return np.concatenate(parts)


def build_occluders(
    xyz: np.ndarray, resolution_m: float, splats: bool
) -> tuple[list[TriangleMesh], dict[str, float]]:
    """The occlusion mesh (and lidar splats) of `xyz` as step 9 makes them, with its defaults."""
    timings = {}
    start = time.perf_counter()
    normals = estimate_normals(
        xyz,
        method=default_of("normals_method"),
        k=default_of("normals_neighbours"),
        radius_m=default_of("normals_radius"),
    )
    timings["normals_s"] = time.perf_counter() - start
    start = time.perf_counter()
    sub_xyz, sub_normals, _ = voxel_means(xyz, resolution_m, normals)
    assert sub_normals is not None
    meshes = [poisson_occlusion_mesh(sub_xyz, sub_normals, resolution_m)]
    timings["poisson_s"] = time.perf_counter() - start
    if splats:
        start = time.perf_counter()
        threshold = default_of("splat_threshold")
        meshes.append(create_splats(xyz, normals, meshes[0], threshold, 2.5 * threshold, True))
        timings["splats_s"] = time.perf_counter() - start
    return meshes, timings


def cached_occluders(
    scene_dir: Path, xyz: np.ndarray, resolution_m: float, splats: bool, cache: Path | None
) -> tuple[list[TriangleMesh], dict[str, Any]]:
    """`build_occluders`, or what an earlier run with the same inputs left in `cache`."""
    digest = hashlib.sha256((scene_dir / "truth" / "scene.json").read_bytes()).hexdigest()
    key = {"scene": digest, "mesh_resolution_m": resolution_m, "splats": splats}
    names = ["occlusion_mesh.ply"] + (["splats.ply"] if splats else [])
    key_file = None if cache is None else cache / "key.json"
    if key_file is not None and key_file.is_file() and json.loads(key_file.read_text()) == key:
        assert cache is not None
        return [read_mesh(cache / name) for name in names], {"mesh_from_cache": True}
    with MemorySampler() as memory:
        start = time.perf_counter()
        meshes, timings = build_occluders(xyz, resolution_m, splats)
        total_s = time.perf_counter() - start
    info: dict[str, Any] = {
        "mesh_from_cache": False,
        "mesh_build_s": total_s,
        **{f"mesh_build_{k}": v for k, v in timings.items()},
        "mesh_build_peak_rss_mb": memory.peak_kb / 1024,
    }
    if cache is not None and key_file is not None:
        cache.mkdir(parents=True, exist_ok=True)
        key_file.unlink(missing_ok=True)
        for name, mesh in zip(names, meshes, strict=True):
            write_mesh(cache / name, mesh)
        key_file.write_text(json.dumps(key))  # last: the cache is complete
    return meshes, info


def scene_jobs(truth: SceneTruth, frames: int) -> list[FrameJob]:
    """`frames` frames spread evenly over the scene's videos with depth, at their true poses."""
    every = []
    for stem in truth.video_stems:
        video = truth.video(stem)
        if not video.has_depth:
            continue
        c = video.camera
        camera = CameraSpec(c.model, c.width, c.height, tuple(c.params))
        for i, frame in enumerate(video.frames):
            name = f"{stem}/{stem}_{frame:05d}.jpg"
            every.append(
                FrameJob(name, camera, video.cam_from_world_r[i], video.cam_from_world_t[i])
            )
    if not every:
        raise RdcError("this scene has no video with depth", path=truth.root)
    picks = np.unique(np.linspace(0, len(every) - 1, min(frames, len(every))).round().astype(int))
    return [every[i] for i in picks]


def scene_site(
    scene_dir: Path, frames: int, resolution_m: float, splats: bool, cache: Path | None
) -> Site:
    """A synthetic scene's lidar, occlusion mesh and video frames (module docstring)."""
    truth = load_truth(scene_dir / "truth")
    xyz = scene_lidar(scene_dir, truth)
    occluders, info = cached_occluders(scene_dir, xyz, resolution_m, splats, cache)
    info = {
        "site": f"synthetic {truth.scene['preset']} (seed {truth.scene['seed']})",
        "mesh_resolution_m": resolution_m,
        "splats": splats,
        "occlusion_mesh_triangles": len(occluders[0]),
        "splat_triangles": sum(len(m) for m in occluders[1:]),
        **info,
    }
    return Site(xyz, occluders, scene_jobs(truth, frames), info)


_RENDERER: list[GroundTruthRenderer] = []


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


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument(
        "--scene",
        type=Path,
        help="a synthetic scene folder (python -m rdc.cli.synthetic --preset medium --out DIR); "
        "default: the procedural site",
    )
    parser.add_argument(
        "--mesh_cache",
        type=Path,
        help="with --scene: keep the occlusion mesh here and reuse it when the scene and "
        "settings are the same (normals and Poisson of the whole lidar take minutes)",
    )
    parser.add_argument(
        "--mesh_resolution", type=float, default=default_of("mesh_resolution"), help="metres"
    )
    parser.add_argument("--splats", action="store_true", help="with --scene: lidar splats too")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    if args.scene is not None:
        site = scene_site(
            args.scene, args.frames, args.mesh_resolution, args.splats, args.mesh_cache
        )
    else:
        site = procedural_site(args.frames)
    setup_s = time.perf_counter() - start
    jobs = site.jobs
    frames = len(jobs)
    camera = jobs[0].camera
    with MemorySampler() as memory:
        options = GroundTruthOptions(tolerance_m=0.01, boundary_radius_m=0.01)
        start = time.perf_counter()
        renderer = build_renderer(site.xyz, site.occluders, options)
        index_s = time.perf_counter() - start
        del site.xyz, site.occluders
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
        middle = jobs[len(jobs) // 2]
        start = time.perf_counter()
        single = renderer.render_job(middle)
        single_s = time.perf_counter() - start
        start = time.perf_counter()
        renderer.occlusion_depth(middle.camera.camera(), middle.rotation, middle.translation)
        single_raycast_s = time.perf_counter() - start
    result = {
        **site.info,
        "frames": frames,
        "workers": args.workers,
        "camera_model": camera.model,
        "width": camera.width,
        "height": camera.height,
        "points": len(renderer.index),
        "triangles": renderer.scene.num_triangles,
        "s_per_frame": total_s / frames,
        "raycast_s_per_frame": raycast_s / frames,
        "ratio_to_raycast": total_s / raycast_s,
        "s_per_frame_depth_only": depth_only_s / frames,
        "ratio_to_raycast_depth_only": depth_only_s / raycast_s,
        "peak_rss_mb": memory.peak_kb / 1024,
        "cpu_s_per_frame": total_cpu / frames,
        "raycast_cpu_s_per_frame": raycast_cpu / frames,
        "cpu_ratio_to_raycast": total_cpu / raycast_cpu,
        "cpu_ratio_to_raycast_depth_only": depth_only_cpu / raycast_cpu,
        "idle_machine_s_per_frame_estimate": total_cpu / frames / args.workers,
        "load_average_1min": os.getloadavg()[0],
        "one_frame_in_process_s": single_s,
        "one_frame_raycast_in_process_s": single_raycast_s,
        "points_in_frustum_one_frame": single.points_in_frustum,
        "gt_pixels_one_frame": single.valid_pixels,
        "written_mb_per_frame": written_mb / frames,
        "site_setup_s": setup_s,
        "index_and_scene_build_s": index_s,
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
        "pycolmap": pycolmap.__version__,
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
