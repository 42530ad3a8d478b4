"""Fixtures of the dataset tests: the tiny scene (`dataset_scene`), the toolkit on the path."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[2]
# The toolkit is its own package (`pip install -e evaluation_toolkit`); the tests use its
# source tree, installed or not. (From the project root, the folder `evaluation_toolkit/`
# would otherwise be imported as an empty namespace package.)
sys.path.insert(0, str(PROJECT_ROOT / "evaluation_toolkit"))

from dataset_scene import TinyScene, convert_tiny_scene, write_tiny_scene  # noqa: E402


@pytest.fixture
def tiny_scene(tmp_path: Path) -> TinyScene:
    return write_tiny_scene(tmp_path)


@pytest.fixture
def converted(tiny_scene: TinyScene) -> TinyScene:
    """The tiny scene, converted (downscale 2) into its dataset root."""
    return convert_tiny_scene(tiny_scene)
