from __future__ import annotations

from pathlib import Path

import pytest

from tests.sfm.video_fixtures import VideoModel, make_video_model


@pytest.fixture
def video_model(tmp_path: Path) -> VideoModel:
    return make_video_model(tmp_path / "model", missing=(0, 1, 40, 41, 42, 119))
