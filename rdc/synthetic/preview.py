"""PNGs of a synthetic scene for a person to look at: frames beside their depth, a lidar map."""

from __future__ import annotations

import logging
from pathlib import Path

import av
import cv2
import laspy
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from rdc.frames import camera_centre
from rdc.fsutil import atomic_path
from rdc.synthetic.truth import SceneTruth, load_truth

logger = logging.getLogger(__name__)

TOP_VIEW_PIXELS = 900


def colour_depth(depth_m: NDArray[np.float32]) -> NDArray[np.uint8]:
    """(H, W, 3) BGR image of a depth map: inverse depth in the turbo colour map, sky black."""
    finite = np.isfinite(depth_m)
    out = np.zeros((*depth_m.shape, 3), dtype=np.uint8)
    if finite.any():
        inv = np.zeros(depth_m.shape, dtype=np.float64)
        inv[finite] = 1.0 / np.maximum(depth_m[finite], 1e-3)
        lo, hi = np.percentile(inv[finite], [1, 99])
        scaled = np.clip((inv - lo) / max(hi - lo, 1e-9), 0, 1)
        coloured = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
        out[finite] = coloured[finite]
    return out


def _decode_frames(path: Path, wanted: set[int]) -> dict[int, NDArray[np.uint8]]:
    """RGB images of the 1-based frames `wanted`."""
    frames: dict[int, NDArray[np.uint8]] = {}
    with av.open(str(path)) as container:
        for i, frame in enumerate(container.decode(video=0), start=1):
            if i in wanted:
                frames[i] = np.asarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8)
            if i >= max(wanted):
                break
    return frames


def _top_view(
    scene_dir: Path, truth: SceneTruth, extent: float
) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """Max height of the regular lidar points per cell (square +-extent, world frame), coloured.

    Also the world xy (N, 2) of the simulated outliers, left out of the map.
    """
    size = TOP_VIEW_PIXELS
    height = np.full((size, size), -np.inf)
    outliers_xy = []
    for scan in truth.scene["lidar"]:
        las = laspy.read(str(scene_dir / "Input" / scan["path"]))
        x = np.asarray(las.x) - truth.centroid[0]
        y = np.asarray(las.y) - truth.centroid[1]
        z = np.asarray(las.z) - truth.centroid[2]
        regular = np.ones(len(x), dtype=bool)
        regular[np.load(truth.root / scan["outliers"])] = False
        outliers_xy.append(np.column_stack([x[~regular], y[~regular]]))
        col = ((x + extent) / (2 * extent) * size).astype(np.int64)
        row = ((extent - y) / (2 * extent) * size).astype(np.int64)
        ok = (col >= 0) & (col < size) & (row >= 0) & (row < size) & regular
        np.maximum.at(height, (row[ok], col[ok]), z[ok])
    for _ in range(3):  # fill the cells between scan lines from their neighbours
        grown = ndimage.maximum_filter(np.where(np.isfinite(height), height, -1e9), size=3)
        height = np.where(np.isfinite(height) | (grown < -1e8), height, grown)
    seen = np.isfinite(height)
    out = np.zeros((size, size, 3), dtype=np.uint8)
    if seen.any():
        lo, hi = np.percentile(height[seen], [1, 99])
        scaled = np.clip((height - lo) / max(hi - lo, 1e-9), 0, 1)
        coloured = cv2.applyColorMap(
            (np.nan_to_num(scaled) * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS
        )
        out[seen] = coloured[seen]
    return out, np.concatenate(outliers_xy)


def _to_pixels(xy: NDArray[np.float64], extent: float) -> NDArray[np.int32]:
    size = TOP_VIEW_PIXELS
    col = (xy[:, 0] + extent) / (2 * extent) * size
    row = (extent - xy[:, 1]) / (2 * extent) * size
    return np.column_stack([col, row]).astype(np.int32)


def write_preview(scene_dir: Path | str, preview_dir: Path | str) -> Path:
    """Write `preview_dir/*.png`: three frames per video beside their depth, a lidar map.

    The map shows the lidar's highest regular point per cell, the simulated
    outliers (red), the picture centres (white) and the video trajectories (one
    colour each).
    """
    scene_dir = Path(scene_dir)
    truth = load_truth(scene_dir / "truth")
    extent = 0.75 * float(truth.scene.get("site_m", 0.0) or 0.0)
    names, r, t = truth.pictures()
    picture_centres = camera_centre(r, t)
    if extent <= 0:
        extent = float(np.abs(picture_centres[:, :2]).max()) * 1.4
    with atomic_path(Path(preview_dir)) as tmp:
        tmp.mkdir(parents=True)
        top, outliers_xy = _top_view(scene_dir, truth, extent)
        for p in _to_pixels(outliers_xy, extent):
            cv2.circle(top, (int(p[0]), int(p[1])), 1, (0, 0, 255), -1)
        for p in _to_pixels(picture_centres[:, :2], extent):
            cv2.circle(top, (int(p[0]), int(p[1])), 4, (255, 255, 255), -1)
        palette = [(0, 0, 255), (0, 165, 255), (255, 0, 255), (255, 255, 0), (0, 255, 0)]
        for k, stem in enumerate(truth.video_stems):
            video = truth.video(stem)
            centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
            pts = _to_pixels(centres[:, :2], extent).reshape(-1, 1, 2)
            colour = palette[k % len(palette)]
            cv2.polylines(top, [pts], False, colour, 2)
            cv2.putText(
                top,
                stem,
                (int(pts[0, 0, 0]) + 5, int(pts[0, 0, 1])),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5,
                colour,
                1,
            )
            n = len(video.frames)
            wanted = sorted({1, (n + 1) // 2, n})
            images = _decode_frames(scene_dir / "Input" / str(video.info["path"]), set(wanted))
            for frame in wanted:
                image = cv2.cvtColor(images[frame], cv2.COLOR_RGB2BGR)
                if video.has_depth:
                    image = np.hstack([image, colour_depth(video.depth(frame))])
                cv2.imwrite(str(tmp / f"{stem}_{frame:05d}.png"), image)
        cv2.imwrite(str(tmp / "lidar_top_view.png"), top)
        pictures_root = scene_dir / "Input" / "Pictures"
        for name in names[:: max(len(names) // 4, 1)][:4]:
            picture = cv2.imread(str(pictures_root / name))
            if picture is not None:
                cv2.imwrite(str(tmp / f"picture_{Path(name).stem}.png"), picture)
    logger.info("preview written to %s", preview_dir)
    return Path(preview_dir)
