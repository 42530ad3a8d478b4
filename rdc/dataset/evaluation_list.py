"""The evaluation frames of a converted dataset (`construct_evaluation_metadata.py`).

Reads every video folder of the dataset (a folder with `metadata.csv` and `poses.txt`,
see `rdc.dataset.convert`) and writes, in the dataset root:

- `train_folders.txt`: the folders kept for training, relative to the dataset root,
  one a line: a share `split` of the folders, drawn at random (`seed`);
- `test_files.txt`: at most `max_num_samples` frames of the other folders, as paths
  of their `.jpg` relative to the dataset root. A frame qualifies when it has a depth
  map (`.npy`), is not interpolated, and is preceded by at least `min_shift` frames
  of valid odometry without a break (localized; interpolated frames count as valid
  only with `allow_interpolated_frames`);
- `fpv.txt`: for each test frame, its flight path vector `x y` in pixels (COLMAP
  convention: the centre of the top-left pixel is (0.5, 0.5)): the image point the
  camera is moving towards. The displacement direction is the original's, the mean of
  `(c_k - c_{k-j}) / j` for j = 1, 2 (camera centres c in metres, earlier frames of
  the same valid run; the next frames for the first frame of a run); unlike the
  original, it is rotated into frame k's own camera axes before the pinhole projection
  `(fx dx / dz + cx, fy dy / dz + cy)`. A camera moving backwards (dz < 0) gives
  the point it moves away from; no motion gives `nan`.
"""

from __future__ import annotations

import logging
import random
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from rdc.dataset.convert import POSE_COLUMNS, frame_names
from rdc.errors import RdcError
from rdc.fsutil import write_text_atomic

logger = logging.getLogger(__name__)

TEST_FILES = "test_files.txt"
TRAIN_FOLDERS = "train_folders.txt"
FPV = "fpv.txt"
_REQUIRED = ("image_path", "registered", "interpolated", "fx", "fy", "cx", "cy", *POSE_COLUMNS)


@dataclass(frozen=True, kw_only=True)
class EvaluationListOptions:
    max_num_samples: int = 500
    """Most test frames; more candidates are sampled at random (`seed`)."""
    split: float = 0.9
    """Share of the folders kept as training folders (the rest gives the test frames)."""
    seed: int = 0
    min_shift: int = 0
    """Frames of valid odometry needed before a test frame."""
    allow_interpolated_frames: bool = False
    """Interpolated frames count as valid odometry (never as depth)."""


@dataclass(frozen=True)
class EvaluationList:
    test_files: list[str]
    """Test frames' `.jpg` paths relative to the dataset root."""
    fpv_px: NDArray[np.float64]
    """N x 2 flight path vectors (x, y), pixels."""
    train_folders: list[str] = field(default_factory=list)
    """Training folders, relative to the dataset root."""


def dataset_folders(dataset_dir: Path) -> list[Path]:
    """The converted video folders under `dataset_dir` (with `metadata.csv` and `poses.txt`)."""
    found = Path(dataset_dir).rglob("metadata.csv")
    return sorted(p.parent for p in found if (p.parent / "poses.txt").is_file())


def read_dataset_metadata(folder: Path) -> pd.DataFrame:
    """A converted folder's `metadata.csv`, with `name` (frame file stem) added."""
    path = folder / "metadata.csv"
    table = pd.read_csv(path)
    missing = [c for c in _REQUIRED if c not in table.columns]
    if missing:
        raise RdcError(
            f"not a converted dataset's metadata: no column {', '.join(missing)}",
            path=path,
            fix="convert the video again with convert_dataset.py",
        )
    for column in ("registered", "interpolated"):
        table[column] = table[column].astype(str).str.lower().isin(("true", "1"))
    table["name"] = frame_names(table["image_path"].astype(str).tolist())
    return table


