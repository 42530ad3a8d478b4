"""`main_pipeline_no_lidar.py` on the tiny synthetic scene without its lidar, scored."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rdc.synthetic.evaluate import evaluate

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_no_lidar_pipeline_on_the_tiny_scene(tiny_scene: Path, tmp_path: Path) -> None:
    source = tiny_scene / "Input"
    input_folder = tmp_path / "Input"
    for folder in ("Pictures", "Videos"):
        shutil.copytree(source / folder, input_folder / folder)
    assert not (input_folder / "Lidar").exists()
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline_no_lidar.py"),
        "--input_folder", str(input_folder),
        "--workspace", str(tmp_path / "ws"),
        "--raw_output_folder", str(tmp_path / "raw"),
        "--converted_output_folder", str(tmp_path / "conv"),
        "--total_frames", "40", "--match_method", "exhaustive", "--filter_models",
        "--log", str(tmp_path / "run.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Summary:" in result.stdout and "step  8 Reconstruction point cloud" in result.stdout
    assert "320x240/flight_01:" in result.stdout and "frames with ground truth" in result.stdout
    log = (tmp_path / "run.log").read_text()
    assert "metres only as far as the georegistration's scale is right" in log

    scores = evaluate(tiny_scene / "truth", tmp_path / "conv" / "dataset")
    overall = scores["overall"]
    assert not scores["missing_videos"]
    assert overall["frames_localized"] >= 0.9 * overall["frames_in_truth"]
    assert overall["frames_with_depth"] >= 0.7 * overall["frames_in_truth"]
    # Figures on tiny, CPU (the sparse cloud), 2026-12-13: 161 of 180 frames with depth,
    # density 14 % (62 % with the lidar), median |rel| 0.68 %, outliers 4.9 %, ATE 1.1 cm,
    # scale 1.0017 (the georegistration's). Loose bounds that still catch a broken step.
    assert overall["density"] > 0.05
    assert overall["abs_rel_median"] < 0.02
    assert overall["outlier_rate"] < 0.12
    assert overall["ate_rmse_m"] < 0.05
    assert abs(overall["scale"] - 1) < 0.03

    rerun = subprocess.run([*command, "--resume_work"], env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 10
