"""The same input gives the same models: COLMAP's random choices are seeded
(`rdc.sfm.backend.RANDOM_SEED`), so a pair's geometric verification finds the same inliers
however the threads share the pairs."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pycolmap
import pytest

from rdc.sfm.backend import RANDOM_SEED, MatchingOptions
from rdc.sfm.pycolmap_backend import PycolmapBackend, verification_options
from tests.conftest import PartialWorkspace

PAIR_ID_BASE = 2147483647
"""COLMAP's pair id: `image_id1 * PAIR_ID_BASE + image_id2`."""

HARD_PAIRS = 400
"""The verified pairs with the fewest inliers, where RANSAC's draws decide borderline
matches: on the tiny scene about one in eight of them differed between two unseeded runs."""


def _verified(database: Path) -> dict[tuple[str, str], tuple[int, bytes]]:
    """Each verified pair, by its images' names: its inlier count and inliers."""
    with sqlite3.connect(database) as db:
        names = dict(db.execute("SELECT image_id, name FROM images"))
        rows = db.execute("SELECT pair_id, rows, data FROM two_view_geometries WHERE rows > 0")
        return {
            (names[pair // PAIR_ID_BASE], names[pair % PAIR_ID_BASE]): (count, bytes(data))
            for pair, count, data in rows
        }


def _verify(source: Path, pairs: Path, target: Path, seed: int) -> dict:
    shutil.copyfile(source, target)
    with sqlite3.connect(target) as db:
        db.execute("DELETE FROM two_view_geometries")
    options = verification_options(MatchingOptions())
    options.ransac.random_seed = seed
    pycolmap.verify_matches(target, pairs, options=options)
    return _verified(target)


@pytest.mark.slow
def test_two_verifications_of_the_same_matches_find_the_same_inliers(
    tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    database = tiny_partial_workspace.workspace / "scan_thorough.db"
    verified = _verified(database)
    hard = sorted(verified, key=lambda pair: verified[pair][0])[:HARD_PAIRS]
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("".join(f"{a} {b}\n" for a, b in hard))

    first = _verify(database, pairs, tmp_path / "first.db", RANDOM_SEED)
    second = _verify(database, pairs, tmp_path / "second.db", RANDOM_SEED)
    assert len(first) > HARD_PAIRS // 2
    assert first == second
    # what the pipeline verified with the same seed, it finds again
    assert {pair: verified[pair] for pair in first} == first


def test_every_random_choice_of_colmap_is_seeded() -> None:
    from rdc.sfm.backend import MappingOptions

    assert RANDOM_SEED >= 0  # -1 is COLMAP's seed from the clock
    assert verification_options(MatchingOptions()).ransac.random_seed == RANDOM_SEED
    assert PycolmapBackend()._pipeline_options(MappingOptions()).random_seed == RANDOM_SEED