def valid_runs(valid: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """`[start, end)` of each run of consecutive True values."""
    padded = np.concatenate([[False], np.asarray(valid, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(s), int(e)) for s, e in zip(edges[::2], edges[1::2], strict=True)]


def flight_path_vectors(
    poses: NDArray[np.float64], intrinsics: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Flight path vectors (N x 2, pixels) of one run of consecutive localized frames.

    `poses` is N x 3 x 4 `first_cam_from_cam_k` (metres), `intrinsics` N x 4
    `(fx, fy, cx, cy)`; see the module docstring for the definition.
    """
    n = len(poses)
    centres = poses[:, :, 3]
    direction = np.zeros((n, 3))
    count = np.zeros(n)
    for j in (1, 2):
        if n > j:
            backward = (centres[j:] - centres[:-j]) / j
            direction[j:] += backward
            count[j:] += 1
    if n > 1:  # the run's first frame looks at the next frames
        direction[0] = sum((centres[j] - centres[0]) / j for j in (1, 2) if j < n)
        count[0] = min(2, n - 1)
    direction /= np.maximum(count, 1)[:, None]
    in_camera = np.einsum("nji,nj->ni", poses[:, :, :3], direction)  # R_k^T d
    fx, fy, cx, cy = intrinsics.T
    with np.errstate(divide="ignore", invalid="ignore"):
        x = fx * in_camera[:, 0] / in_camera[:, 2] + cx
        y = fy * in_camera[:, 1] / in_camera[:, 2] + cy
    still = np.linalg.norm(direction, axis=1) == 0
    x[still] = y[still] = np.nan
    return np.stack([x, y], axis=1)


def _candidates(
    dataset_dir: Path, folder: Path, options: EvaluationListOptions
) -> tuple[list[str], NDArray[np.float64]]:
    table = read_dataset_metadata(folder)
    valid = table["registered"].to_numpy()
    if not options.allow_interpolated_frames:
        valid = valid & ~table["interpolated"].to_numpy()
    poses = table[POSE_COLUMNS].to_numpy(dtype=np.float64).reshape(-1, 3, 4)
    intrinsics = table[["fx", "fy", "cx", "cy"]].to_numpy(dtype=np.float64)
    relative = folder.relative_to(dataset_dir).as_posix()
    files: list[str] = []
    fpvs: list[NDArray[np.float64]] = []
    for start, end in valid_runs(valid):
        if end - start <= options.min_shift:
            continue
        fpv = flight_path_vectors(poses[start:end], intrinsics[start:end])
        for k in range(options.min_shift, end - start):
            row = table.iloc[start + k]
            if row["interpolated"] or not (folder / f"{row['name']}.npy").is_file():
                continue
            files.append(f"{relative}/{row['name']}.jpg")
            fpvs.append(fpv[k])
    return files, np.array(fpvs).reshape(-1, 2)


def construct_evaluation_list(
    dataset_dir: Path, options: EvaluationListOptions | None = None
) -> EvaluationList:
    """Choose the training folders and test frames of the dataset at `dataset_dir`."""
    options = options or EvaluationListOptions()
    dataset_dir = Path(dataset_dir)
    if not 0.0 <= options.split <= 1.0:
        raise RdcError(f"--split {options.split}", fix="give a share between 0 and 1")
    folders = dataset_folders(dataset_dir)
    if not folders:
        raise RdcError(
            "no converted video folder (with metadata.csv and poses.txt) here",
            path=dataset_dir,
            fix="give --dataset_dir the dataset root written by convert_dataset.py "
            "(Converted_output/dataset)",
        )
    random.Random(options.seed).shuffle(folders)
    n_train = int(len(folders) * options.split)
    train, test = folders[:n_train], folders[n_train:]
    files: list[str] = []
    fpvs: list[NDArray[np.float64]] = []
    for folder in test:
        folder_files, folder_fpv = _candidates(dataset_dir, folder, options)
        logger.info("%s: %d candidate test frames", folder, len(folder_files))
        files += folder_files
        fpvs.append(folder_fpv)
    if not files:
        raise RdcError(
            f"no frame of the {len(test)} test folders qualifies for evaluation "
            f"({len(train)} folders kept for training)",
            path=dataset_dir,
            fix="lower --min_shift or --split, or pass --allow_interpolated_frames",
        )
    fpv = np.concatenate(fpvs)
    if len(files) > options.max_num_samples:
        rng = np.random.default_rng(options.seed)
        chosen = np.sort(rng.choice(len(files), options.max_num_samples, replace=False))
        files = [files[i] for i in chosen]
        fpv = fpv[chosen]
    logger.info("%d test frames, %d training folders", len(files), len(train))
    return EvaluationList(
        test_files=files,
        fpv_px=fpv,
        train_folders=sorted(f.relative_to(dataset_dir).as_posix() for f in train),
    )


def write_evaluation_list(dataset_dir: Path, evaluation: EvaluationList) -> list[Path]:
    """Write `test_files.txt`, `fpv.txt` and `train_folders.txt` in `dataset_dir`."""
    dataset_dir = Path(dataset_dir)
    outputs = [dataset_dir / TEST_FILES, dataset_dir / FPV, dataset_dir / TRAIN_FOLDERS]
    write_text_atomic(outputs[0], "".join(f"{f}\n" for f in evaluation.test_files))
    write_text_atomic(
        outputs[1], "".join(f"{x:.6f} {y:.6f}\n" for x, y in evaluation.fpv_px.tolist())
    )
    write_text_atomic(outputs[2], "".join(f"{f}\n" for f in evaluation.train_folders))
    return outputs


def construct_evaluation_metadata(
    dataset_dir: Path, options: EvaluationListOptions | None = None
) -> list[Path]:
    """`construct_evaluation_list` then `write_evaluation_list`; returns the files written."""
    return write_evaluation_list(dataset_dir, construct_evaluation_list(dataset_dir, options))
