"""`benchmarks/gt_creation.py --scene`: runs on a synthetic scene and reports what it measured."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from rdc.synthetic.truth import load_truth
from tests.conftest import tiny_scene  # noqa: F401  (session fixture)

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "gt_creation.py"


@pytest.fixture(scope="module")
def benchmark() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gt_creation_benchmark", BENCHMARK)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    sys.path.append(str(BENCHMARK.parent))  # its `import _common`, as when run as a script
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARK.parent))
    return module


def test_scene_lidar_is_in_the_truth_frame(benchmark: ModuleType, tiny_scene: Path) -> None:  # noqa: F811
    truth = load_truth(tiny_scene / "truth")
    xyz = benchmark.scene_lidar(tiny_scene, truth)
    assert xyz.dtype == np.float32
    assert len(xyz) == sum(scan["points"] for scan in truth.scene["lidar"])
    # the world frame is centred on the (first) scan's centroid
    assert np.abs(xyz.astype(np.float64).mean(axis=0)).max() < 1.0


def test_scene_jobs_spread_over_the_videos_with_depth(
    benchmark: ModuleType,
    tiny_scene: Path,  # noqa: F811
) -> None:
    truth = load_truth(tiny_scene / "truth")
    jobs = benchmark.scene_jobs(truth, 6)
    assert len(jobs) == 6
    stems = {job.name.split("/")[0] for job in jobs}
    with_depth = {s for s in truth.video_stems if truth.video(s).has_depth}
    assert stems == with_depth
    first = truth.video(jobs[0].name.split("/")[0])
    np.testing.assert_allclose(jobs[0].rotation, first.cam_from_world_r[0])
    assert (jobs[0].camera.width, jobs[0].camera.height) == (
        first.camera.width,
        first.camera.height,
    )


@pytest.mark.slow
def test_benchmark_on_a_scene_prints_its_measures(
    benchmark: ModuleType,
    tiny_scene: Path,  # noqa: F811
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    cache = tmp_path / "cache"
    argv = ["--scene", str(tiny_scene), "--frames", "3", "--workers", "1", "--splats"]
    assert benchmark.main([*argv, "--mesh_cache", str(cache)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["frames"] == 3 and first["mesh_from_cache"] is False
    assert first["occlusion_mesh_triangles"] > 10_000 and first["splat_triangles"] > 0
    assert first["triangles"] == first["occlusion_mesh_triangles"] + first["splat_triangles"]
    for key in ("s_per_frame", "raycast_s_per_frame", "peak_rss_mb", "mesh_build_s"):
        assert first[key] > 0, key
    assert first["gt_pixels_one_frame"] > 0.3 * first["width"] * first["height"]

    assert benchmark.main([*argv, "--mesh_cache", str(cache)]) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["mesh_from_cache"] is True
    assert second["triangles"] == first["triangles"]
    assert second["gt_pixels_one_frame"] == first["gt_pixels_one_frame"]
