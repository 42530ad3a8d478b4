"""Frame extraction: names, numbering, subsets, PyAV and the ffmpeg executable agree."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rdc.errors import RdcError
from rdc.media.extraction import extract_frames
from tests.media.helpers import write_video


def _grey(path: Path) -> float:
    return float(cv2.imread(str(path))[..., 0].mean())  # blue channel = 8 * (frame - 1)


def test_all_frames_in_order(tmp_path: Path) -> None:
    video = write_video(tmp_path / "clip.mp4", 12)
    paths = extract_frames(video, tmp_path / "out")
    assert [p.name for p in paths] == [f"clip_{i:05d}.jpg" for i in range(1, 13)]
    assert _grey(paths[0]) == pytest.approx(0, abs=3)
    assert _grey(paths[10]) == pytest.approx(80, abs=3)
    assert not list((tmp_path / "out").glob(".*"))


def test_a_subset_and_skipping_existing_frames(tmp_path: Path) -> None:
    video = write_video(tmp_path / "clip.mp4", 12)
    paths = extract_frames(video, tmp_path / "out", "clip", [7, 3])
    assert [p.name for p in paths] == ["clip_00003.jpg", "clip_00007.jpg"]
    assert _grey(paths[1]) == pytest.approx(48, abs=3)
    again = extract_frames(video, tmp_path / "out", "clip", [3, 7, 8], skip_existing=True)
    assert [p.name for p in again] == ["clip_00008.jpg"]
    with pytest.raises(RdcError, match=r"ends at frame 12, frame 20 was asked for"):
        extract_frames(video, tmp_path / "out", "clip", [20])


@pytest.mark.skipif(
    shutil.which("ffmpeg") is None,
    reason="missing ffmpeg: no ffmpeg on the PATH (apt-get install ffmpeg)",
)
def test_ffmpeg_numbers_frames_as_pyav(tmp_path: Path) -> None:
    video = write_video(tmp_path / "clip.mp4", 12)
    ffmpeg = Path(str(shutil.which("ffmpeg")))
    ours = extract_frames(video, tmp_path / "pyav", frames=[2, 9])
    theirs = extract_frames(video, tmp_path / "ffmpeg", frames=[2, 9], ffmpeg=ffmpeg)
    assert [p.name for p in ours] == [p.name for p in theirs]
    for a, b in zip(ours, theirs, strict=True):
        diff = np.abs(cv2.imread(str(a)).astype(int) - cv2.imread(str(b)).astype(int))
        assert diff.mean() < 3
    everything = extract_frames(video, tmp_path / "all", ffmpeg=ffmpeg)
    assert len(everything) == 12 and everything[-1].name == "clip_00012.jpg"


def test_a_broken_video_is_named(tmp_path: Path) -> None:
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"\x00" * 100)
    with pytest.raises(RdcError, match=r"broken\.mp4"):
        extract_frames(broken, tmp_path / "out")
