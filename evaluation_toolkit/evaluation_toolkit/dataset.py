"""Reading a dataset built by rdc: evaluation lists, scenes (video folders), frames.

A scene folder holds, per frame, `<name>.jpg` and (when it has ground truth)
`<name>.npy` (float32 H x W z-depth in metres, `inf` where unknown); `metadata.csv`
(one row per frame, `image_path` first); `poses.txt` (one KITTI line per row of
`metadata.csv`: the 3x4 `first_cam_from_cam_i`, metres, `nan` when not localized);
`intrinsics.txt` (3x3) or `<name>_intrinsics.txt` per frame.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
from numpy.typing import NDArray


class EvaluationError(Exception):
    """Bad input to the toolkit; the command-line tools print it and exit with status 2."""


def read_list(path: Path) -> list[str]:
    """Non-empty lines of a text list (e.g. `test_files.txt`)."""
    path = Path(path)
    if not path.is_file():
        raise EvaluationError(f"{path}: no such file")
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def read_fpv(path: Path, expected: int) -> NDArray[np.float64]:
    """`fpv.txt`: N x 2 flight path vectors (pixels), one line per test file."""
    path = Path(path)
    if not path.is_file():
        raise EvaluationError(f"{path}: no such file")
    values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    if values.size == 0:
        values = values.reshape(0, 2)
    if values.shape != (expected, 2):
        raise EvaluationError(
            f"{path}: {values.shape[0]} lines of {values.shape[1]} values, but the evaluation "
            f"list has {expected} frames (2 values, x y, each)"
        )
    return values


def gt_path(dataset_root: Path, test_file: str) -> Path:
    """The ground-truth `.npy` of the test frame `test_file` (a `.jpg` path)."""
    return Path(dataset_root) / PurePosixPath(test_file).with_suffix(".npy")


@dataclass
class Scene:
    """One video folder of the dataset."""

    folder: Path
    names: list[str]
    """Frame file stems, in the order of `metadata.csv` and `poses.txt`."""
    poses: NDArray[np.float64]
    """N x 3 x 4 `first_cam_from_cam_i` (metres), nan when not localized."""
    _intrinsics: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def index(self, name: str) -> int:
        """The row of the frame whose file stem is `name`."""
        try:
            return self.names.index(name)
        except ValueError:
            matches = [i for i, n in enumerate(self.names) if name.endswith(f"_{n}")]
            if len(matches) == 1:
                return matches[0]
            raise EvaluationError(f"{self.folder}: no frame {name} in metadata.csv") from None

    def intrinsics(self, index: int) -> NDArray[np.float64]:
        """The 3x3 K (pixels) of frame `index`."""
        name = self.names[index]
        shared = self.folder / "intrinsics.txt"
        path = shared if shared.is_file() else self.folder / f"{name}_intrinsics.txt"
        key = str(path)
        if key not in self._intrinsics:
            if not path.is_file():
                raise EvaluationError(f"{path}: no such file (nor {shared})")
            self._intrinsics[key] = np.loadtxt(path, dtype=np.float64).reshape(3, 3)
        return self._intrinsics[key]

    def image_path(self, index: int) -> Path:
        return self.folder / f"{self.names[index]}.jpg"


def load_scene(folder: Path) -> Scene:
    """Read a scene's `metadata.csv` and `poses.txt`."""
    folder = Path(folder)
    metadata = folder / "metadata.csv"
    poses_path = folder / "poses.txt"
    for path in (metadata, poses_path):
        if not path.is_file():
            raise EvaluationError(f"{path}: no such file; is {folder} an rdc dataset folder?")
    with metadata.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and "image_path" not in rows[0]:
        raise EvaluationError(f"{metadata}: no image_path column")
    names = [PurePosixPath(row["image_path"]).stem for row in rows]
    poses = np.loadtxt(poses_path, dtype=np.float64, ndmin=2).reshape(-1, 3, 4)
    if len(poses) != len(names):
        raise EvaluationError(
            f"{poses_path}: {len(poses)} poses for the {len(names)} frames of {metadata}"
        )
    return Scene(folder=folder, names=names, poses=poses)


def to_homogeneous(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """N x 3 x 4 -> N x 4 x 4."""
    bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(poses), 1, 4))
    return np.concatenate([poses, bottom], axis=1)
