"""Model alignment and merging, on `pycolmap.Reconstruction`s (backend-independent).

- `georegister`: the original's `colmap model_aligner` with `--ref_images_path
  georef.txt --robust_alignment_max_error`: a Sim3 from the model to the GPS
  positions, robust to outliers; then refined (`refine_georegistration`) with
  what model_aligner ignores: the drone's orientation for video frames, and
  the fact that the frames of one video share their GPS bias.
- `merge_models`: the original's `colmap model_merger`: the images (with their
  poses) and points of `source` added to `target`, after an optional Sim3
  estimated from their common images.
"""

from __future__ import annotations

import logging

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import copy_image
from rdc.sfm.backend import RANDOM_SEED

logger = logging.getLogger(__name__)


def georegister(
    rec: pycolmap.Reconstruction,
    references: dict[str, np.ndarray],
    *,
    max_error: float = 5.0,
    min_common_images: int = 3,
    orientations: dict[str, np.ndarray] | None = None,
    groups: dict[str, str] | None = None,
) -> pycolmap.Sim3d | None:
    """Transform `rec` in place onto the reference positions; the Sim3 used, or None.

    RANSAC rejects references farther than `max_error` metres from the aligned
    camera centre (bad GPS fixes). With fewer than `min_common_images` usable
    references the model is left as it is, unscaled, as the original does. The
    RANSAC estimate is then refined on its inliers by `refine_georegistration`
    with `orientations` (image name -> measured 3x3 `cam_from_world` rotation,
    in the references' frame) and `groups` (image name -> the name of the
    video whose GPS it shares); both optional.
    """
    names = [
        image.name for image in rec.images.values() if image.has_pose and image.name in references
    ]
    if len(names) < min_common_images:
        logger.warning(
            "only %d registered images have a GPS position (at least %d needed): the model "
            "keeps its own frame and scale",
            len(names),
            min_common_images,
        )
        return None
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = max_error
    ransac.random_seed = RANDOM_SEED
    locations = np.stack([references[n] for n in names])
    sim3 = pycolmap.align_reconstruction_to_locations(
        rec, names, locations, min_common_images, ransac
    )
    if sim3 is None:
        logger.warning("the GPS alignment failed: the model keeps its own frame and scale")
        return None
    rec.transform(sim3)
    errors = _centre_errors(rec, names, references)
    logger.info(
        "georegistration (RANSAC): scale %.4f, %d references, median error %.2f m, "
        "%d beyond %.1f m",
        sim3.scale,
        len(names),
        float(np.median(errors)),
        int((errors > max_error).sum()),
        max_error,
    )
    inliers = [n for n, e in zip(names, errors, strict=True) if e <= max_error]
    refinement = refine_georegistration(rec, inliers, references, orientations, groups)
    if refinement is None:
        return sim3
    rec.transform(refinement)
    errors = _centre_errors(rec, names, references)
    logger.info("georegistration refined: median error %.2f m", float(np.median(errors)))
    return refinement * sim3


MIN_ORIENTATIONS = 3
"""Measured orientations needed to take the alignment's rotation from them."""


def _centre_errors(
    rec: pycolmap.Reconstruction, names: list[str], references: dict[str, np.ndarray]
) -> np.ndarray:
    centres = {i.name: i.projection_center() for i in rec.images.values() if i.has_pose}
    return np.array([np.linalg.norm(centres[n] - references[n]) for n in names])


