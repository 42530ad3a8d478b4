"""Steps 2 and 3 on the tiny synthetic scene, against its truth."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import av
import cv2
import numpy as np
import pandas as pd
import pycolmap
import pytest
from scipy.spatial import cKDTree

from rdc.formats.centroid import write_centroid
from rdc.formats.database import existing_images
from rdc.frames import cam_from_world_from_ned_quat, camera_centre, rotation_angle_deg
from rdc.layout import Layout
from rdc.media.sky import detect_sky_classical
from rdc.media.step import run_pictures, run_videos
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from rdc.synthetic.truth import load_truth

TOTAL_FRAMES = 60


@pytest.fixture(scope="module")
def ingested(tiny_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Layout:
    root = tmp_path_factory.mktemp("tiny_ingested")
    layout = Layout.from_folders(tiny_scene / "Input", root / "W", root / "R", root / "C")
    truth = load_truth(tiny_scene / "truth")
    write_centroid(layout.workspace.lidar / "scan_01_centroid.txt", truth.centroid)
    options = PipelineOptions(system=truth.scene["system"], total_frames=TOTAL_FRAMES)
    run_pictures(step_context("pictures", options, layout))
    run_videos(step_context("videos", options, layout))
    return layout


def _truth(tiny_scene: Path):  # type: ignore[no-untyped-def]
    return load_truth(tiny_scene / "truth")


def test_metadata_positions_and_poses_are_in_the_world_frame(
    ingested: Layout, tiny_scene: Path
) -> None:
    truth = _truth(tiny_scene)
    noise = truth.scene.get("gps_noise_m", 1.0)
    for stem in truth.video_stems:
        video = truth.video(stem)
        folder = ingested.workspace.video_folder(
            f"{video.camera.width}x{video.camera.height}", stem
        )
        table = pd.read_csv(folder.metadata)
        assert len(table) == len(video.frames)
        true_centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
        error = np.linalg.norm(table[["x", "y", "z"]].to_numpy() - true_centres, axis=1)
        quaternions = table[[f"frame_quat_{c}" for c in "wxyz"]].to_numpy()
        angle = rotation_angle_deg(
            cam_from_world_from_ned_quat(quaternions), video.cam_from_world_r
        )
        print(
            f"{stem}: centre error median {np.median(error):.2f} m, max {error.max():.2f} m; "
            f"rotation error median {np.median(angle):.2f} deg, max {angle.max():.2f} deg"
        )
        assert np.median(error) < 4 * noise + 1 and error.max() < 10 * noise + 2
        assert np.median(angle) < 3.0 and angle.max() < 6.0


def test_inspection_model_holds_the_metadata_poses(ingested: Layout, tiny_scene: Path) -> None:
    model = pycolmap.Reconstruction(str(ingested.workspace.videos))
    truth = _truth(tiny_scene)
    assert model.num_images() == sum(len(truth.video(s).frames) for s in truth.video_stems)
    for stem in truth.video_stems:
        video = truth.video(stem)
        true_centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
        for image in model.images.values():
            if f"/{stem}/" in image.name:
                frame = int(image.name[-9:-4])
                assert np.linalg.norm(image.projection_center() - true_centres[frame - 1]) < 12


def test_sampled_frames_cover_the_flights(ingested: Layout, tiny_scene: Path) -> None:
    truth = _truth(tiny_scene)
    thorough = ingested.workspace.video_frames_for_thorough_scan.read_text().splitlines()
    n_pictures = len(list(ingested.workspace.individual_pictures.rglob("*.jpg")))
    assert len(thorough) == TOTAL_FRAMES - n_pictures
    sampled, everything = [], []
    for stem in truth.video_stems:
        video = truth.video(stem)
        centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
        everything.append(centres)
        frames = [int(n[-9:-4]) for n in thorough if f"/{stem}/" in n]
        assert frames, f"no frame of {stem} sampled"
        sampled.append(centres[np.array(frames) - 1])
    distance, _ = cKDTree(np.concatenate(sampled)).query(np.concatenate(everything))
    print(f"largest distance from a truth camera to a sampled one: {distance.max():.2f} m")
    assert distance.max() < 5.0


def test_database_rows_and_cameras(ingested: Layout, tiny_scene: Path) -> None:
    truth = _truth(tiny_scene)
    ws = ingested.workspace
    images = existing_images(ws.thorough_db)
    pictures = pd.read_csv(ws.pictures_metadata)
    assert sorted(images[n][0] for n in pictures["image_path"]) == list(range(1, len(pictures) + 1))
    video_cameras = set()
    for stem in truth.video_stems:
        video = truth.video(stem)
        folder = ws.video_folder(f"{video.camera.width}x{video.camera.height}", stem)
        table = pd.read_csv(folder.metadata)
        assert [images[n] for n in table["image_path"]] == list(
            zip(table["db_id"], table["camera_id"], strict=True)
        )
        video_cameras |= set(table["camera_id"])
    assert len(video_cameras) == 1  # both videos: the same model, size and parameters
    with sqlite3.connect(ws.thorough_db) as db:
        model, width, height, params = db.execute(
            "SELECT model, width, height, params FROM cameras WHERE camera_id = ?",
            (video_cameras.pop(),),
        ).fetchone()
    spec = truth.video(truth.video_stems[0]).camera
    fx, fy, cx, cy = spec.params
    assert fx == fy  # square pixels: the metadata's PINHOLE is refined as one focal length
    np.testing.assert_allclose(np.frombuffer(params, np.float64), (fx, cx, cy))
    assert (model, width, height) == (0, spec.width, spec.height)  # 0: SIMPLE_PINHOLE
    picture_cameras = set(pictures["camera_id"])
    assert len(picture_cameras) == len(set(pictures["folder"]))


def test_no_sky_is_found_where_there_is_none(ingested: Layout, tiny_scene: Path) -> None:
    """The tiny scene's cameras look down: the masks must keep (almost) every pixel."""
    truth = _truth(tiny_scene)
    ws = ingested.workspace
    for stem in truth.video_stems:
        video = truth.video(stem)
        folder = ws.video_folder(f"{video.camera.width}x{video.camera.height}", stem)
        for frame in video.frames[::15]:
            name = (
                f"{folder.root.relative_to(ws.colmap_img_root).as_posix()}/{stem}_{frame:05d}.jpg"
            )
            mask = cv2.imread(str(ws.mask_of(name)), cv2.IMREAD_UNCHANGED)
            sky = np.isinf(video.depth(frame))
            false_sky = np.count_nonzero((mask == 0) & ~sky) / mask.size
            assert false_sky < 0.01, (name, false_sky)


def sky_scores(scene: Path) -> tuple[list[float], list[float]]:
    """Classical detector against the truth over every frame with depth: the IoU of the
    frames with at least 2 % sky, and the sky fraction found in the frames without."""
    truth = load_truth(scene / "truth")
    scores, false_sky = [], []
    for stem in truth.video_stems:
        video = truth.video(stem)
        if not video.has_depth:
            continue
        with av.open(str(scene / "Input" / video.info["path"])) as container:
            for number, frame in enumerate(container.decode(video=0), start=1):
                sky = np.isinf(video.depth(number))
                found = detect_sky_classical(frame.to_ndarray(format="rgb24"))
                if sky.mean() < 0.02:
                    false_sky.append(float(found.mean()))
                else:
                    scores.append(float((found & sky).sum() / (found | sky).sum()))
    return scores, false_sky


def test_classical_sky_detector_on_the_tiny_scene(tiny_scene: Path) -> None:
    scores, false_sky = sky_scores(tiny_scene)
    print(f"tiny: {len(scores)} frames with sky, largest false sky {max(false_sky):.4f}")
    assert max(false_sky) < 0.02
    assert not scores or np.mean(scores) >= 0.9
