"""Score a converted dataset against a synthetic scene's truth.

`python -m rdc.cli.synthetic_evaluate --truth DIR/truth --dataset CONVERTED_DATASET`
prints one JSON object: `{"videos": {"<WxH>/<stem>": metrics}, "overall": metrics}`.

Depth metrics, over the pixels where the dataset has a finite depth ("GT") and
compared with the truth downscaled the same way (block minimum of finite values):

- `frames_in_truth`, `frames_with_depth` (frames whose depth file exists and
  holds at least one finite value), `frames_localized` (finite pose);
- `density`: the share of truth-finite pixels, over every truth frame, that
  have a finite GT (a missing frame counts as empty);
- `abs_rel_median`, `abs_rel_mean`: |gt - true| / true over GT pixels where the
  truth is finite (the median from a histogram, 0.5 % relative resolution);
- `outlier_rate`: the share of GT pixels more than 5 % off the true depth,
  GT pixels on the truth's sky included (those are `gt_on_sky_rate`);
- `a1`: the share of GT pixels with max(gt / true, true / gt) < 1.25.

Pose metrics from `poses.txt` (`first_cam_from_cam_i`): the camera centres are
aligned to the true ones by a similarity (Umeyama): `ate_rmse_m` (metres of the
truth), `scale` (applied to the dataset's positions to match the truth, 1 for a
metric trajectory) and `scale_error` = |scale - 1| (the share by which the trajectory is
too long or too short); the orientations by the rotation that best maps the first
camera's frame to the world: `rotation_error_median_deg`. "overall" pools the
pixels and frames of every video (`scale`: the median of the videos', `scale_error`: the
median of the videos' scale errors, `scale_error_max` the largest). A truth
video with depth that has no folder in the dataset is listed in
`missing_videos`, reported under its stem, and counts as empty in "overall".
"""

from __future__ import annotations

import csv
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rdc.errors import RdcError
from rdc.frames import camera_centre, rotation_angle_deg
from rdc.synthetic.alignment import align_rotations, umeyama
from rdc.synthetic.dataset_from_truth import block_min
from rdc.synthetic.truth import SceneTruth, VideoTruth, load_truth

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

OUTLIER_THRESHOLD = 0.05
A1_THRESHOLD = 1.25
_HIST_LOW = 1e-9
_HIST_RATIO = 1.005
_HIST_BINS = math.ceil(math.log(1e4 / _HIST_LOW) / math.log(_HIST_RATIO)) + 2


@dataclass
class DepthStats:
    """Pixel counts and an |relative error| histogram, summable over frames and videos."""

    truth_pixels: int = 0
    gt_pixels: int = 0
    compared: int = 0
    on_sky: int = 0
    over_threshold: int = 0
    within_a1: int = 0
    abs_rel_sum: float = 0.0
    histogram: NDArray[np.int64] = field(default_factory=lambda: np.zeros(_HIST_BINS, np.int64))

    def add(self, gt_m: NDArray[np.floating] | None, true_m: NDArray[np.floating]) -> None:
        """Add one frame: dataset depth `gt_m` (None: missing) and the downscaled truth."""
        true_ok = np.isfinite(true_m) & (true_m > 0)
        self.truth_pixels += int(true_ok.sum())
        if gt_m is None:
            return
        gt_ok = np.isfinite(gt_m) & (gt_m > 0)
        self.gt_pixels += int(gt_ok.sum())
        self.on_sky += int((gt_ok & ~true_ok).sum())
        both = gt_ok & true_ok
        gt = gt_m[both].astype(np.float64)
        true = true_m[both].astype(np.float64)
        rel = np.abs(gt - true) / true
        self.compared += len(rel)
        self.abs_rel_sum += float(rel.sum())
        self.over_threshold += int((rel > OUTLIER_THRESHOLD).sum())
        self.within_a1 += int((np.maximum(gt / true, true / gt) < A1_THRESHOLD).sum())
        self.histogram += np.bincount(_bin_index(rel), minlength=_HIST_BINS)

    def merge(self, other: DepthStats) -> None:
        """Add another's counts to these."""
        for name in (
            "truth_pixels",
            "gt_pixels",
            "compared",
            "on_sky",
            "over_threshold",
            "within_a1",
            "abs_rel_sum",
        ):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.histogram = self.histogram + other.histogram

    def median(self) -> float | None:
        """Median |relative error| from the histogram (None without compared pixels)."""
        if self.compared == 0:
            return None
        cumulative = np.cumsum(self.histogram)
        half = self.compared / 2.0
        k = int(np.searchsorted(cumulative, half))
        if k == 0:
            return 0.0
        before = float(cumulative[k - 1])
        frac = (half - before) / max(float(self.histogram[k]), 1.0)
        return float(_HIST_LOW * _HIST_RATIO ** (k - 1 + frac))

    def metrics(self) -> dict[str, Any]:
        """The depth part of the JSON metrics."""
        judged = self.compared + self.on_sky
        return {
            "density": _ratio(self.compared, self.truth_pixels),
            "gt_pixels": self.gt_pixels,
            "abs_rel_median": self.median(),
            "abs_rel_mean": _ratio(self.abs_rel_sum, self.compared),
            "outlier_rate": _ratio(self.over_threshold + self.on_sky, judged),
            "a1": _ratio(self.within_a1, judged),
            "gt_on_sky_rate": _ratio(self.on_sky, judged),
        }


