"""Step 4's mapping behind its quality gate: remedies tried in order, then a clear stop."""

from __future__ import annotations

import logging
from pathlib import Path

import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.formats.colmap_model import read_model
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.sfm.backend import MatchingOptions
from rdc.sfm.pycolmap_backend import PycolmapBackend
from rdc.sfm.quality import Gate
from rdc.sfm.thorough import ThoroughMapping
from rdc.step_options import ThoroughStepOptions


def _mapping(tmp_path: Path, gate: Gate) -> tuple[ThoroughMapping, Path]:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    database = layout.workspace.thorough_db
    database.parent.mkdir(parents=True)
    db = pycolmap.Database.open(database)
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_frames_per_rig=12, num_points3D=300, prior_position=True
    )
    pycolmap.synthesize_dataset(options, db)
    names = sorted(image.name for image in db.read_all_images())
    db.close()
    layout.workspace.colmap_img_root.mkdir(parents=True)
    mapping = ThoroughMapping(
        layout.workspace,
        ThoroughStepOptions.of(PipelineOptions()),
        PycolmapBackend(),
        names,
        gate,
    )
    return mapping, tmp_path / "Thorough"


def test_a_model_that_passes_is_kept_at_the_first_mapping(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    mapping, folder = _mapping(tmp_path, Gate())
    assert mapping.use_priors and len(mapping.positions) == 12
    with caplog.at_level(logging.INFO, logger="rdc.sfm.thorough"):
        model = mapping.run(folder, MatchingOptions())
    assert read_model(model).num_reg_images() == 12
    assert "mapping 1 (started where the mapper chose): thorough model: 12 of 12" in caplog.text
    assert "mapping 2" not in caplog.text


def test_a_model_that_fails_every_remedy_stops_the_step_with_its_figures(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # a gate no model can pass: a reprojection error below zero
    mapping, folder = _mapping(tmp_path, Gate(max_reprojection_px=-1.0))
    with pytest.raises(RdcError, match="the thorough model is wrong, whatever the start") as raised:
        mapping.run(folder, MatchingOptions())
    message = str(raised.value)
    assert "started where the mapper chose: mean reprojection error" in message
    assert "mapping 1 (started where the mapper chose)" in caplog.text
