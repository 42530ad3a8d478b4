"""`picture_localization.py`: new pictures added to a finished workspace, scored on the truth."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli.picture_localization import main
from rdc.layout import Layout
from rdc.logs import reset_logging
from rdc.media.step import run_pictures
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from tests.conftest import TINY_HELD_BACK_PICTURES, PartialWorkspace
from tests.media.helpers import write_jpeg

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _logging_reset() -> Iterator[None]:
    yield
    reset_logging()  # main() set it up in this process


def _folders(tmp_path: Path) -> list[str]:
    return [
        "--input_folder", str(tmp_path / "in"), "--workspace", str(tmp_path / "ws"),
        "--raw_output_folder", str(tmp_path / "raw"),
        "--converted_output_folder", str(tmp_path / "conv"),
    ]  # fmt: skip


def _finished_looking_workspace(tmp_path: Path) -> Layout:
    """A workspace with every file a finished run leaves (empty stand-ins), and the pictures
    of the input all in its database."""
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "raw", tmp_path / "c")
    write_jpeg(layout.input.pictures / "drone/grid/01.jpg", (80, 60))
    run_pictures(step_context("pictures", PipelineOptions(), layout))
    ws = layout.workspace
    for model in (ws.georef, ws.georef_full):
        model.mkdir(parents=True)
        for name in ("cameras.bin", "images.bin"):
            (model / name).touch()
    ws.lidar.mkdir()
    for path in (ws.matrix_thorough, ws.aligned_mlp, ws.occlusion_mesh, ws.splats):
        path.touch()
    return layout


def test_show_steps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "in").mkdir()  # --input_folder must exist
    assert main(["--show_steps", *_folders(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "1) New pictures preparation" in out and "5) Conversion" in out
    assert list(tmp_path.iterdir()) == [tmp_path / "in"]


@pytest.mark.parametrize(
    ("missing", "message"),
    [
        ("ws", "the workspace does not exist"),
        ("ws/Thorough/georef_full", "no full georeferenced model"),
        ("ws/matrix_thorough.txt", "no lidar registration matrix"),
        ("ws/aligned.mlp", "no aligned lidar project"),
        ("ws/Lidar/occlusion_mesh.ply", "no occlusion mesh"),
    ],
)
def test_an_unfinished_workspace_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], missing: str, message: str
) -> None:
    layout = _finished_looking_workspace(tmp_path)
    write_jpeg(layout.input.pictures / "drone/grid/02.jpg", (80, 60))  # a new picture
    path = tmp_path / missing
    shutil.rmtree(path) if path.is_dir() else path.unlink()
    assert main(_folders(tmp_path)) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert message in err and str(path) in err and "Fix:" in err
    assert not (tmp_path / "raw").exists() and not (tmp_path / "conv").exists()
    assert not (layout.workspace.colmap_img_root / "Individual_pictures/drone/grid/02.jpg").exists()


def test_splats_are_needed_with_splats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _finished_looking_workspace(tmp_path).workspace.splats.unlink()
    assert main([*_folders(tmp_path), "--splats"]) == EXIT_USER_ERROR
    assert "no splats (--splats" in capsys.readouterr().err


def test_without_new_pictures_nothing_is_done(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    layout = _finished_looking_workspace(tmp_path)
    before = sorted((p, p.stat().st_mtime_ns) for p in layout.workspace.root.rglob("*"))
    assert main(_folders(tmp_path)) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert "no new pictures: the 1 pictures of the input are all in the workspace" in err
    assert sorted((p, p.stat().st_mtime_ns) for p in layout.workspace.root.rglob("*")) == before


# --------------------------------------------------------------------------- on the tiny scene

NEW_FOLDER = {"survey/grid": "survey/grid", "survey/orbit": "survey/orbit_extra"}
"""Where the held-back pictures come back: into their folder (its camera), or a new folder
(a new camera)."""


def _true_depth(truth_dir: Path, picture: str, downscale: int) -> np.ndarray:
    """The true z-depth of a picture of the scene (its true camera and pose), downscaled."""
    from rdc.frames import camera_centre
    from rdc.synthetic.dataset_from_truth import block_min
    from rdc.synthetic.render import RayCaster
    from rdc.synthetic.truth import load_truth, read_mesh_ply

    truth = load_truth(truth_dir)
    names, rotations, translations = truth.pictures()
    i = names.index(picture)
    camera = truth.picture_camera(str(Path(picture).parent))
    caster = RayCaster(read_mesh_ply(truth_dir / "mesh.ply"))
    rays = camera.pixel_rays().astype(np.float32)
    _, depth = caster.cast(
        camera_centre(rotations[i], translations[i]), rays @ rotations[i].astype(np.float32)
    )
    return block_min(depth.reshape(camera.height, camera.width), downscale)


def _model_picture_centre_errors(
    rec: Any, matrix: np.ndarray, names: list[str], rotations: np.ndarray, translations: np.ndarray
) -> list[float]:
    """How far (m) the model's own pictures are from the truth, through `matrix`."""
    from rdc.formats.colmap_model import images_by_name
    from rdc.frames import camera_centre

    prefix = "Individual_pictures/"
    errors = []
    for name, image_id in images_by_name(rec).items():
        picture = name.removeprefix(prefix)
        if name.startswith(prefix) and picture in names:
            i = names.index(picture)
            centre = matrix[:3, :3] @ rec.images[image_id].projection_center() + matrix[:3, 3]
            true = camera_centre(rotations[i], translations[i])
            errors.append(float(np.linalg.norm(centre - true)))
    return errors


