"""Image pairs for step 6: a video's new frames with the frames next to them in time and
the images already registered.

Registering a frame needs matches with registered images (their 3D points); matches
among new frames only triangulate more points. The original matched each chunk
sequentially (every frame with the next 10 and, quadratically, up to 512 frames ahead)
with loop detection against 50 retrieved images: at a video's full frame rate most of
those pairs are the same view again, or views that do not overlap at all, and each
costs a descriptor matching (`docs/sfm_profile.md`). Here each new frame is paired with

- the next `sequential` frames of its video (new or registered), which tie the new
  frames to each other;
- the `around` registered frames of its video nearest in time before it and after it
  (the low-fps frames, and the video's frames in the thorough scan): the registration's
  2D-3D matches, and no drift, since no frame relies on points of frames registered
  just before it;
- where it has a position prior, the `nearest` registered images of other folders by
  horizontal distance, and, where its orientation is known too, the `views` registered
  images whose views converge with its own (`rdc.sfm.pairs`): pictures and other videos'
  frames of the same place, for a video the scan holds few frames of.

The registered images' poses come from the model, exact; the new frames' from the
telemetry. Frames left out by the mapping or the registration get a second chance by
retrieval (`VocabTreePairing` with their list) in `rdc.sfm.localization`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath

import numpy as np
import pycolmap

from rdc.sfm.pairs import MAX_RANGE_M, ImagePrior, converging


@dataclass(frozen=True)
class FramePairing:
    """How many pairs of each kind a new frame gets (module docstring)."""

    sequential: int
    around: int
    nearest: int = 0
    views: int = 0


LOWFPS_PAIRING = FramePairing(sequential=2, around=2, nearest=5, views=5)
"""The low-fps frames (about one a second), mapped from the georeferenced model: few, so
they can afford the other folders' images that tie a video to the scan."""
CHUNK_PAIRING = FramePairing(sequential=2, around=1)
"""Every other frame, registered into the low-fps model: about 4 pairs a frame (the
sequential matching with loop detection made 12 on the small scene)."""


def registered_views(rec: pycolmap.Reconstruction) -> dict[str, ImagePrior]:
    """name -> the pose of every registered image of `rec`, as an `ImagePrior`."""
    views = {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        camera = rec.cameras[image.camera_id]
        rotation = np.asarray(image.cam_from_world().rotation.matrix(), dtype=np.float64)
        views[image.name] = ImagePrior(
            np.asarray(image.projection_center(), dtype=np.float64),
            rotation[2],
            2 * math.atan(camera.width / (2 * camera.focal_length_x)),
        )
    return views


def _folder(name: str) -> str:
    return str(PurePosixPath(name).parent)


def frame_pairs(
    new: Sequence[str],
    registered: Mapping[str, ImagePrior],
    priors: Mapping[str, ImagePrior],
    pairing: FramePairing,
) -> list[tuple[str, str]]:
    """The pairs of the module docstring for the frames `new` (image names; a video's frames
    sort in time), each once, sorted. `registered`: the poses of the images already in the
    model; `priors`: the new frames' telemetry (those without one get the time pairs only)."""
    pairs: set[tuple[str, str]] = set()

    def add(a: str, b: str) -> None:
        if a != b:
            pairs.add((a, b) if a < b else (b, a))

    new_set = set(new)
    by_folder: dict[str, list[str]] = {}
    for name in sorted(new_set | set(registered)):
        by_folder.setdefault(_folder(name), []).append(name)
    for folder, frames in by_folder.items():
        if not new_set.intersection(frames):
            continue
        anchors = np.array([i for i, name in enumerate(frames) if name in registered], dtype=int)
        for i, name in enumerate(frames):
            if name not in new_set:
                continue
            for other in frames[i + 1 : i + 1 + pairing.sequential]:
                add(name, other)
            if pairing.around and len(anchors):
                split = int(np.searchsorted(anchors, i))
                for j in anchors[max(0, split - pairing.around) : split + pairing.around]:
                    add(name, frames[int(j)])
        if pairing.nearest or pairing.views:
            others = [n for n in registered if _folder(n) != folder]
            for name in frames:
                if name in new_set and name in priors:
                    for other in _prior_partners(priors[name], others, registered, pairing):
                        add(name, other)
    return sorted(pairs)


def _prior_partners(
    prior: ImagePrior,
    others: Sequence[str],
    registered: Mapping[str, ImagePrior],
    pairing: FramePairing,
) -> list[str]:
    """The `nearest` of `others` by horizontal distance to `prior`, and, where `prior` has
    a direction, the `views` whose views converge with it best."""
    if not others:
        return []
    centres = np.array([registered[n].position for n in others])
    distance = np.linalg.norm(centres[:, :2] - prior.position[:2], axis=1)
    chosen = [others[int(j)] for j in np.argsort(distance, kind="stable")[: pairing.nearest]]
    if pairing.views and prior.direction is not None:
        directions = np.array([registered[n].direction for n in others])
        hfov = np.array([registered[n].hfov_rad for n in others])
        candidates, score = converging(
            np.vstack([centres, prior.position]),
            np.vstack([directions, prior.direction]),
            np.append(hfov, prior.hfov_rad),
            len(others),
            MAX_RANGE_M,
        )
        order = candidates[np.argsort(score, kind="stable")][: pairing.views]
        chosen += [others[int(j)] for j in order]
    return chosen
