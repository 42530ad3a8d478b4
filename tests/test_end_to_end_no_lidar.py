"""`main_pipeline_no_lidar.py` on the tiny synthetic scene without its lidar, scored."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rdc.synthetic.evaluate import evaluate
from tests.conftest import TINY_PIPELINE_FLAGS, PartialWorkspace

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_no_lidar_pipeline_on_the_tiny_scene(
    tiny_partial_workspace: PartialWorkspace, tiny_scene: Path, tmp_path: Path
) -> None:
    """Steps 8 to 11 of `main_pipeline_no_lidar.py` (its own cloud cleaning, then the
    occlusion mesh, ground truth and dataset from that cloud) on a copy of the shared tiny
    workspace: steps 2 to 7 are the same steps in both pipelines and the shared run made them
    (`tests/test_end_to_end.py` runs the whole of the lidar pipeline)."""
    copy = tiny_partial_workspace.copy(tmp_path / "copy")
    shutil.rmtree(copy.input / "Lidar")
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline_no_lidar.py"), *copy.folder_args(),
        *TINY_PIPELINE_FLAGS, "--log", str(tmp_path / "run.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(
        [*command, "--begin_step", "8"], env=env, capture_output=True, text=True, timeout=1500
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Summary:" in result.stdout and "step  8 Reconstruction point cloud" in result.stdout
    assert "320x240/flight_01:" in result.stdout and "frames with ground truth" in result.stdout
    log = (tmp_path / "run.log").read_text()
    assert "metres only as far as the georegistration's scale is right" in log
    assert (copy.workspace / "matrix_thorough.txt").is_file()

    scores = evaluate(tiny_scene / "truth", copy.converted / "dataset")
    flight = scores["videos"]["320x240/flight_01"]
    assert flight["frames_localized"] >= 0.9 * flight["frames_in_truth"]
    assert flight["frames_with_depth"] >= 0.7 * flight["frames_in_truth"]
    # Figures on tiny, CPU (the sparse cloud), 2026-12-13, both videos: 161 of 180 frames with
    # depth, density 14 % (62 % with the lidar), median |rel| 0.68 %, outliers 4.9 %, ATE
    # 1.1 cm, scale 1.0017 (the georegistration's). Loose bounds that still catch a broken step.
    assert flight["density"] > 0.05
    assert flight["abs_rel_median"] < 0.02
    assert flight["outlier_rate"] < 0.12
    assert flight["ate_rmse_m"] < 0.05
    assert abs(flight["scale"] - 1) < 0.03

    rerun = subprocess.run(
        [*command, "--begin_step", "8", "--resume_work"], env=env, capture_output=True, text=True
    )
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 4  # steps 8 to 11
