"""The original's names for the inference helper, for inference scripts written for it.

The original (ClementPinard/depth-dataset-builder) named its module `inference_toolkit`
(here both `inference_toolkit` and `evaluation_toolkit.inference_toolkit`), its class
`inferenceFramework` and the rotation bound of `get_previous_frame` `max_rot`:

```python
from inference_toolkit import inferenceFramework

engine = inferenceFramework(dataset_root, evaluation_list, my_transform)
for sample in tqdm(engine):
    latest_frame, latest_intrinsics, _ = sample.get_frame()
    previous_frame, previous_intrinsics, previous_pose = sample.get_previous_frame(
        displacement=0.3, max_rot=1
    )
    engine.finish_frame(my_model(latest_frame, previous_frame, previous_pose))
mean_inference_time, output_depth_maps = engine.finalize(output_path="output.npz")
```

They are thin aliases of today's `InferenceFramework` and `InferenceSample`
(`evaluation_toolkit.inference`), which behave the same otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evaluation_toolkit.inference import (
    FrameTransform,
    InferenceFramework,
    InferenceSample,
    Timer,
)

__all__ = ["Timer", "inferenceFramework", "inferenceSample"]


class inferenceSample(InferenceSample):
    """`InferenceSample`, whose rotation bound is called `max_rot` (radians), as in the
    original (`max_rotation` is accepted too)."""

    # the original's parameter names: not today's, hence the override's type ignore
    def get_previous_frame(  # type: ignore[override]
        self,
        shift: int = 1,
        displacement: float | None = None,
        max_rot: float = 1.0,
        *,
        max_rotation: float | None = None,
    ) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
        bound = max_rot if max_rotation is None else max_rotation
        return super().get_previous_frame(shift, displacement, bound)

    def get_previous_frames(  # type: ignore[override]
        self,
        shifts: Sequence[int] = (1,),
        displacements: Sequence[float] | None = None,
        max_rot: float = 1.0,
        *,
        max_rotation: float | None = None,
    ) -> tuple[list[Any], list[NDArray[np.float64]], list[NDArray[np.float64]]]:
        bound = max_rot if max_rotation is None else max_rotation
        return super().get_previous_frames(shifts, displacements, bound)


class inferenceFramework(InferenceFramework):
    """`InferenceFramework`, whose samples are `inferenceSample`s. Its third argument is
    `max_shift` as in the original's code or, given a function, `frame_transform` as in the
    original's README example (`inferenceFramework(root, files, lambda x: ...)`)."""

    sample_type = inferenceSample

    def __init__(
        self,
        root: Path | str,
        test_files: Sequence[str] | Path,
        max_shift: int | FrameTransform = 50,
        frame_transform: FrameTransform | None = None,
    ) -> None:
        if callable(max_shift):
            if frame_transform is not None:
                raise TypeError("inferenceFramework: two frame transforms given")
            super().__init__(Path(root), test_files, 50, max_shift)
        else:
            super().__init__(Path(root), test_files, max_shift, frame_transform)

    def __getitem__(self, i: int) -> inferenceSample:
        sample = super().__getitem__(i)
        assert isinstance(sample, inferenceSample)
        return sample
