"""Video cameras through step 4: a telemetry focal length is a prior the bundle adjustments
refine, a calibration is held and checked, and the change is recorded and gated."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.formats.colmap_model import read_model
from rdc.layout import Layout, Workspace
from rdc.options import PipelineOptions
from rdc.pipelines.driver import summary
from rdc.sfm.backend import MatchingOptions
from rdc.sfm.pycolmap_backend import PycolmapBackend
from rdc.sfm.thorough import ThoroughMapping, record_video_cameras
from rdc.sfm.video_cameras import (
    CameraChange,
    VideoCamera,
    check_changes,
    read_changes,
    video_cameras,
)
from rdc.step_options import ThoroughStepOptions

TRUE_FOCAL = 800.0
FRAMES = 15


def _workspace(tmp_path: Path, prior_focal: float, origin: str) -> tuple[Layout, list[str]]:
    """A thorough database of one video's frames (pycolmap's synthetic dataset: exact
    matches of a PINHOLE camera of focal `TRUE_FOCAL`) whose camera starts at
    `prior_focal`, from `origin`, and its video's step 3 files."""
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    workspace = layout.workspace
    workspace.thorough_db.parent.mkdir(parents=True)
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_frames_per_rig=FRAMES, num_points3D=400, prior_position=True
    )
    options.camera_model_id = pycolmap.CameraModelId.PINHOLE
    options.camera_params = [TRUE_FOCAL, TRUE_FOCAL, 512.0, 384.0]
    options.camera_has_prior_focal_length = True
    with pycolmap.Database.open(workspace.thorough_db) as db:
        pycolmap.synthesize_dataset(options, db)
        camera = db.read_all_cameras()[0]
        camera.params = [prior_focal, prior_focal, 512.0, 384.0]
        db.update_camera(camera)
        for image in db.read_all_images():
            image.name = f"Videos/1024x768/v/{image.name}"
            db.update_image(image)
        names = sorted(image.name for image in db.read_all_images())
    folder = workspace.videos / "1024x768" / "v"
    folder.mkdir(parents=True)
    (folder / "video.json").write_text(json.dumps({"stem": "v", "intrinsics": origin}))
    (folder / "metadata.csv").write_text("camera_id\n" + "1\n" * FRAMES)
    return layout, names


def _step4(workspace: Workspace, names: list[str]) -> tuple[ThoroughMapping, list[CameraChange]]:
    options = ThoroughStepOptions.of(PipelineOptions())
    backend = PycolmapBackend()
    mapping = ThoroughMapping(workspace, options, backend, names)
    workspace.thorough.mkdir()
    best = mapping.run(workspace.thorough, MatchingOptions())
    return mapping, record_video_cameras(workspace, backend, best, options)


@pytest.mark.parametrize("error", [0.05, -0.10])
def test_a_telemetry_focal_off_is_refined_to_the_truth(tmp_path: Path, error: float) -> None:
    layout, names = _workspace(tmp_path, TRUE_FOCAL * (1 + error), "telemetry")
    mapping, changes = _step4(layout.workspace, names)
    assert mapping.constant == frozenset()
    (change,) = changes
    assert change.refined_focal == pytest.approx(TRUE_FOCAL, rel=0.005)
    assert change.focal_change == pytest.approx(1 / (1 + error) - 1, abs=0.005)
    assert not change.held and change.frames == FRAMES
    model = read_model(layout.workspace.thorough_model(0))
    assert model.cameras[1].params[0] == pytest.approx(change.refined[0])
    (recorded,) = read_changes(layout.workspace.video_cameras)
    assert recorded == change
    line = summary([], 1.0, layout)
    assert (
        f"video camera 1 (telemetry, 1024x768/v): focal {TRUE_FOCAL * (1 + error):.1f} px" in line
    )
    assert "refined to 80" in line or "refined to 79" in line


def test_a_calibration_is_held_and_its_disagreement_reported(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    layout, names = _workspace(tmp_path, TRUE_FOCAL * 1.05, "calibration")
    mapping, changes = _step4(layout.workspace, names)
    assert mapping.constant == frozenset({1})
    model = read_model(layout.workspace.thorough_model(0))
    assert model.cameras[1].params[0] == TRUE_FOCAL * 1.05  # held
    (change,) = changes
    assert change.held and change.refined_focal == pytest.approx(TRUE_FOCAL, rel=0.005)
    with caplog.at_level(logging.WARNING, logger="rdc.sfm.video_cameras"):
        check_changes(changes, 0.15, True, layout.workspace.video_cameras)  # never stops
    assert "more than 2 % from the calibration, which is kept" in caplog.text


def _change(origin: str, refined: float) -> CameraChange:
    camera = VideoCamera(3, origin, ("640x360/dji",))
    return CameraChange(camera, "PINHOLE", (500, 500, 320, 180), (refined, refined, 320, 180), 9)


def test_the_gate_stops_or_warns_on_a_telemetry_focal_that_moved_too_far(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    where = tmp_path / "video_cameras.json"
    check_changes([_change("telemetry", 560.0)], 0.15, True, where)  # 12 %: passes
    with pytest.raises(RdcError, match=r"changed by more than 15 %.*\+20\.00 %") as stopped:
        check_changes([_change("telemetry", 600.0)], 0.15, True, where)
    assert "--focal_gate warn" in str(stopped.value) and "calibration.txt" in str(stopped.value)
    with caplog.at_level(logging.WARNING, logger="rdc.sfm.video_cameras"):
        check_changes([_change("telemetry", 600.0)], 0.15, False, where)
    assert "changed by more than 15 %" in caplog.text


def test_the_origins_of_a_workspace_written_before_they_were_recorded(tmp_path: Path) -> None:
    for stem, info, camera in [
        ("a", {"kind": "srt", "known_intrinsics": True}, 4),
        ("b", {"kind": "generic", "known_intrinsics": True}, 5),
        ("c", {"kind": "csv", "intrinsics": "calibration"}, 6),
    ]:
        folder = tmp_path / "640x360" / stem
        folder.mkdir(parents=True)
        (folder / "video.json").write_text(json.dumps(info))
        (folder / "metadata.csv").write_text(f"camera_id,frame\n{camera},1\n{camera},2\n")
    found = video_cameras(tmp_path)
    assert {i: c.origin for i, c in found.items()} == {4: "telemetry", 5: "guess", 6: "calibration"}
    assert found[6].videos == ("640x360/c",)
