"""`--triangulate`: each chunk of a video's frames re-triangulated after its registration,
then a short bundle adjustment of its new frames (the low-fps model's images held)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pycolmap
import pytest

from rdc.layout import RawOutput
from rdc.synthetic.model_errors import model_errors
from tests.conftest import PROJECT_ROOT, TINY_PIPELINE_FLAGS, PartialWorkspace

VIDEO = ("320x240", "flight_01")


def _chunk_points(raw: RawOutput) -> int:
    models = raw.video_models(*VIDEO)
    return pycolmap.Reconstruction(models.chunk_model(0)).num_points3D()


@pytest.mark.slow
def test_triangulate_adds_the_new_frames_points_and_keeps_them_in_place(
    tiny_scene: Path, tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    run = tiny_partial_workspace.copy(tmp_path / "run")
    raw = RawOutput(run.raw)
    final = raw.video_models(*VIDEO).final_model
    before = model_errors(tiny_scene / "truth", final)

    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *run.folder_args(),
        *TINY_PIPELINE_FLAGS, "--resume_work", "--triangulate", "--begin_step", "6",
        "--skip_step", "7", "8", "9", "10", "11", "--log", str(tmp_path / "log.txt"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-3000:]
    log = (tmp_path / "log.txt").read_text()
    assert "options changed (triangulate: False -> True)" in log
    found = re.search(
        r"chunk re-triangulated and adjusted, \d+ images held: (\d+) -> (\d+) points, mean track "
        r"length ([\d.]+) -> ([\d.]+); mean reprojection error ([\d.]+) px, ([\d.]+) px after",
        log,
    )
    assert found is not None, log[-3000:]
    print(found.group(0))
    points_before, points, track_before, track_after, error_before, error_after = map(
        float, found.groups()
    )
    # the new frames' points triangulated (with step 6's nearby pairs mostly new short tracks:
    # the mean track length may fall, 12.69 -> 12.21 in a CI run), then the adjustment
    # lowered their error
    assert points == _chunk_points(raw)
    assert points > points_before or track_after > track_before
    # `<=`, not `<`: the adjustment starts at its optimum. Each new frame's pose was refined
    # on its registration and each new point triangulated at its best for those poses, with
    # the model's 42 images held: measured 0.32100 px before and after (2026-12-25; 0.348
    # both in 2026-12-17's CI at 3 decimals). An adjustment never raises the error.
    assert error_after <= error_before

    after = model_errors(tiny_scene / "truth", final)
    # and the adjustment held the model's frame: the frames are where they were
    assert after["images"] >= before["images"] - 2
    assert after["centre_error_median_m"] <= before["centre_error_median_m"] + 0.02
    assert after["rotation_error_median_deg"] <= before["rotation_error_median_deg"] + 0.05
