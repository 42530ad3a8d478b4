"""Fixtures of the media tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def synthetic_small(small_scene: Path) -> Path:
    """The suite's small synthetic scene (`tests/conftest.py`)."""
    return small_scene
