"""Image pairs for the thorough photogrammetry, from the pose priors of the images in it.

COLMAP's spatial matcher takes every database image with a position prior. Steps 2
and 3 reserve a row (with its prior) for every frame of every video, while the
thorough scan holds only a sample of them: the nearest neighbours of a picture were
then mostly frames with no features at all, and pictures 16 m apart were never
matched (the tiny demo scene: grid pictures 1 and 2). So the pairs are chosen here,
among the images of the scan only, and matched as a list (`ImportedPairs`).

Each image is paired with
- its `neighbours` nearest images by horizontal distance (COLMAP's spatial matcher:
  drone pictures and frames taken at different heights over the same ground), and
- where its orientation is known (video metadata), up to `view_neighbours` oriented
  images whose views converge on the same place: the two optical axes pass within
  the half field of view of each other, in front of both cameras, within
  `max_range_m`. Cameras on the far side of an orbit look at the same object from
  100 m away; no distance criterion finds them.

Images with no position prior (a video without telemetry) are paired along their
folder (`sequence_pairs`); the images the mapper then leaves out get a second chance
by retrieval (`rdc.sfm.thorough`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np
import pycolmap

from rdc.fsutil import write_text_atomic

NEIGHBOURS = 50
"""Nearest images matched with each one (COLMAP's spatial matcher's default)."""
MAX_RANGE_M = 300.0
"""Farthest distance along an optical axis at which two views are taken to meet."""


@dataclass(frozen=True)
class ImagePrior:
    """What the pairing knows of an image: its position (world frame, metres), its
    viewing direction (unit vector, world frame) where known, its horizontal field of
    view (radians)."""

    position: np.ndarray
    direction: np.ndarray | None
    hfov_rad: float


def database_priors(
    database: Path,
    names: Sequence[str],
    rotations: Mapping[str, np.ndarray] | None = None,
) -> dict[str, ImagePrior]:
    """The priors of `names` that have a position prior in `database`; `rotations`
    (name -> `cam_from_world` rotation) give the viewing directions."""
    rotations = rotations or {}
    wanted = set(names)
    with pycolmap.Database.open(database) as db:
        cameras = {c.camera_id: c for c in db.read_all_cameras()}
        images = {i.image_id: i for i in db.read_all_images() if i.name in wanted}
        positions = {
            p.corr_data_id.id: np.asarray(p.position, dtype=np.float64)
            for p in db.read_all_pose_priors()
            if p.corr_data_id.sensor_id.type == pycolmap.SensorType.CAMERA
        }
    priors = {}
    for image_id, image in images.items():
        position = positions.get(image_id)
        if position is None or not np.isfinite(position).all():
            continue
        camera = cameras[image.camera_id]
        hfov = 2 * math.atan(camera.width / (2 * camera.focal_length_x))
        rotation = rotations.get(image.name)
        direction = None if rotation is None else np.asarray(rotation)[2].astype(np.float64)
        priors[image.name] = ImagePrior(position, direction, hfov)
    return priors


def converging(
    centres: np.ndarray, directions: np.ndarray, hfov: np.ndarray, i: int, max_range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Images whose optical axis meets image `i`'s (see the module docstring), with a
    score (the axes' miss distance over the range: smaller is better)."""
    d0, c0 = directions[i], centres[i]
    w = c0 - centres
    b = directions @ d0
    d = w @ d0
    e = np.einsum("ij,ij->i", directions, w)
    denominator = 1.0 - b**2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * e - d) / denominator  # along i's axis
        t = (e - b * d) / denominator  # along the other's axis
    ok = (denominator > 1e-6) & (s > 0) & (t > 0) & (s < max_range_m) & (t < max_range_m)
    ok[i] = False
    meet_i = c0 + np.outer(np.where(ok, s, 0), d0)
    meet_j = centres + directions * np.where(ok, t, 0)[:, None]
    miss = np.linalg.norm(meet_i - meet_j, axis=1)
    reach = np.minimum(s, t) * np.tan(0.5 * np.minimum(hfov, hfov[i]))
    ok &= miss < reach
    candidates = np.flatnonzero(ok)
    return candidates, miss[candidates] / np.minimum(s, t)[candidates]


def prior_pairs(
    priors: Mapping[str, ImagePrior],
    *,
    neighbours: int = NEIGHBOURS,
    view_neighbours: int = NEIGHBOURS,
    max_range_m: float = MAX_RANGE_M,
) -> list[tuple[str, str]]:
    """The pairs of the module docstring, each once, sorted: per image its `neighbours`
    nearest and its `view_neighbours` best converging views (the axes' miss distance over
    the range, smallest first)."""
    names = sorted(priors)
    if len(names) < 2:
        return []
    centres = np.array([priors[n].position for n in names])
    horizontal = centres[:, :2]
    oriented = [i for i, n in enumerate(names) if priors[n].direction is not None]
    directions = np.zeros_like(centres)
    for i in oriented:
        directions[i] = priors[names[i]].direction
    hfov = np.array([priors[n].hfov_rad for n in names])
    is_oriented = np.zeros(len(names), dtype=bool)
    is_oriented[oriented] = True
    pairs: set[tuple[str, str]] = set()

    def add(i: int, others: np.ndarray) -> None:
        for j in others:
            a, b = names[i], names[int(j)]
            pairs.add((a, b) if a < b else (b, a))

    for i in range(len(names)):
        distance = np.linalg.norm(horizontal - horizontal[i], axis=1)
        distance[i] = np.inf
        add(i, np.argsort(distance, kind="stable")[: min(neighbours, len(names) - 1)])
        if is_oriented[i]:
            candidates, score = converging(centres, directions, hfov, i, max_range_m)
            candidates, score = candidates[is_oriented[candidates]], score[is_oriented[candidates]]
            add(i, candidates[np.argsort(score, kind="stable")[:view_neighbours]])
    return sorted(pairs)


def sequence_pairs(names: Sequence[str], overlap: int = 10) -> list[tuple[str, str]]:
    """Pairs of the images that have no position: each with the next `overlap` images of
    its folder by name (a video's frames in time, a survey's pictures in order)."""
    folders: dict[str, list[str]] = {}
    for name in sorted(names):
        folders.setdefault(str(PurePosixPath(name).parent), []).append(name)
    pairs = []
    for members in folders.values():
        for i, first in enumerate(members):
            pairs += [(first, second) for second in members[i + 1 : i + 1 + overlap]]
    return pairs


def write_pairs(path: Path, pairs: Sequence[tuple[str, str]]) -> Path:
    """One `name1 name2` line a pair (COLMAP's matches import format)."""
    write_text_atomic(path, "".join(f"{a} {b}\n" for a, b in pairs))
    return path
