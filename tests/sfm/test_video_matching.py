"""`--video_matching`: step 6's nearby pairs (the default) against the original's
sequential matching with loop detection, and the second chance of the frames left out."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rdc.formats.lists import read_list, write_list
from rdc.layout import RawOutput, Workspace
from rdc.options import PipelineOptions, VideoMatching
from rdc.sfm import localization
from rdc.sfm.localization import VideoLocalizer, videos_to_localize
from rdc.sfm.thorough import backend_for, thorough_images
from rdc.sfm.video_pairs import FramePairing
from rdc.step_options import LocalizationStepOptions
from rdc.synthetic.model_errors import model_errors
from tests.conftest import PROJECT_ROOT, TINY_PIPELINE_FLAGS, PartialWorkspace

PROFILE = Path(".rdc") / "profiles" / "video_localization.json"


def _matching(workspace: Path) -> dict[str, float]:
    return json.loads((workspace / PROFILE).read_text())["phases"]["matching"]


def _frames(tiny_scene: Path, raw: Path) -> dict[str, dict[str, float]]:
    models = sorted((raw / "models").glob("*/*/final"))
    assert models
    return {m.parent.name: model_errors(tiny_scene / "truth", m) for m in models}


@pytest.mark.slow
def test_sequential_matching_localizes_as_the_nearby_pairs_with_more_pairs(
    tiny_scene: Path, tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    run = tiny_partial_workspace.copy(tmp_path / "run")
    nearby, nearby_frames = _matching(run.workspace), _frames(tiny_scene, run.raw)
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *run.folder_args(),
        *TINY_PIPELINE_FLAGS, "--resume_work", "--video_matching", "sequential",
        "--begin_step", "6", "--skip_step", "7", "8", "9", "10", "11",
        "--log", str(tmp_path / "log.txt"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (
        "options changed (video_matching: 'nearby' -> 'sequential')"
        in (tmp_path / "log.txt").read_text()
    )
    sequential, sequential_frames = _matching(run.workspace), _frames(tiny_scene, run.raw)
    # the same frames, as well placed, from far fewer pairs
    assert nearby["pairs"] * 2 < sequential["pairs"]
    assert set(nearby_frames) == set(sequential_frames)
    for video, theirs in sequential_frames.items():
        ours = nearby_frames[video]
        assert ours["images"] >= theirs["images"] - 2, video
        assert ours["centre_error_median_m"] <= theirs["centre_error_median_m"] + 0.02, video


def _eight_frame_chunk(run: PartialWorkspace) -> tuple[Workspace, RawOutput, Any, list[str]]:
    """flight_01 of a copy of the workspace with one chunk of 8 frames, in neither the
    low-fps model nor the scan."""
    workspace, raw = Workspace(run.workspace), RawOutput(run.raw)
    video = next(v for v in videos_to_localize(workspace.videos) if v.folder.stem == "flight_01")
    registered = set(read_list(video.folder.lowfps_list)) | set(thorough_images(workspace))
    chunk = [n for n in read_list(video.folder.chunk_list(0)) if n not in registered][10:18]
    write_list(video.folder.chunk_list(0), chunk)
    for later in range(1, 100):
        video.folder.chunk_list(later).unlink(missing_ok=True)
    return workspace, raw, video, chunk


def _localize_nearby(
    workspace: Workspace, raw: RawOutput, video: Any, caplog: pytest.LogCaptureFixture
) -> Any:
    """The video localized in this process with the nearby pairs, the log captured."""
    options = LocalizationStepOptions.of(PipelineOptions(video_matching=VideoMatching.NEARBY))
    localizer = VideoLocalizer(workspace, raw, options, backend_for(None))
    with caplog.at_level(logging.INFO, logger="rdc.sfm.localization"):
        return localizer.localize(video)


@pytest.mark.slow
def test_frames_left_out_are_matched_again_and_registered(
    tiny_scene: Path,
    tiny_partial_workspace: PartialWorkspace,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    workspace, raw, video, chunk = _eight_frame_chunk(tiny_partial_workspace.copy(tmp_path / "r"))
    # the chunk's frames matched with nothing at first; the video's other frames are in no
    # chunk, so that it is not localized again with the sequential matching
    monkeypatch.setattr(localization, "CHUNK_PAIRING", FramePairing(sequential=0, around=0))
    monkeypatch.setattr(localization, "MAX_MISSING_SHARE", 1.0)
    localized = _localize_nearby(workspace, raw, video, caplog)
    assert "0 pairs for 8 frames" in caplog.text
    assert "8 frames left out: matched again with more images" in caplog.text
    assert "flight_01 chunk 0: 8 of 8 frames registered" in caplog.text
    video_ws = workspace.video_workspace(video.resolution, video.folder.stem)
    errors = model_errors(tiny_scene / "truth", video_ws.chunk_model(0))
    assert errors["centre_error_max_m"] < 1.0
    posed = {image.name for image in localized.final.images.values() if image.has_pose}
    assert set(chunk) <= posed
    assert np.isfinite(errors["centre_error_median_m"])


@pytest.mark.slow
def test_a_video_the_nearby_pairs_leave_unlocalized_is_matched_sequentially(
    tiny_partial_workspace: PartialWorkspace,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    workspace, raw, video, chunk = _eight_frame_chunk(tiny_partial_workspace.copy(tmp_path / "r"))
    # no pair and no second chance: the chunk's frames stay out, and with the frames in no
    # chunk the video misses more than MAX_MISSING_SHARE of its frames
    monkeypatch.setattr(localization, "CHUNK_PAIRING", FramePairing(sequential=0, around=0))
    monkeypatch.setattr(VideoLocalizer, "_second_chance", lambda self, *args: False)
    localized = _localize_nearby(workspace, raw, video, caplog)
    assert "flight_01 chunk 0: 0 of 8 frames registered" in caplog.text
    assert "localized again with the sequential matching" in caplog.text
    assert "flight_01 chunk 0: 8 of 8 frames registered" in caplog.text
    posed = {image.name for image in localized.final.images.values() if image.has_pose}
    assert set(chunk) <= posed
