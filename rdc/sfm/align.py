"""Model alignment and merging, on `pycolmap.Reconstruction`s (backend-independent).

- `georegister`: the seed's `colmap model_aligner` with `--ref_images_path
  georef.txt --robust_alignment_max_error`: a Sim3 from the model to the GPS
  positions, robust to outliers.
- `merge_models`: the seed's `colmap model_merger`: the images (with their
  poses) and points of `source` added to `target`, after an optional Sim3
  estimated from their common images.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.sfm.models import copy_image

logger = logging.getLogger(__name__)


def read_georef(path: Path) -> dict[str, np.ndarray]:
    """`georef.txt`: one `image_name x y z` a line (world frame, metres)."""
    references: dict[str, np.ndarray] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.rsplit(maxsplit=3)
        try:
            references[parts[0]] = np.array([float(v) for v in parts[1:]], dtype=np.float64)
        except (ValueError, IndexError) as error:
            raise RdcError(
                f"line {number} is not 'name x y z': {line!r}",
                path=path,
                fix="re-run step 3, which writes this file",
            ) from error
    return references


def georegister(
    rec: pycolmap.Reconstruction,
    references: dict[str, np.ndarray],
    *,
    max_error: float = 5.0,
    min_common_images: int = 3,
) -> pycolmap.Sim3d | None:
    """Transform `rec` in place onto the reference positions; the Sim3 used, or None.

    RANSAC rejects references farther than `max_error` metres from the aligned
    camera centre (bad GPS fixes). With fewer than `min_common_images` usable
    references the model is left as it is, unscaled, as the seed does.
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
    locations = np.stack([references[n] for n in names])
    sim3 = pycolmap.align_reconstruction_to_locations(
        rec, names, locations, min_common_images, ransac
    )
    if sim3 is None:
        logger.warning("the GPS alignment failed: the model keeps its own frame and scale")
        return None
    rec.transform(sim3)
    centres = {i.name: i.projection_center() for i in rec.images.values() if i.has_pose}
    errors = np.array([np.linalg.norm(centres[n] - references[n]) for n in names])
    logger.info(
        "georegistration: scale %.4f, %d references, median error %.2f m, %d beyond %.1f m",
        sim3.scale,
        len(names),
        float(np.median(errors)),
        int((errors > max_error).sum()),
        max_error,
    )
    return sim3


def merge_models(
    target: pycolmap.Reconstruction,
    source: pycolmap.Reconstruction,
    *,
    align: bool = False,
    max_reproj_error: float = 8.0,
) -> pycolmap.Reconstruction:
    """`target` plus the images and points of `source` that it lacks (a new model).

    Image and camera ids must mean the same images and cameras in both models
    (they come from copies of one database). With `align`, `source` is first
    moved onto `target` by a Sim3 estimated from their common images; otherwise
    both must already share a frame. A source point keeps the observations in
    images new to the target, and those whose keypoint has no 3D point there.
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
        if merged.exists_image(image_id) or not image.has_pose:
            continue
        copy_image(merged, source, image_id)
        new_images.append(image_id)
    added = 0
    for point in source.points3D.values():
        elements = [
            pycolmap.TrackElement(e.image_id, e.point2D_idx)
            for e in point.track.elements
            if merged.exists_image(e.image_id)
            and merged.images[e.image_id].has_pose
            and not merged.images[e.image_id].points2D[e.point2D_idx].has_point3D()
        ]
        if len({e.image_id for e in elements}) >= 2:
            merged.add_point3D(point.xyz, pycolmap.Track(elements), point.color)
            added += 1
    logger.info("merged %d new images and %d points", len(new_images), added)
    return merged
