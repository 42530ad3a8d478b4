"""Georegistration: the RANSAC fit to GPS, refined with video orientations and shared GPS bias."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from rdc.sfm.align import georegister, refine_georegistration

WORLD_FROM_MODEL = pycolmap.Sim3d(
    3.0, pycolmap.Rotation3d(Rotation.from_euler("zyx", [40, 5, -3], degrees=True).as_matrix()),
    np.array([20.0, -10.0, 30.0]),
)  # fmt: skip


def _scene(rng: np.random.Generator) -> tuple[pycolmap.Reconstruction, dict[str, np.ndarray]]:
    """A model (its own frame) of 30 pictures and 2 videos of 20 frames; true world poses."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 480)
    )
    world_centres = {}
    for i in range(30):
        world_centres[f"Individual_pictures/p/{i:04d}.jpg"] = rng.uniform(
            [-40, -40, 40], [40, 40, 60]
        )
    for video, start in (
        ("v1", np.array([-30.0, -20.0, 15.0])),
        ("v2", np.array([10.0, 25.0, 12.0])),
    ):
        for f in range(20):
            step = np.array([1.5, 0.5, 0.2]) * f
            world_centres[f"Videos/640x480/{video}/{video}_{f + 1:05d}.jpg"] = start + step
    model_from_world = WORLD_FROM_MODEL.inverse()
    for image_id, (name, centre) in enumerate(world_centres.items(), start=1):
        world_r = Rotation.from_euler("xyz", rng.uniform(-180, 180, 3), degrees=True).as_matrix()
        cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(world_r), -world_r @ centre)
        # the same camera in the model's frame: cam_from_model = cam_from_world * world_from_model
        cam_from_model = pycolmap.Rigid3d(
            cam_from_world.rotation * model_from_world.rotation.inverse(),
            np.zeros(3),
        )
        model_centre = model_from_world * centre
        cam_from_model.translation = -(cam_from_model.rotation.matrix() @ model_centre)
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=name, camera_id=1, image_id=image_id), cam_from_model
        )
    return rec, world_centres


def _errors(rec: pycolmap.Reconstruction, centres: dict[str, np.ndarray]) -> tuple[float, float]:
    """Median centre error (m) and the rotation error (deg) of the model's frame."""
    errors = [np.linalg.norm(i.projection_center() - centres[i.name]) for i in rec.images.values()]
    names = list(centres)
    a = np.stack([rec.find_image_with_name(n).projection_center() for n in names])
    b = np.stack([centres[n] for n in names])
    u, _, vt = np.linalg.svd((b - b.mean(0)).T @ (a - a.mean(0)))
    angle = np.degrees(Rotation.from_matrix(u @ vt).magnitude())
    return float(np.median(errors)), float(angle)


def _measurements(
    rng: np.random.Generator, rec: pycolmap.Reconstruction, centres: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, str]]:
    """GPS of 1 m noise (each video with its own 1.5 m bias), orientations of 1 deg noise."""
    biases = {"v1": np.array([1.5, 1.0, 0.3]), "v2": np.array([-0.5, 1.5, -0.4])}
    references, orientations, groups = {}, {}, {}
    for name, centre in centres.items():
        references[name] = centre + rng.normal(0, 1.0 / np.sqrt(3), 3)
        if name.startswith("Videos"):
            video = name.split("/")[2]
            references[name] = references[name] + biases[video]
            groups[name] = video
            image = rec.find_image_with_name(name)
            true_r = image.cam_from_world().rotation.matrix() @ WORLD_FROM_MODEL.rotation.matrix().T
            noise = Rotation.from_rotvec(rng.normal(0, np.radians(1.0) / np.sqrt(3), 3))
            orientations[name] = true_r @ noise.as_matrix()
    return references, orientations, groups


def test_orientations_and_shared_bias_beat_a_plain_fit_of_the_positions() -> None:
    plain_errors, refined_errors = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        rec, centres = _scene(rng)
        references, orientations, groups = _measurements(rng, rec, centres)
        plain = pycolmap.Reconstruction(rec)
        assert georegister(plain, references) is not None
        refined = pycolmap.Reconstruction(rec)
        sim3 = georegister(refined, references, orientations=orientations, groups=groups)
        assert sim3 is not None
        # the Sim3 returned is the whole transform applied
        moved = pycolmap.Reconstruction(rec)
        moved.transform(sim3)
        first = next(iter(refined.images.values()))
        np.testing.assert_allclose(
            moved.images[first.image_id].projection_center(), first.projection_center(), atol=1e-6
        )
        plain_errors.append(_errors(plain, centres))
        refined_errors.append(_errors(refined, centres))
    plain_m, plain_deg = np.median(plain_errors, axis=0)
    refined_m, refined_deg = np.median(refined_errors, axis=0)
    assert refined_deg < 0.3 and refined_deg < 0.6 * plain_deg, (plain_deg, refined_deg)
    assert refined_m < 0.5 and refined_m < plain_m, (plain_m, refined_m)


def test_without_priors_the_refinement_is_the_least_squares_fit() -> None:
    rng = np.random.default_rng(7)
    rec, centres = _scene(rng)
    rec.transform(WORLD_FROM_MODEL)  # already in the world frame
    references = {n: c + rng.normal(0, 0.01, 3) for n, c in centres.items()}
    sim3 = refine_georegistration(rec, list(references), references)
    assert sim3 is not None
    assert abs(sim3.scale - 1) < 1e-3 and np.linalg.norm(sim3.translation) < 0.05
    assert refine_georegistration(rec, list(references)[:2], references) is None


def test_step_5_reads_the_full_metadata_where_full_metadata_puts_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import pandas as pd

    from rdc.formats.colmap_model import read_model, write_model
    from rdc.frames import ned_quat_from_cam_from_world
    from rdc.layout import Layout
    from rdc.media.metadata import QUATERNION_COLUMNS
    from rdc.options import PipelineOptions
    from rdc.pipelines import step_context
    from rdc.sfm.step import run_georegistration

    rng = np.random.default_rng(0)
    rec, centres = _scene(rng)
    references, orientations, groups = _measurements(rng, rec, centres)
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    workspace = layout.workspace
    write_model(rec, workspace.thorough / "0")
    workspace.georef_txt.parent.mkdir(parents=True, exist_ok=True)
    workspace.georef_txt.write_text(
        "".join(f"{n} {x} {y} {z}\n" for n, (x, y, z) in references.items())
    )
    rows = [
        [name, groups[name], 1, *ned_quat_from_cam_from_world(r)]
        for name, r in orientations.items()
    ]
    custom = tmp_path / "elsewhere" / "all_metadata.csv"
    custom.parent.mkdir()
    columns = ["image_path", "video", "location_valid", *QUATERNION_COLUMNS]
    pd.DataFrame(rows, columns=columns).to_csv(custom, index=False)

    caplog.set_level(logging.INFO, logger="rdc.sfm.align")
    custom_layout = Layout.from_folders(
        tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c", full_metadata=custom
    )
    run_georegistration(step_context("georegistration", PipelineOptions(), custom_layout))
    assert "rotation from 40 orientations" in caplog.text  # the custom file's priors
    with_priors = _errors(read_model(workspace.georef), centres)
    caplog.clear()
    run_georegistration(
        step_context("georegistration", PipelineOptions(), layout)
    )  # the default path: nothing there
    assert "orientations" not in caplog.text
    without = _errors(read_model(workspace.georef), centres)
    assert with_priors[1] < without[1]  # the orientations fix the rotation better
