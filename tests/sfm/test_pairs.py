"""Thorough-scan pairs from the pose priors: nearest neighbours, and views that converge."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pycolmap

from rdc.formats.database import CameraRow, ImageRow, write_rows
from rdc.options import MatchMethod
from rdc.sfm.pairs import ImagePrior, database_priors, prior_pairs, sequence_pairs, write_pairs
from rdc.sfm.thorough import matching_of

HFOV = math.radians(70)


def _looking_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    direction = target - centre
    return direction / np.linalg.norm(direction)


def test_nearest_neighbours_by_horizontal_distance() -> None:
    # a line of cameras 10 m apart at two heights: heights do not count
    priors = {
        f"p{i:02d}": ImagePrior(np.array([10.0 * i, 0.0, 30.0 + 20 * (i % 2)]), None, HFOV)
        for i in range(10)
    }
    pairs = prior_pairs(priors, neighbours=2)
    assert ("p00", "p01") in pairs and ("p00", "p02") in pairs and ("p00", "p03") not in pairs
    assert all(a < b for a, b in pairs) and len(pairs) == len(set(pairs))


def test_cameras_across_an_orbit_are_paired_by_their_converging_views() -> None:
    # 12 cameras on a 60 m circle looking at its centre, and far away 5 nadir cameras
    target = np.zeros(3)
    priors = {}
    for k in range(12):
        angle = 2 * math.pi * k / 12
        centre = np.array([60 * math.cos(angle), 60 * math.sin(angle), 20.0])
        priors[f"orbit_{k:02d}"] = ImagePrior(centre, _looking_at(centre, target), HFOV)
    for k in range(5):
        centre = np.array([500.0 + 10 * k, 0.0, 50.0])
        priors[f"nadir_{k}"] = ImagePrior(centre, np.array([0.0, 0.0, -1.0]), HFOV)
    pairs = set(prior_pairs(priors, neighbours=2, view_neighbours=11))
    assert ("orbit_00", "orbit_06") not in prior_pairs(priors, neighbours=2, view_neighbours=0)
    # opposite cameras, 120 m apart, far beyond the 2 nearest: their axes meet at the centre
    assert ("orbit_00", "orbit_06") in pairs and ("orbit_03", "orbit_09") in pairs
    # parallel nadir axes never meet; the nearest still pair them, and nothing across
    assert ("nadir_0", "nadir_1") in pairs
    assert not [p for p in pairs if p[0].startswith("nadir") != p[1].startswith("nadir")]


def test_cameras_looking_away_from_each_other_are_not_paired_by_view() -> None:
    a, b = np.array([0.0, 0.0, 20.0]), np.array([100.0, 0.0, 20.0])
    priors = {
        "a": ImagePrior(a, np.array([-1.0, 0.0, -0.3]) / np.hypot(1, 0.3), HFOV),
        "b": ImagePrior(b, np.array([1.0, 0.0, -0.3]) / np.hypot(1, 0.3), HFOV),
        "c": ImagePrior(np.array([95.0, 0.0, 20.0]), None, HFOV),
        "d": ImagePrior(np.array([-5.0, 0.0, 20.0]), None, HFOV),
    }
    assert ("a", "b") not in prior_pairs(priors, neighbours=1)
    # turned to face each other, they are
    towards = {
        "a": ImagePrior(a, _looking_at(a, np.array([50.0, 0.0, 0.0])), HFOV),
        "b": ImagePrior(b, _looking_at(b, np.array([50.0, 0.0, 0.0])), HFOV),
    }
    assert ("a", "b") in prior_pairs({**priors, **towards}, neighbours=1)


def test_priors_are_read_from_the_database_for_the_scan_images_only(tmp_path: Path) -> None:
    database = tmp_path / "db.db"
    camera = CameraRow("PINHOLE", 320, 240, (160.0, 160.0, 160.0, 120.0))
    rows = [
        ImageRow(1, "Individual_pictures/a.jpg", 1, (1.0, 2.0, 3.0)),
        ImageRow(2, "Videos/v/v_00001.jpg", 1, (4.0, 5.0, 6.0)),
        ImageRow(3, "Videos/v/v_00002.jpg", 1, (7.0, 8.0, 9.0)),  # not in the scan
        ImageRow(4, "Videos/v/v_00003.jpg", 1, None),  # no prior
    ]
    write_rows(database, {1: camera}, rows)
    names = ["Individual_pictures/a.jpg", "Videos/v/v_00001.jpg", "Videos/v/v_00003.jpg"]
    rotation = pycolmap.Rotation3d(np.array([0.0, 0.0, 0.0, 1.0])).matrix()
    priors = database_priors(database, names, {"Videos/v/v_00001.jpg": rotation})
    assert sorted(priors) == names[:2]
    np.testing.assert_array_equal(priors["Videos/v/v_00001.jpg"].position, [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(priors["Videos/v/v_00001.jpg"].direction, [0.0, 0.0, 1.0])
    assert priors["Individual_pictures/a.jpg"].direction is None
    assert math.isclose(priors["Individual_pictures/a.jpg"].hfov_rad, math.pi / 2)
    pairs = write_pairs(tmp_path / "pairs.txt", prior_pairs(priors))
    assert pairs.read_text() == "Individual_pictures/a.jpg Videos/v/v_00001.jpg\n"


def test_images_without_a_position_are_paired_along_their_folder() -> None:
    names = [f"Videos/v/v_{i:05d}.jpg" for i in range(1, 6)] + ["Videos/w/w_00001.jpg"]
    pairs = sequence_pairs(names, overlap=2)
    assert pairs == [
        ("Videos/v/v_00001.jpg", "Videos/v/v_00002.jpg"),
        ("Videos/v/v_00001.jpg", "Videos/v/v_00003.jpg"),
        ("Videos/v/v_00002.jpg", "Videos/v/v_00003.jpg"),
        ("Videos/v/v_00002.jpg", "Videos/v/v_00004.jpg"),
        ("Videos/v/v_00003.jpg", "Videos/v/v_00004.jpg"),
        ("Videos/v/v_00003.jpg", "Videos/v/v_00005.jpg"),
        ("Videos/v/v_00004.jpg", "Videos/v/v_00005.jpg"),
    ]


def test_auto_matching_is_spatial_when_most_images_have_a_position(tmp_path: Path) -> None:
    database = tmp_path / "db.db"
    camera = CameraRow("PINHOLE", 320, 240, (160.0, 160.0, 160.0, 120.0))
    rows = [ImageRow(i, f"Videos/v/v_{i:05d}.jpg", 1, (float(i), 0.0, 0.0)) for i in range(1, 9)]
    rows += [ImageRow(9, "Videos/w/w_00001.jpg", 1, None)]  # a video without telemetry
    rows += [ImageRow(10, "Videos/w/w_00002.jpg", 1, None)]
    write_rows(database, {1: camera}, rows)
    names = [row.name for row in rows]
    for count, expected in ((10, MatchMethod.SPATIAL), (9, MatchMethod.VOCAB_TREE)):
        # 8 of 10 images with a position: spatial; 7 of 9 (without one of the first 8): not
        chosen = names[:count] if count == 10 else names[1:]
        priors = database_priors(database, chosen)
        assert matching_of(MatchMethod.AUTO, len(priors), len(chosen)) is expected, count
    # a method given is kept, and one image alone has no pairs to find by position
    assert matching_of(MatchMethod.EXHAUSTIVE, 0, 3) is MatchMethod.EXHAUSTIVE
    assert matching_of(MatchMethod.AUTO, 1, 1) is MatchMethod.VOCAB_TREE
