"""`main_pipeline_no_lidar.py` from its first step on the tiny synthetic scene without its
lidar, scored against the truth."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rdc.synthetic.evaluate import evaluate
from tests.conftest import TINY_FLAGS

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_no_lidar_pipeline_on_the_tiny_scene(tiny_scene: Path, tmp_path: Path) -> None:
    given = tmp_path / "in"
    shutil.copytree(tiny_scene / "Input", given, ignore=shutil.ignore_patterns("Lidar"))
    folders = [
        "--input_folder", str(given), "--workspace", str(tmp_path / "ws"),
        "--raw_output_folder", str(tmp_path / "raw"),
        "--converted_output_folder", str(tmp_path / "conv"),
    ]  # fmt: skip
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline_no_lidar.py"), *folders,
        *TINY_FLAGS, "--log", str(tmp_path / "run.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    for step in range(2, 12):  # its own steps, from the pictures on
        line = next(x for x in result.stdout.splitlines() if x.startswith(f"  step {step:>2} "))
        assert ": done" in line, line
    assert "step  8 Reconstruction point cloud" in result.stdout
    log = (tmp_path / "run.log").read_text()
    assert "metres only as far as the georegistration's scale is right" in log
    # step 8 wrote the identity registration: the cloud is the reconstruction's own
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "ws" / "matrix_thorough.txt"), np.eye(4))

    scores = evaluate(tiny_scene / "truth", tmp_path / "conv" / "dataset")
    assert not scores["missing_videos"]
    overall = scores["overall"]
    print(
        f"no lidar: {overall['frames_localized']}/{overall['frames_in_truth']} localized, "
        f"{overall['frames_with_depth']} with depth, density {overall['density']:.3f}, median "
        f"|rel| {overall['abs_rel_median']:.4f}, outliers {overall['outlier_rate']:.4f}, ATE "
        f"{overall['ate_rmse_m']:.3f} m, scale {overall['scale']:.4f}"
    )
    assert overall["frames_localized"] == overall["frames_in_truth"]
    assert overall["frames_with_depth"] >= 0.8 * overall["frames_in_truth"]
    # Figures on tiny, CPU (step 7's CPU multi-view stereo), 2026-12-17: 165 of 180 frames
    # with depth, density 72.2 %, median |rel| 0.67 % (the GPS's metres: scale 0.9904),
    # outliers 1.14 %, ATE 1.0 cm (the sparse cloud gave 12.6 %, 1.54 %, 2.8 %). Bounds
    # about twice those, the density's about half.
    assert overall["density"] > 0.4
    assert overall["abs_rel_median"] < 0.015
    assert overall["outlier_rate"] < 0.025
    assert overall["ate_rmse_m"] < 0.02
    assert abs(overall["scale"] - 1) < 0.02

    rerun = subprocess.run([*command, "--resume_work"], env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 10  # steps 2 to 11
