"""SfmLearner-style training folders from a converted dataset (`split_dataset.py`).

For each scene (a converted video folder), the runs of consecutive frames with valid
odometry (localized; interpolated frames only with `allow_interpolated_frames`) are
sampled so that the camera moves more than `min_displacement` metres between kept
frames; the kept frames are cut into sequences wherever the rotation between two
consecutive kept frames exceeds `max_rotation` radians or the intrinsics change, and
sequences shorter than `min_num_frames` are dropped.

With `adapt_min_disp_to_depth`, `min_displacement` is the displacement wanted at the
reference depth, the median of the frames' nearest depths (the least finite value of each
frame's `.npy`) over the scenes split; between the last kept frame and a candidate, it is
scaled by the nearer of their nearest depths over that reference, so that the kept frames
move by about the same share of the scene's distance (the same parallax) whatever the
height of the flight. A frame without a depth map takes the nearest depth of the last
frame with one before it (of the first one after it at a scene's start); a scene with
no depth map at all keeps `min_displacement` as it is. The original
declares this flag but never reads it (its unused sketch multiplies instead of divides).

Each sequence becomes `<output_dir>/<scene path joined by _>_<run:02d>_<seq:02d>/` with
its frames (`.jpg`, and `.npy` where the dataset has one), `cam.txt` (3x3 K of its first
frame), `poses.txt` (KITTI lines, `first_cam_from_cam_i` relative to the sequence's
first frame, metres) and `metadata.csv` (the dataset's rows of its frames).
`train.txt` and `val.txt` list the sequence folders: the scenes are shuffled (`seed`)
and taken for training until `train_split` of all kept frames is reached.
"""

from __future__ import annotations

import itertools
import logging
import random
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from rdc.dataset.convert import POSE_COLUMNS
from rdc.dataset.evaluation_list import dataset_folders, read_dataset_metadata, valid_runs
from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class SplitOptions:
    min_displacement: float = 0.0
    """Least camera displacement between kept frames (metres)."""
    max_rotation: float = 1.0
    """Most rotation between consecutive kept frames (radians)."""
    min_num_frames: int = 5
    """Shortest sequence kept."""
    train_split: float = 0.9
    """Share of the kept frames whose scenes go to train.txt (the rest to val.txt)."""
    allow_interpolated_frames: bool = False
    seed: int = 0
    adapt_min_disp_to_depth: bool = False
    """Scale `min_displacement` by the frames' nearest depth (see the module docstring)."""


