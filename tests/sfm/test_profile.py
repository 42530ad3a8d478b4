"""`rdc.sfm.profile`: where the photogrammetry's time goes, phase by phase."""

from __future__ import annotations

from pathlib import Path

import pycolmap

from rdc.sfm.backend import ExhaustivePairing, ExtractionOptions, MappingOptions, MatchingOptions
from rdc.sfm.profile import ProfiledBackend, SfmProfile
from rdc.sfm.pycolmap_backend import PycolmapBackend
from tests.sfm.rendered_scene import render_scene


def test_each_phase_is_timed_with_what_it_worked_on(tmp_path: Path) -> None:
    scene = render_scene(tmp_path / "images", grid=(3, 3))
    database = tmp_path / "scene.db"
    backend = ProfiledBackend(PycolmapBackend())
    backend.extract_features(
        database, scene.root, scene.names, ExtractionOptions(camera_model="SIMPLE_RADIAL")
    )
    backend.match(database, ExhaustivePairing(), MatchingOptions())
    models = backend.map(database, scene.root, tmp_path / "sparse", MappingOptions())

    profile = backend.profile
    n = len(scene.names)
    extraction, matching = profile.phases["extraction"], profile.phases["matching"]
    assert (extraction.calls, extraction.images) == (1, n)
    # exhaustive matching tries every pair; those whose views overlap are verified
    assert matching.pairs == n * (n - 1) // 2
    with pycolmap.Database.open(database) as db:
        _, geometries = db.read_two_view_geometries()
        with_inliers = sum(1 for g in geometries if len(g.inlier_matches) > 0)
    assert matching.verified_pairs == with_inliers > 0
    assert 0.0 <= profile.wasted_pairs < 1.0
    assert profile.phases["mapping"].calls == 1 and models
    for phase in (extraction, matching, profile.phases["mapping"]):
        assert phase.wall_s > 0 and phase.cpu_s > 0
    assert "matching" in profile.describe() and f"{matching.pairs} pairs" in profile.describe()

    written = profile.write(tmp_path / "profile.json")
    again = SfmProfile.read(written)
    assert again.phases["matching"] == matching
    assert again.phases["registration"].calls == 0  # never called: not in the file
