"""Step 6's gate for one video: enough frames localized, centres where its GPS says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap

from rdc.layout import VideoFolder
from rdc.options import PipelineOptions
from rdc.sfm.localization import LocalizedVideo, VideoToLocalize, localization_problems
from rdc.step_options import LocalizationStepOptions


def _video(gps_shift: dict[int, np.ndarray], localized: int = 20) -> LocalizedVideo:
    final = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_rigs=1, num_frames_per_rig=20, num_points3D=100)
    )
    rng = np.random.default_rng(0)
    rows = []
    for k, image in enumerate(sorted(final.images.values(), key=lambda im: im.name)):
        # GPS: the true centre with 0.3 m of noise, 5 m across the model's few metres
        centre = 5 * image.projection_center() + rng.normal(0, 0.3, 3) + gps_shift.get(k, 0)
        rows.append({"image_path": image.name, "x": centre[0], "y": centre[1], "z": centre[2]})
    final.transform(pycolmap.Sim3d(5.0, pycolmap.Rotation3d(), np.zeros(3)))
    video = VideoToLocalize(VideoFolder(Path("v"), "v"), "64x48", Path("v.mp4"), "csv")
    metadata = pd.DataFrame(rows).assign(location_valid=1)
    return LocalizedVideo(video, final, localized, 20, metadata)


def test_a_video_where_its_gps_says_passes() -> None:
    assert localization_problems(_video({})) == []


def test_too_few_frames_localized_fail() -> None:
    found = localization_problems(_video({}, localized=8))
    assert found == [
        "only 8 of 20 frames localized (40 % < 50 %; --min_localized_share moves the bound)"
    ]
    moved = LocalizationStepOptions.of(PipelineOptions(min_localized_share=0.3))
    assert localization_problems(_video({}, localized=8), moved) == []


def test_cameras_far_from_the_video_s_gps_fail() -> None:
    # a third of the frames localized 30 m from where the GPS puts them
    shifted = {k: np.array([30.0, -20.0, 10.0]) for k in range(0, 20, 3)}
    found = localization_problems(_video(shifted))
    assert len(found) == 1 and "within 3 sigma of their GPS" in found[0]
    moved = LocalizationStepOptions.of(PipelineOptions(min_gps_inlier_share=0.6))
    assert localization_problems(_video(shifted), moved) == []  # 13 of 20 within