def _bin_index(rel: F64) -> NDArray[np.int64]:
    """Bin 0 holds exact zeros; bin k >= 1 holds [low r^(k-1), low r^k)."""
    idx = np.zeros(len(rel), dtype=np.int64)
    positive = rel >= _HIST_LOW
    idx[positive] = np.floor(np.log(rel[positive] / _HIST_LOW) / math.log(_HIST_RATIO)) + 1
    small = (rel > 0) & ~positive
    idx[small] = 1
    return np.minimum(idx, _HIST_BINS - 1)


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b > 0 else None


@dataclass
class PoseErrors:
    """Per-frame errors of one video after alignment."""

    centre_sq_m2: F64
    rotation_deg: F64
    scale: float | None


def pose_errors(true_r: F64, true_t: F64, first_cam_from_cam: F64) -> PoseErrors | None:
    """Errors of `first_cam_from_cam` (N, 3, 4) against the truth (`cam_from_world` R, t).

    Rows with non-finite values are skipped; None with fewer than 3 valid frames.
    """
    valid = np.all(np.isfinite(first_cam_from_cam.reshape(len(first_cam_from_cam), -1)), axis=1)
    if valid.sum() < 3:
        return None
    est = first_cam_from_cam[valid]
    world_from_cam = np.swapaxes(true_r[valid], 1, 2)
    true_centres = camera_centre(true_r[valid], true_t[valid])
    sim = umeyama(est[:, :, 3], true_centres)
    aligned = sim.apply(est[:, :, 3])
    align = align_rotations(world_from_cam, est[:, :, :3])
    rotation = rotation_angle_deg(world_from_cam, align @ est[:, :, :3])
    return PoseErrors(((aligned - true_centres) ** 2).sum(axis=1), rotation, sim.scale)


def _scale_error(scale: float | None) -> float | None:
    return None if scale is None else abs(float(scale) - 1.0)


def _pose_metrics(errors: PoseErrors | None, scale: float | None = None) -> dict[str, Any]:
    """`ate_rmse_m`, `rotation_error_median_deg`, `scale` (`scale` when given, else the
    alignment's) and `scale_error` (|scale - 1|)."""
    if errors is None:
        return {
            "ate_rmse_m": None,
            "rotation_error_median_deg": None,
            "scale": scale,
            "scale_error": _scale_error(scale),
        }
    scale = errors.scale if scale is None else scale
    return {
        "ate_rmse_m": float(np.sqrt(errors.centre_sq_m2.mean())),
        "rotation_error_median_deg": float(np.median(errors.rotation_deg)),
        "scale": scale,
        "scale_error": _scale_error(scale),
    }


_FRAME_NPY = re.compile(r"^(?P<stem>.+)_(?P<frame>\d{5})\.npy$")


def _read_kitti(path: Path) -> F64:
    values = []
    for line in path.read_text().splitlines():
        if line.strip():
            row = [float(v) for v in line.split()]
            if len(row) != 12:
                raise RdcError(f"a KITTI pose line has 12 numbers, not {len(row)}", path=path)
            values.append(row)
    return np.array(values, dtype=np.float64).reshape(-1, 3, 4)


def _pose_frames(folder: Path, n_poses: int, depth_frames: list[int]) -> list[int]:
    """The video frame of each line of poses.txt: from metadata.csv, else the depth files."""
    metadata = folder / "metadata.csv"
    if metadata.is_file():
        with open(metadata, newline="") as f:
            frames = [int(float(row["frame"])) for row in csv.DictReader(f) if row.get("frame")]
        if len(frames) == n_poses:
            return frames
    if len(depth_frames) == n_poses:
        return sorted(depth_frames)
    return list(range(1, n_poses + 1))


@dataclass
class VideoResult:
    """Everything measured on one video folder."""

    metrics: dict[str, Any]
    depth: DepthStats
    poses: PoseErrors | None
    frames_in_truth: int
    frames_with_depth: int
    frames_localized: int


