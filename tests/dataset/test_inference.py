"""The toolkit's inference helper on the converted tiny scene: frames, poses, timing, npz."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dataset_scene import HEIGHT, RESOLUTION, STEM, WIDTH, TinyScene
from evaluation_toolkit.dataset import EvaluationError

from evaluation_toolkit import InferenceFramework

STEP_M = 2 * np.hypot(0.1, 0.5)
"""Metric distance between consecutive frames of the tiny scene."""


def _file(frame: int) -> str:
    return f"{RESOLUTION}/{STEM}/{STEM}_{frame:05d}.jpg"


def test_a_sample_gives_earlier_frames_by_displacement(
    converted: TinyScene, tmp_path: Path
) -> None:
    engine = InferenceFramework(converted.dataset_root, [_file(9), _file(2)], max_shift=10)
    sample = engine[0]
    # Frames 9, 8, 7, 6 (interpolated: its pose is valid) and 5; frame 4 has no pose.
    assert len(sample) == 5
    # Index 0 is the test frame itself: inv(pose) @ pose leaves ~1e-16 m, not an exact 0.
    np.testing.assert_allclose(sample.displacements, STEP_M * np.arange(5), rtol=1e-6, atol=1e-9)
    image, intrinsics, pose = sample.get_frame()
    assert image.shape == (HEIGHT // 2, WIDTH // 2, 3) and image.dtype == np.uint8
    np.testing.assert_allclose(intrinsics, [[15, 0, 8], [0, 15, 6], [0, 0, 1]])
    np.testing.assert_allclose(pose, np.eye(4)[:3], atol=1e-9)
    _, _, previous_pose = sample.get_previous_frame(displacement=2.1)
    assert sample.choose_shift(displacement=2.1) == 2
    assert np.linalg.norm(previous_pose[:, 3]) == pytest.approx(2 * STEP_M, rel=1e-6)
    # Frame 7 seen from frame 9: 2 steps behind along the motion (0.1, 0, 0.5), rotated back.
    assert previous_pose[2, 3] < 0
    with pytest.raises(EvaluationError):
        sample.choose_shift(max_rotation=0.01)  # 0.02 rad per frame
    elapsed = engine.finish_frame(np.ones((HEIGHT // 2, WIDTH // 2)))
    assert elapsed >= 0
    assert len(engine[1]) == 2  # frame 2: only frame 1 before it
    engine.finish_frame(np.full((1, HEIGHT // 2, WIDTH // 2), 2.0))
    mean_time, estimates = engine.finalize(tmp_path / "out.npz")
    assert mean_time >= 0 and sorted(estimates) == sorted([_file(9), _file(2)])
    with np.load(tmp_path / "out.npz") as npz:
        assert npz[_file(2)].shape == (HEIGHT // 2, WIDTH // 2) and npz[_file(2)][0, 0] == 2.0


def test_a_test_frame_without_pose_is_refused(converted: TinyScene) -> None:
    with pytest.raises(EvaluationError, match="no pose"):
        InferenceFramework(converted.dataset_root, [_file(4)])[0]
