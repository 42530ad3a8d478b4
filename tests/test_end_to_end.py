"""The whole pipeline on the tiny synthetic scene, scored against its truth."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rdc.synthetic.evaluate import evaluate

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_main_pipeline_on_the_tiny_scene(tiny_scene: Path, tmp_path: Path) -> None:
    before = sorted((p, p.stat().st_mtime_ns) for p in (tiny_scene / "Input").rglob("*"))
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"),
        "--input_folder", str(tiny_scene / "Input"),
        "--workspace", str(tmp_path / "ws"),
        "--raw_output_folder", str(tmp_path / "raw"),
        "--converted_output_folder", str(tmp_path / "conv"),
        "--total_frames", "40", "--match_method", "exhaustive", "--filter_models", "--splats",
        "--log", str(tmp_path / "run.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Summary:" in result.stdout
    assert "320x240/flight_01:" in result.stdout and "frames with ground truth" in result.stdout
    assert sorted((p, p.stat().st_mtime_ns) for p in (tiny_scene / "Input").rglob("*")) == before

    scores = evaluate(tiny_scene / "truth", tmp_path / "conv" / "dataset")
    overall = scores["overall"]
    assert not scores["missing_videos"]
    assert overall["frames_localized"] >= 0.9 * overall["frames_in_truth"]
    assert overall["frames_with_depth"] >= 0.7 * overall["frames_in_truth"]
    # Figures on tiny (2026-12-13): ATE 1.1 cm, median |rel| 0.30 %, outliers 0.87 %,
    # density 57 %. The bounds leave room for run-to-run changes of the reconstruction.
    assert overall["ate_rmse_m"] < 0.05
    assert overall["abs_rel_median"] < 0.01
    assert overall["outlier_rate"] < 0.02
    assert overall["density"] > 0.4

    rerun = subprocess.run([*command, "--resume_work"], env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 11