@pytest.mark.slow
def test_held_back_pictures_are_added_with_their_ground_truth(
    tiny_scene: Path, tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    """On the shared workspace (conftest: the main pipeline, splats made, without
    flight_02 and the 4 pictures of `TINY_HELD_BACK_PICTURES`), copied."""
    from rdc.formats.colmap_model import images_by_name, read_model
    from rdc.frames import camera_centre
    from rdc.options import default_of
    from rdc.synthetic.truth import load_truth

    partial = tiny_partial_workspace.copy(tmp_path)
    given, held = partial.input, partial.held / "Pictures"
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    main_s = tiny_partial_workspace.seconds
    ws = Layout.from_folders(given, tmp_path / "ws", tmp_path / "raw", tmp_path / "conv")
    workspace = ws.workspace
    before = read_model(workspace.georef_full)
    before_poses = {
        image.name: image.cam_from_world().matrix()
        for image in before.images.values()
        if image.has_pose
    }

    new: dict[str, str] = {}  # image name in the workspace -> picture in the truth
    for folder, names in TINY_HELD_BACK_PICTURES.items():
        (given / "Pictures" / NEW_FOLDER[folder]).mkdir(exist_ok=True)
        for name in names:
            (held / folder / name).rename(given / "Pictures" / NEW_FOLDER[folder] / name)
            new[f"Individual_pictures/{NEW_FOLDER[folder]}/{name}"] = f"{folder}/{name}"
    command = [
        sys.executable, str(PROJECT_ROOT / "picture_localization.py"), *_folders(tmp_path),
        # every new picture against every image: the added pictures' test is about
        # registration and ground truth, not retrieval (auto, the default: tested by the demo)
        "--match_method", "exhaustive", "--log", str(tmp_path / "pictures.log"),
    ]  # fmt: skip
    started = time.monotonic()
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    pictures_s = time.monotonic() - started
    assert result.returncode == 0, result.stderr[-3000:]
    assert "individual_pictures/grid: 2 of 2 frames with ground truth" in result.stdout
    assert "individual_pictures/orbit_extra: 2 of 2 frames with ground truth" in result.stdout
    assert workspace.new_pictures_list.read_text().split() == sorted(new)

    # Registered, and the model's frame did not move.
    after = read_model(workspace.georef_full)
    by_name = images_by_name(after)
    assert all(after.images[by_name[name]].has_pose for name in new)
    for name, pose in before_poses.items():
        np.testing.assert_allclose(after.images[by_name[name]].cam_from_world().matrix(), pose)
    assert np.loadtxt(workspace.matrix_thorough).shape == (4, 4)

    # Their depth, in the raw output and the dataset, against the truth.
    truth = load_truth(tiny_scene / "truth")
    names, rotations, translations = truth.pictures()
    matrix = np.loadtxt(workspace.matrix_thorough)  # reconstruction -> lidar (= truth world)
    errors, centre_errors = [], []
    for name, picture in new.items():
        folder = Path(name).parent.name
        assert (ws.raw.video_depth(folder) / f"{Path(name).name}.gz").is_file()
        depth = np.load(ws.converted.pictures_dataset(folder) / f"{Path(name).stem}.npy")
        true = _true_depth(tiny_scene / "truth", picture, default_of("downscale"))
        assert depth.shape == true.shape
        both = np.isfinite(depth) & np.isfinite(true)
        assert both.sum() > 0.3 * depth.size
        errors.append(np.abs(depth[both] - true[both]) / true[both])
        i = names.index(picture)
        centre = matrix[:3, :3] @ after.images[by_name[name]].projection_center() + matrix[:3, 3]
        centre_errors.append(np.linalg.norm(centre - camera_centre(rotations[i], translations[i])))
    pooled = np.concatenate(errors)
    own = _model_picture_centre_errors(before, matrix, names, rotations, translations)
    print(
        f"main pipeline {main_s:.0f} s, picture_localization {pictures_s:.0f} s; "
        f"{len(new)} pictures registered, median |rel| {np.median(pooled):.4f}, "
        f"outliers {(pooled > 0.05).mean():.3f}, centre errors {np.round(centre_errors, 3)} m; "
        f"the model's own {len(own)} pictures: median {np.median(own):.3f} m, largest "
        f"{max(own):.3f} m"
    )
    assert np.median(pooled) < 0.02
    assert (pooled > 0.05).mean() < 0.05
    # A new picture is placed as well as the model's own pictures are. Measured on one
    # fixture, six runs (2026-12-25): new pictures 0.02-0.16 m, the model's own at most
    # 0.12 m (1.3 times). When the final adjustment refined the new camera's focal length
    # too (the original's way, `--refine_new_focal_lengths`), its two pictures moved
    # 0.29-0.36 m along their lines of sight (0.48-0.54 m in one run of 2026-12-17), its fx
    # and fy drifting 0.7 and 1.6 % from the truth: 2.9 times.
    assert max(centre_errors) < 2.0 * max(own)

    # A resumed run has nothing left to do; once added, the pictures are not new any more.
    resumed = subprocess.run([*command, "--resume_work"], env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert resumed.stdout.count("already done") == 5
    again = subprocess.run(command, env=env, capture_output=True, text=True)
    assert again.returncode == EXIT_USER_ERROR and "no new pictures" in again.stderr
