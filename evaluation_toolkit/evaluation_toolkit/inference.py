"""Running a depth method on the evaluation frames, in navigation-like conditions.

```python
from evaluation_toolkit import InferenceFramework

engine = InferenceFramework(dataset_root, dataset_root / "test_files.txt")
for sample in engine:
    frame, intrinsics, _ = sample.get_frame()
    previous, _, previous_pose = sample.get_previous_frame(displacement=0.3)
    engine.finish_frame(my_method(frame, previous, previous_pose, intrinsics))
mean_time_s, estimates = engine.finalize("estimates.npz")
```

Each sample is a test frame and up to `max_shift` earlier frames of its video with
valid poses. Poses given to the method are `cam_from_cam_k`: 3x4 `[R | t]` mapping
points from earlier frame k's camera to the test frame's camera (COLMAP camera axes:
x right, y down, z forward; metres). Only the method is timed: the clock starts when
the sample is handed out, pauses while frames are loaded, and stops at
`finish_frame`. `finalize` saves the estimates (H x W float32 metres) in an `.npz`
keyed by the test file paths, what `depth_evaluation` reads.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image
from tqdm import tqdm

from evaluation_toolkit.dataset import EvaluationError, Scene, load_scene, read_list, to_homogeneous

FrameTransform = Callable[[NDArray[np.uint8]], Any]


class Timer:
    """A stopwatch that can be paused (seconds, `time.perf_counter`)."""

    def __init__(self) -> None:
        self._started: float | None = None
        self.elapsed_s = 0.0

    @property
    def running(self) -> bool:
        return self._started is not None

    def start(self) -> None:
        if self._started is None:
            self._started = time.perf_counter()

    def stop(self) -> None:
        if self._started is not None:
            self.elapsed_s += time.perf_counter() - self._started
            self._started = None

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        was_running = self.running
        self.stop()
        try:
            yield
        finally:
            if was_running:
                self.start()


def rotation_angles(rotations: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles (radians) of N x 3 x 3 rotation matrices."""
    cos = (np.trace(rotations, axis1=1, axis2=2) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


class InferenceSample:
    """A test frame and the earlier frames of its video a method may use.

    Attributes (index 0 is the test frame, index k the frame k steps earlier):
    `file` (test path relative to the dataset root), `poses` (K x 3 x 4
    `cam_from_cam_k`, metres), `displacements` (K, metres), `rotation_angles`
    (K, radians).
    """

    def __init__(
        self,
        dataset_root: Path,
        file: str,
        scene: Scene,
        max_shift: int,
        timer: Timer,
        frame_transform: FrameTransform | None = None,
    ) -> None:
        self.root = Path(dataset_root)
        self.file = file
        self.scene = scene
        self.timer = timer
        self.frame_transform = frame_transform
        index = scene.index(PurePosixPath(file).stem)
        if not np.isfinite(scene.poses[index]).all():
            raise EvaluationError(f"{file}: the test frame has no pose")
        first = index
        while first > 0 and index - first < max_shift and np.isfinite(scene.poses[first - 1]).all():
            first -= 1
        self.indices = list(range(index, first - 1, -1))
        world_from_k = to_homogeneous(scene.poses[self.indices])
        self.poses = (np.linalg.inv(world_from_k[0]) @ world_from_k)[:, :3]
        self.displacements = np.linalg.norm(self.poses[:, :, 3], axis=1)
        self.rotation_angles = rotation_angles(self.poses[:, :, :3])

    def __len__(self) -> int:
        """The number of frames available, the test frame included."""
        return len(self.indices)

    def get_frame(self, shift: int = 0) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
        """The frame `shift` steps before the test frame: (image, 3x3 K, 3x4 `cam_from_cam_k`).

        The image is H x W x 3 RGB uint8, or what `frame_transform` makes of it.
        """
        if not 0 <= shift < len(self.indices):
            raise IndexError(f"{shift=} but {len(self.indices) - 1} earlier frames are usable")
        with self.timer.paused():
            index = self.indices[shift]
            image = np.asarray(Image.open(self.scene.image_path(index)).convert("RGB"))
            if self.frame_transform is not None:
                image = self.frame_transform(image)
            return image, self.scene.intrinsics(index), self.poses[shift]

    def choose_shift(
        self, shift: int = 1, displacement: float | None = None, max_rotation: float = 1.0
    ) -> int:
        """The earlier frame to use: `shift`, or with `displacement` (metres) the frame whose
        distance to the test frame is closest to it; only frames rotated by less than
        `max_rotation` radians from the test frame are eligible."""
        eligible = np.flatnonzero(self.rotation_angles[1:] < max_rotation) + 1
        if eligible.size == 0:
            raise EvaluationError(
                f"{self.file}: every earlier frame is rotated by {max_rotation} rad or more"
            )
        if displacement is not None:
            return int(eligible[np.argmin(np.abs(self.displacements[eligible] - displacement))])
        return int(eligible[np.argmin(np.abs(eligible - shift))])

    def get_previous_frame(
        self, shift: int = 1, displacement: float | None = None, max_rotation: float = 1.0
    ) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
        """`get_frame` of `choose_shift(shift, displacement, max_rotation)`."""
        with self.timer.paused():
            return self.get_frame(self.choose_shift(shift, displacement, max_rotation))

    def get_previous_frames(
        self,
        shifts: Sequence[int] = (1,),
        displacements: Sequence[float] | None = None,
        max_rotation: float = 1.0,
    ) -> tuple[list[Any], list[NDArray[np.float64]], list[NDArray[np.float64]]]:
        """Several earlier frames at once: lists of images, intrinsics and poses."""
        with self.timer.paused():
            if displacements is not None:
                frames = [
                    self.get_previous_frame(displacement=d, max_rotation=max_rotation)
                    for d in displacements
                ]
            else:
                frames = [
                    self.get_previous_frame(shift=s, max_rotation=max_rotation) for s in shifts
                ]
            images, intrinsics, poses = zip(*frames, strict=True)
            return list(images), list(intrinsics), list(poses)


class InferenceFramework:
    """Iterates over the test frames of `test_files` (a list, or the path of `test_files.txt`)."""

    sample_type: type[InferenceSample] = InferenceSample
    """What `__getitem__` makes (the original's names: `evaluation_toolkit.inference_toolkit`)."""

    def __init__(
        self,
        dataset_root: Path,
        test_files: Sequence[str] | Path,
        max_shift: int = 50,
        frame_transform: FrameTransform | None = None,
    ) -> None:
        self.root = Path(dataset_root)
        self.test_files = (
            read_list(Path(test_files)) if isinstance(test_files, str | Path) else list(test_files)
        )
        self.max_shift = max_shift
        self.frame_transform = frame_transform
        self.inference_times_s: list[float] = []
        self.estimated_depth_maps: dict[str, NDArray[np.float32]] = {}
        self._scenes: dict[Path, Scene] = {}
        self._current: InferenceSample | None = None

    def __len__(self) -> int:
        return len(self.test_files)

    def __getitem__(self, i: int) -> InferenceSample:
        """Sample `i`; its timer starts now."""
        file = self.test_files[i]
        folder = (self.root / file).parent
        if folder not in self._scenes:
            self._scenes[folder] = load_scene(folder)
        timer = Timer()
        self._current = self.sample_type(
            self.root, file, self._scenes[folder], self.max_shift, timer, self.frame_transform
        )
        timer.start()
        return self._current

    def __iter__(self) -> Iterator[InferenceSample]:
        for i in range(len(self)):
            yield self[i]

    def finish_frame(self, estimated_depth: NDArray[Any]) -> float:
        """Record the current sample's estimate (H x W metres); returns its time (seconds)."""
        if self._current is None:
            raise RuntimeError("finish_frame() before any sample was taken")
        self._current.timer.stop()
        elapsed = self._current.timer.elapsed_s
        self.inference_times_s.append(elapsed)
        depth = np.asarray(estimated_depth, dtype=np.float32)
        depth = depth.reshape(depth.shape[-2:]) if depth.ndim > 2 else depth
        self.estimated_depth_maps[self._current.file] = depth
        self._current = None
        return elapsed

    def finalize(
        self, output_path: Path | None = None
    ) -> tuple[float, dict[str, NDArray[np.float32]]]:
        """Save the estimates (`.npz` keyed by test file) if `output_path`; returns the mean
        inference time (seconds) and the estimates."""
        if output_path is not None:
            save_estimates(Path(output_path), self.estimated_depth_maps)
        times = self.inference_times_s
        return (float(np.mean(times)) if times else float("nan")), self.estimated_depth_maps


def save_estimates(path: Path, estimates: dict[str, NDArray[np.float32]]) -> None:
    """Write `estimates` as a compressed `.npz`, through a temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **estimates)  # type: ignore[arg-type]
        os.replace(tmp_name, path)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)


# --------------------------------------------------------------------------- command line

Method = Callable[[InferenceSample], NDArray[Any]]


def constant_method(depth_m: float) -> Method:
    """A method that answers `depth_m` everywhere (a baseline, and for tests)."""

    def estimate(sample: InferenceSample) -> NDArray[np.float32]:
        image, _, _ = sample.get_frame()
        h, w = np.asarray(image).shape[:2]
        return np.full((h, w), depth_m, dtype=np.float32)

    return estimate


def load_method(spec: str) -> Method:
    """`module:function`, a function taking an `InferenceSample` and returning H x W depth."""
    module_name, _, function_name = spec.partition(":")
    if not function_name:
        raise EvaluationError(f"--method {spec}: give it as module:function")
    try:
        function: Method = getattr(importlib.import_module(module_name), function_name)
    except (ImportError, AttributeError) as error:
        raise EvaluationError(f"--method {spec}: {error}") from error
    return function


def run_inference(
    dataset_root: Path,
    test_files: Sequence[str] | Path,
    method: Method,
    output_path: Path,
    max_shift: int = 50,
) -> float:
    """Run `method` on every test frame, save the estimates; returns the mean time (s)."""
    engine = InferenceFramework(dataset_root, test_files, max_shift=max_shift)
    for sample in tqdm(engine, desc="inference", unit="frame"):
        engine.finish_frame(method(sample))
    mean_time, _ = engine.finalize(output_path)
    return mean_time


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="Run a depth method on the evaluation frames and save its estimates as an "
        "npz keyed by test file, for depth_evaluation.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--dataset_root", type=Path, required=True, metavar="DIR")
    p.add_argument(
        "--evaluation_list_path",
        type=Path,
        required=True,
        metavar="FILE",
        help="test_files.txt",
    )
    p.add_argument("--output", type=Path, required=True, metavar="FILE", help="estimates .npz")
    p.add_argument(
        "--method",
        default="constant",
        help="'constant', or module:function taking an InferenceSample, returning H x W depth",
    )
    p.add_argument(
        "--constant_depth", type=float, default=10.0, help="depth of the constant method (m)"
    )
    p.add_argument("--max_shift", type=int, default=50, help="earlier frames a method may use")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        method = (
            constant_method(args.constant_depth)
            if args.method == "constant"
            else load_method(args.method)
        )
        mean_time = run_inference(
            args.dataset_root, args.evaluation_list_path, method, args.output, args.max_shift
        )
    except EvaluationError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"mean inference time: {1e3 * mean_time:.3f} ms per frame; estimates in {args.output}")
    return 0