def evaluate_video(video: VideoTruth, folder: Path | None) -> VideoResult:
    """Compare one converted video folder (None: missing) with the video's truth."""
    depth_files: dict[int, Path] = {}
    for path in folder.glob("*.npy") if folder is not None else ():
        match = _FRAME_NPY.match(path.name)
        if match and match["stem"] == video.stem:
            depth_files[int(match["frame"])] = path
    factor = 1
    if depth_files:
        sample = np.load(next(iter(depth_files.values())), mmap_mode="r")
        factor = video.camera.width // sample.shape[1]
        if factor < 1 or video.camera.height // factor != sample.shape[0]:
            raise RdcError(
                f"depth maps of {sample.shape[1]}x{sample.shape[0]} are not the video's "
                f"{video.camera.width}x{video.camera.height} divided by an integer",
                path=next(iter(depth_files.values())),
            )
    stats = DepthStats()
    with_depth = 0
    for frame in video.frames:
        true = block_min(video.depth(frame), factor)
        gt = None
        if frame in depth_files:
            gt = np.load(depth_files[frame]).astype(np.float32)
            if gt.shape != true.shape:
                raise RdcError(
                    f"depth of shape {gt.shape}, expected {true.shape}", path=depth_files[frame]
                )
            with_depth += int(np.isfinite(gt).any())
        stats.add(gt, true)
    errors = None
    localized = 0
    if folder is not None and (folder / "poses.txt").is_file():
        poses = _read_kitti(folder / "poses.txt")
        frames = _pose_frames(folder, len(poses), list(depth_files))
        index = {f: i for i, f in enumerate(video.frames)}
        keep = [i for i, f in enumerate(frames) if f in index]
        rows = [index[frames[i]] for i in keep]
        est = poses[keep]
        localized = int(np.all(np.isfinite(est.reshape(len(est), -1)), axis=1).sum())
        errors = pose_errors(video.cam_from_world_r[rows], video.cam_from_world_t[rows], est)
    metrics = {
        "frames_in_truth": len(video.frames),
        "frames_with_depth": with_depth,
        "frames_localized": localized,
        "downscale": factor,
        **stats.metrics(),
        **_pose_metrics(errors),
    }
    return VideoResult(metrics, stats, errors, len(video.frames), with_depth, localized)


def find_video_folders(dataset_dir: Path, truth: SceneTruth) -> dict[str, tuple[str, Path]]:
    """`{relative folder: (stem, folder)}` for the dataset folders named after a truth video."""
    stems = {s for s in truth.video_stems if truth.scene["videos"][s]["depth"]}
    candidates = {p.parent for p in dataset_dir.rglob("*.npy")}
    candidates |= {p.parent for p in dataset_dir.rglob("poses.txt")}
    found = {}
    for folder in sorted(candidates):
        if folder.name in stems:
            key = folder.relative_to(dataset_dir).as_posix() if folder != dataset_dir else "."
            found[key] = (folder.name, folder)
        else:
            logger.debug("skipping %s: not a video of the truth", folder)
    return found


def evaluate(truth_dir: Path | str, dataset_dir: Path | str) -> dict[str, Any]:
    """Metrics of the converted dataset at `dataset_dir` against the truth at `truth_dir`."""
    truth = load_truth(truth_dir)
    dataset = Path(dataset_dir)
    if not dataset.is_dir():
        raise RdcError("no such dataset folder", path=dataset)
    folders = find_video_folders(dataset, truth)
    if not folders:
        raise RdcError(
            "no video folder of the truth's videos in the dataset",
            path=dataset,
            fix=f"give the converted dataset holding <WxH>/<stem>/ for {truth.video_stems}",
        )
    results = {
        key: evaluate_video(truth.video(stem), folder) for key, (stem, folder) in folders.items()
    }
    found = {stem for stem, _ in folders.values()}
    missing = [s for s in truth.video_stems if truth.scene["videos"][s]["depth"] and s not in found]
    for stem in missing:  # no folder at all: every frame counts as empty
        results[stem] = evaluate_video(truth.video(stem), None)
    total = DepthStats()
    for r in results.values():
        total.merge(r.depth)
    pooled = [r.poses for r in results.values() if r.poses is not None]
    scales = [p.scale for p in pooled if p.scale is not None]
    overall_poses = None
    if pooled:
        overall_poses = PoseErrors(
            np.concatenate([p.centre_sq_m2 for p in pooled]),
            np.concatenate([p.rotation_deg for p in pooled]),
            None,
        )
    overall = {
        "videos": len(results),
        "frames_in_truth": sum(r.frames_in_truth for r in results.values()),
        "frames_with_depth": sum(r.frames_with_depth for r in results.values()),
        "frames_localized": sum(r.frames_localized for r in results.values()),
        **total.metrics(),
        **_pose_metrics(overall_poses, float(np.median(scales)) if scales else None),
    }
    scale_errors = [abs(s - 1.0) for s in scales]
    overall["scale_error"] = float(np.median(scale_errors)) if scale_errors else None
    overall["scale_error_max"] = max(scale_errors) if scale_errors else None
    return {
        "truth": str(truth_dir),
        "dataset": str(dataset_dir),
        "videos": {key: r.metrics for key, r in results.items()},
        "missing_videos": missing,
        "overall": overall,
    }
