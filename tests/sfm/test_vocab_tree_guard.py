"""A COLMAP 3 vocabulary tree is refused before pycolmap 4 could abort the process on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rdc.errors import RdcError
from rdc.layout import Workspace
from rdc.sfm.pycolmap_backend import PycolmapBackend
from rdc.sfm.thorough import workspace_vocab_tree


def _colmap3_tree(path: Path) -> Path:
    # COLMAP 3's vocab_tree_builder format starts with (num_words, dimension 128) as uint64
    path.write_bytes(np.array([256, 128], dtype="<u8").tobytes() + bytes(64))
    return path


def test_a_colmap3_tree_given_is_refused(tmp_path: Path) -> None:
    tree = _colmap3_tree(tmp_path / "vocab_tree_flickr100K_words256K.bin")
    with pytest.raises(RdcError) as caught:
        workspace_vocab_tree(tree, Workspace(tmp_path / "ws"), PycolmapBackend())
    assert caught.value.path == tree and "--vocab_tree" in (caught.value.fix or "")
