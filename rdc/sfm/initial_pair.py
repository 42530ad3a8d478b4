"""The mapper's first two images, chosen among the individual pictures.

COLMAP starts a model from the pair it finds best connected. In a scan that joins
pictures and video frames, that can be two frames of a video flying forward: low
resolution, little parallax across the view, and a start from which the tiny demo
scene's model folded (camera centres 10 to 25 m from the truth, the pictures' focal
lengths drifting by a third) while its reprojection error stayed at 0.7 px. Started
from two pictures, the same matches give a model within 10 cm. Pictures are what a
survey takes for the photogrammetry: sharp, full resolution, overlapping by design.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pycolmap

from rdc.layout import INDIVIDUAL_PICTURES

MIN_INLIERS = 100
"""Verified matches a starting pair needs."""


def picture_pairs_by_inliers(database: Path, names: Sequence[str]) -> list[tuple[int, int]]:
    """Image-id pairs of two pictures among `names` with a verified geometry of at least
    `MIN_INLIERS` inliers, the best connected first."""
    wanted = {n for n in names if n.startswith(f"{INDIVIDUAL_PICTURES}/")}
    with pycolmap.Database.open(database) as db:
        pictures = {i.image_id for i in db.read_all_images() if i.name in wanted}
        pair_ids, counts = db.read_two_view_geometry_num_inliers()
    scored = []
    for pair_id, count in zip(pair_ids, counts, strict=True):
        first, second = pycolmap.pair_id_to_image_pair(pair_id)
        if first in pictures and second in pictures and count >= MIN_INLIERS:
            scored.append((-int(count), int(first), int(second)))
    return [(first, second) for _, first, second in sorted(scored)]
