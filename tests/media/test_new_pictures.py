"""`picture_localization.py`'s step 1: new pictures into a workspace that has pictures already."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rdc.errors import RdcError
from rdc.formats.centroid import write_centroid
from rdc.formats.database import existing_images
from rdc.layout import Layout
from rdc.media import new_pictures
from rdc.media.step import run_pictures
from rdc.options import PipelineOptions
from rdc.pipelines import PICTURE_LOCALIZATION_STEPS, PIPELINE_STEPS, step_context, step_named
from rdc.sfm.step import run_new_pictures
from rdc.steps import Context, Marker, StepRunner
from tests.media.helpers import write_jpeg

CENTROID = np.array([651_000.0, 6_862_000.0, 30.0])
GPS = (48.8566, 2.3522, 60.0)


def _workspace(tmp_path: Path) -> Context:
    """A workspace after step 2, with the pictures of `drone/grid` (one camera)."""
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    options = PipelineOptions(system="epsg:2154")
    write_centroid(layout.workspace.lidar / "scan_centroid.txt", CENTROID)
    for i in (1, 2):
        write_jpeg(layout.input.pictures / f"drone/grid/0{i}.jpg", (80, 60), gps=GPS, seed=i)
    run_pictures(step_context("pictures", options, layout))
    return step_context(PICTURE_LOCALIZATION_STEPS[0], options, layout)


def _state(ctx: Context) -> dict[str, bytes]:
    ws = ctx.layout.workspace
    files = [ws.thorough_db, ws.georef_txt, ws.pictures_metadata, ws.new_pictures_list]
    return {p.name: p.read_bytes() for p in files if p.is_file()}


def test_new_pictures_join_their_folders_camera_or_get_their_own(tmp_path: Path) -> None:
    ctx = _workspace(tmp_path)
    ws, pictures = ctx.layout.workspace, ctx.layout.input.pictures
    before = existing_images(ws.thorough_db)
    write_jpeg(pictures / "drone/grid/03.jpg", (80, 60), gps=GPS, seed=3)
    write_jpeg(pictures / "drone/orbit/01.jpg", (64, 48), seed=4)

    outputs = run_new_pictures(ctx)

    added = ["Individual_pictures/drone/grid/03.jpg", "Individual_pictures/drone/orbit/01.jpg"]
    assert ws.new_pictures_list in outputs
    assert ws.new_pictures_list.read_text().split() == added
    images = existing_images(ws.thorough_db)
    assert set(images) == set(before) | set(added)
    grid_camera = before["Individual_pictures/drone/grid/01.jpg"][1]
    assert images[added[0]][1] == grid_camera
    assert images[added[1]][1] not in {camera for _, camera in before.values()}
    assert min(images[n][0] for n in added) > max(i for i, _ in before.values())
    with sqlite3.connect(ws.thorough_db) as db:
        sizes = dict(
            ((c, (w, h)) for c, w, h in db.execute("SELECT camera_id, width, height FROM cameras"))
        )
    assert sizes[images[added[1]][1]] == (64, 48)
    assert all((ws.colmap_img_root / n).is_file() and ws.mask_of(n).is_file() for n in added)
    assert [line.split()[0] for line in ws.georef_txt.read_text().splitlines()] == [
        "Individual_pictures/drone/grid/01.jpg",
        "Individual_pictures/drone/grid/02.jpg",
        added[0],
    ]
    table = pd.read_csv(ws.pictures_metadata)
    assert table["image_path"].tolist()[-2:] == added
    assert table["db_id"].tolist()[-2:] == [images[n][0] for n in added]
    assert not list(ws.root.glob(".new_pictures_*")) and not list(ws.root.glob(".*.tmp"))

    # Run again: nothing new, nothing touched.
    state = _state(ctx)
    with pytest.raises(RdcError, match="no new pictures") as error:
        run_new_pictures(ctx)
    assert "--begin_step 2" in str(error.value)
    assert _state(ctx) == state


def test_a_new_picture_of_another_size_in_a_known_folder_is_refused(tmp_path: Path) -> None:
    ctx = _workspace(tmp_path)
    state = _state(ctx)
    write_jpeg(ctx.layout.input.pictures / "drone/grid/03.jpg", (64, 48), seed=3)
    with pytest.raises(RdcError, match=r"grid/03\.jpg: this new picture is 64x48 .* 80x60"):
        run_new_pictures(ctx)
    ws = ctx.layout.workspace
    assert _state(ctx) == state
    assert not (ws.colmap_img_root / "Individual_pictures/drone/grid/03.jpg").exists()
    assert not list(ws.root.glob(".new_pictures_*"))


def test_the_main_runs_system_is_read_from_its_marker(tmp_path: Path) -> None:
    ctx = _workspace(tmp_path)
    ws = ctx.layout.workspace
    assert new_pictures.workspace_system(ws) == "epsg:2154"  # the default, with a warning
    marker = StepRunner(PIPELINE_STEPS, ws.state).marker_path(step_named("pictures"))
    marker.parent.mkdir(parents=True)
    record = Marker(
        step=2,
        key="pictures",
        options={"system": "epsg:32631"},
        inputs="",
        upstream="",
        outputs=[],
        started=0.0,
        duration_s=0.0,
    )
    marker.write_text(record.dumps())
    assert new_pictures.workspace_system(ws) == "epsg:32631"