def rotation_angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """The angle (radians) of the rotation between rotation matrices `a` and `b`."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def sample_sequences(
    poses: NDArray[np.float64],
    intrinsics: NDArray[np.float64],
    options: SplitOptions,
    depth_scale: NDArray[np.float64] | None = None,
) -> list[list[int]]:
    """Indices (into one valid run) of the kept sequences; see the module docstring.

    `poses` is N x 3 x 4 (metres), `intrinsics` N x 4 `(fx, fy, cx, cy)`; `depth_scale`
    (N, finite, > 0), each frame's nearest depth over the reference depth, scales
    `min_displacement` between two frames by the smaller of theirs.
    """
    centres = poses[:, :, 3]
    kept = [0]
    for k in range(1, len(poses)):
        wanted = options.min_displacement
        if depth_scale is not None:
            wanted *= min(depth_scale[kept[-1]], depth_scale[k])
        if np.linalg.norm(centres[k] - centres[kept[-1]]) > wanted:
            kept.append(k)
    sequences: list[list[int]] = [[kept[0]]]
    for previous, k in itertools.pairwise(kept):
        turned = rotation_angle(poses[previous, :, :3], poses[k, :, :3]) > options.max_rotation
        if turned or not np.allclose(intrinsics[previous], intrinsics[k]):
            sequences.append([k])
        else:
            sequences[-1].append(k)
    return [s for s in sequences if len(s) >= options.min_num_frames]


def nearest_depths(scene: Path, names: list[str]) -> NDArray[np.float64]:
    """Each frame's nearest depth (least finite value of `<scene>/<name>.npy`), nan where
    the frame has no depth map or no finite depth."""
    depths = np.full(len(names), np.nan)
    for i, name in enumerate(names):
        path = scene / f"{name}.npy"
        if not path.is_file():
            continue
        depth = np.load(path)
        finite = depth[np.isfinite(depth) & (depth > 0)]
        if finite.size:
            depths[i] = float(finite.min())
    return depths


def _filled(depths: NDArray[np.float64]) -> NDArray[np.float64]:
    """`depths` with each nan replaced by the last value before it (the first after it at
    the start); all nan stays all nan."""
    filled = depths.copy()
    known = np.flatnonzero(np.isfinite(filled))
    if known.size == 0:
        return filled
    filled[: known[0]] = filled[known[0]]
    for i in range(known[0] + 1, len(filled)):
        if not np.isfinite(filled[i]):
            filled[i] = filled[i - 1]
    return filled


def _rebased(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """`first_from_k` for the first pose of `poses` (N x 3 x 4 `ref_from_k`)."""
    r0, t0 = poses[0, :, :3], poses[0, :, 3]
    rotations = np.einsum("ji,njk->nik", r0, poses[:, :, :3])
    translations = np.einsum("ji,nj->ni", r0, poses[:, :, 3] - t0)
    return np.concatenate([rotations, translations[:, :, None]], axis=2)


def _scene_folders(dataset_dir: Path, scenes_list: Path | None) -> list[Path]:
    if scenes_list is None:
        folders = dataset_folders(dataset_dir)
    else:
        if not scenes_list.is_file():
            raise RdcError(
                "the scenes list does not exist",
                path=scenes_list,
                fix="give train_folders.txt written by construct_evaluation_metadata.py, or "
                "leave --scenes_list out to use every folder",
            )
        lines = [line.strip() for line in scenes_list.read_text().splitlines() if line.strip()]
        folders = [Path(line) if Path(line).is_absolute() else dataset_dir / line for line in lines]
        for folder in folders:
            if not (folder / "metadata.csv").is_file():
                raise RdcError(
                    f"scene {folder} listed in the scenes list is not a converted video folder",
                    path=scenes_list,
                    fix="list folders relative to --dataset_dir that hold metadata.csv",
                )
    if not folders:
        raise RdcError(
            "no converted video folder to split",
            path=dataset_dir,
            fix="give --dataset_dir the dataset root written by convert_dataset.py",
        )
    return folders


def split_dataset(
    dataset_dir: Path,
    output_dir: Path,
    scenes_list: Path | None = None,
    options: SplitOptions | None = None,
) -> list[Path]:
    """Write the training folders of `dataset_dir` into `output_dir` (replaced as a whole).

    Returns the sequence folders written.
    """
    options = options or SplitOptions()
    dataset_dir = Path(dataset_dir)
    scenes = _scene_folders(dataset_dir, scenes_list)
    written: list[str] = []
    per_scene: dict[Path, list[tuple[str, int]]] = {}
    tables = {scene: read_dataset_metadata(scene) for scene in scenes}
    depth_scales: dict[Path, NDArray[np.float64]] = {}
    if options.adapt_min_disp_to_depth:
        depths = {s: nearest_depths(s, t["name"].tolist()) for s, t in tables.items()}
        every = np.concatenate(list(depths.values()))
        if not np.isfinite(every).any():
            raise RdcError(
                "--adapt_min_disp_to_depth: no frame of the scenes has a depth map (.npy)",
                path=dataset_dir,
                fix="give the dataset written by convert_dataset.py with its depth maps, or "
                "leave --adapt_min_disp_to_depth out",
            )
        reference = float(np.nanmedian(every))
        logger.info("--min_displacement %g m at the reference depth %.2f m",
                    options.min_displacement, reference)  # fmt: skip
        depth_scales = {s: _filled(d) / reference for s, d in depths.items()}
    with atomic_path(output_dir) as tmp:
        tmp.mkdir(parents=True)
        for scene in scenes:
            table = tables[scene]
            valid = table["registered"].to_numpy()
            if not options.allow_interpolated_frames:
                valid = valid & ~table["interpolated"].to_numpy()
            poses = table[POSE_COLUMNS].to_numpy(dtype=np.float64).reshape(-1, 3, 4)
            intrinsics = table[["fx", "fy", "cx", "cy"]].to_numpy(dtype=np.float64)
            try:
                prefix = "_".join(scene.relative_to(dataset_dir).parts)
            except ValueError:
                prefix = scene.name
            per_scene[scene] = []
            for i, (start, end) in enumerate(valid_runs(valid)):
                run = slice(start, end)
                scale = None
                if options.adapt_min_disp_to_depth:
                    scale = _filled(depth_scales[scene][run])
                    if not np.isfinite(scale).all():  # a scene without any depth map
                        scale = np.ones(end - start)
                for j, sequence in enumerate(
                    sample_sequences(poses[run], intrinsics[run], options, scale)
                ):
                    rows = [start + k for k in sequence]
                    name = f"{prefix}_{i:02d}_{j:02d}"
                    _write_sequence(tmp / name, scene, table.iloc[rows], poses[rows])
                    per_scene[scene].append((name, len(rows)))
                    written.append(name)
        total = sum(n for seqs in per_scene.values() for _, n in seqs)
        if total == 0:
            raise RdcError(
                f"no sequence of at least {options.min_num_frames} frames in {len(scenes)} scenes",
                path=dataset_dir,
                fix="lower --min_displacement or --min_num_frames, or raise --max_rotation",
            )
        order = list(scenes)
        random.Random(options.seed).shuffle(order)
        train: list[str] = []
        val: list[str] = []
        so_far = 0
        for scene in order:
            names = [name for name, _ in per_scene[scene]]
            (train if so_far < options.train_split * total else val).extend(names)
            so_far += sum(n for _, n in per_scene[scene])
        (tmp / "train.txt").write_text("".join(f"{n}\n" for n in sorted(train)))
        (tmp / "val.txt").write_text("".join(f"{n}\n" for n in sorted(val)))
        logger.info(
            "training set of %d frames in %d sequences (%d train, %d val)",
            total,
            len(written),
            len(train),
            len(val),
        )
    return [Path(output_dir) / name for name in written]


def _write_sequence(
    folder: Path, scene: Path, rows: pd.DataFrame, poses: NDArray[np.float64]
) -> None:
    """One training folder: frames, poses.txt, cam.txt, metadata.csv."""
    folder.mkdir()
    for name in rows["name"]:
        shutil.copy2(scene / f"{name}.jpg", folder / f"{name}.jpg")
        if (scene / f"{name}.npy").is_file():
            shutil.copy2(scene / f"{name}.npy", folder / f"{name}.npy")
    np.savetxt(folder / "poses.txt", _rebased(poses).reshape(len(poses), 12), fmt="%.10g")
    fx, fy, cx, cy = rows[["fx", "fy", "cx", "cy"]].to_numpy(dtype=np.float64)[0]
    np.savetxt(folder / "cam.txt", np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), fmt="%.10g")
    rows.drop(columns=["name"]).to_csv(folder / "metadata.csv", index=False)