def _nearest_rotation(matrix: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(matrix)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return np.asarray(u @ d @ vt)


def refine_georegistration(
    rec: pycolmap.Reconstruction,
    names: list[str],
    references: dict[str, np.ndarray],
    orientations: dict[str, np.ndarray] | None = None,
    groups: dict[str, str] | None = None,
) -> pycolmap.Sim3d | None:
    """The Sim3 that best moves `rec`'s images `names` onto their references (None: too few).

    Weighted least squares, with two pieces of knowledge a plain fit of the
    positions lacks:

    - a drone's GPS error drifts slowly: the frames of one video (same
      `groups` value) share most of it, so together they weigh as much as one
      independent position (each 1/n), while every other image weighs 1;
      otherwise a video's bias pulls the whole model as if it were signal;
    - with `MIN_ORIENTATIONS` or more measured orientations (`cam_from_world`
      rotations in the references' frame, from the video metadata), the
      rotation is their chordal mean relative to the model's, which is far
      better determined than by positions of about 1 m noise over a few tens
      of metres (a 1 m tilt error over 60 m is 1 degree). Orientation errors
      are taken as independent from frame to frame.

    Scale and translation are then the weighted least-squares fit with that
    rotation (without orientations, rotation too: weighted Umeyama).
    """
    images = {i.name: i for i in rec.images.values() if i.has_pose}
    names = [n for n in names if n in images]
    if len(names) < 3:
        return None
    groups = groups or {}
    sizes: dict[str, int] = {}
    for n in names:
        if n in groups:
            sizes[groups[n]] = sizes.get(groups[n], 0) + 1
    weights = np.array([1.0 / sizes[groups[n]] if n in groups else 1.0 for n in names])
    weights /= weights.sum()
    src = np.stack([images[n].projection_center() for n in names])
    dst = np.stack([references[n] for n in names])
    src_mean, dst_mean = weights @ src, weights @ dst
    a, b = src - src_mean, dst - dst_mean

    measured = [n for n in images if orientations is not None and n in orientations]
    if len(measured) >= MIN_ORIENTATIONS:
        assert orientations is not None
        total = sum(
            orientations[n].T @ np.asarray(images[n].cam_from_world().rotation.matrix())
            for n in measured
        )
        rotation = _nearest_rotation(np.asarray(total))
        source = f"{len(measured)} orientations"
    else:
        rotation = _nearest_rotation((weights[:, None] * b).T @ a)
        source = "positions"
    rotated = a @ rotation.T
    scale = float(
        (weights * (rotated * b).sum(axis=1)).sum() / (weights * (a * a).sum(axis=1)).sum()
    )
    translation = dst_mean - scale * rotation @ src_mean
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    logger.info(
        "georegistration refinement: rotation from %s (%.3f deg), scale %.5f, %d positions "
        "in %d groups",
        source,
        angle,
        scale,
        len(names),
        len(set(groups.get(n, n) for n in names)),
    )
    return pycolmap.Sim3d(scale, pycolmap.Rotation3d(rotation), translation)


def merge_models(
    target: pycolmap.Reconstruction,
    source: pycolmap.Reconstruction,
    *,
    align: bool = False,
    max_reproj_error: float = 8.0,
) -> pycolmap.Reconstruction:
    """`target` plus the images and points of `source` that it lacks (a new model).

    An image the target holds without a pose takes its pose in `source`.

    Image and camera ids must mean the same images and cameras in both models
    (they come from copies of one database). With `align`, `source` is first
    moved onto `target` by a Sim3 estimated from their common images; otherwise
    both must already share a frame. A source point keeps the observations in
    images new to the target, and those whose keypoint has no 3D point there;
    when its other observations are of exactly one target point, it is that
    point, whose track they extend (as COLMAP's `model_merger`); otherwise it
    is a new point when seen by two images or more.
    """
    if align:
        sim3 = pycolmap.align_reconstructions_via_reprojections(
            source, target, max_reproj_error=max_reproj_error
        )
        if sim3 is None:
            raise RdcError(
                "the two models could not be aligned: too few common images",
                fix="check that the video overlaps the thorough reconstruction",
            )
        source = pycolmap.Reconstruction(source)
        source.transform(sim3)
    merged = pycolmap.Reconstruction(target)
    new_images = []
    for image_id, image in source.images.items():
        if not image.has_pose:
            continue
        if merged.exists_image(image_id):
            if merged.images[image_id].has_pose:
                continue
            # In the target without a pose (e.g. deregistered to be registered again).
            frame = merged.frames[merged.images[image_id].frame_id]
            frame.rig_from_world = source.frames[image.frame_id].rig_from_world
            merged.register_frame(frame.frame_id)
        else:
            copy_image(merged, source, image_id)
        new_images.append(image_id)
    added = extended = 0
    for point in source.points3D.values():
        fresh, linked = [], set()
        for e in point.track.elements:
            if not (merged.exists_image(e.image_id) and merged.images[e.image_id].has_pose):
                continue
            point2D = merged.images[e.image_id].points2D[e.point2D_idx]
            if point2D.has_point3D():
                linked.add(point2D.point3D_id)
            else:
                fresh.append(pycolmap.TrackElement(e.image_id, e.point2D_idx))
        if len(linked) == 1 and fresh:  # the same point: one track (COLMAP's rule)
            point_id = merged.add_point3D(point.xyz, pycolmap.Track(fresh), point.color)
            merged.merge_points3D(point_id, linked.pop())
            extended += 1
        elif len({e.image_id for e in fresh}) >= 2:
            merged.add_point3D(point.xyz, pycolmap.Track(fresh), point.color)
            added += 1
    logger.info(
        "merged %d new images and %d points; %d points seen in both extended",
        len(new_images),
        added,
        extended,
    )
    return merged
