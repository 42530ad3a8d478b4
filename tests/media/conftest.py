"""Fixtures of the media tests: the synthetic scenes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.conftest import SYNTHETIC_SEED, synthetic_source_hash


@pytest.fixture(scope="session")
def synthetic_small(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """The small synthetic scene (seed 0), `DIR` with `Input/` and `truth/`: the suite's
    `small_scene` fixture when there is one, else generated here (minutes), kept in
    `$RDC_SYNTHETIC_CACHE` when set, as the suite's `tiny_scene` does."""
    try:
        scene = request.getfixturevalue("small_scene")
    except pytest.FixtureLookupError:
        scene = None
    if scene is not None:
        return scene if isinstance(scene, Path) else Path(scene.root)
    from rdc.synthetic.generate import generate

    key = f"small-seed{SYNTHETIC_SEED}-{synthetic_source_hash()}"
    cache = os.environ.get("RDC_SYNTHETIC_CACHE")
    out = Path(cache) / key if cache else tmp_path_factory.mktemp("synthetic") / key
    if not (out / "truth" / "scene.json").is_file():
        generate(out, "small", SYNTHETIC_SEED)
    return out
