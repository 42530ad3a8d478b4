"""read_model.py and extract_pictures_from_model.py, on models written with pycolmap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli import extract_pictures_from_model as pictures_cli
from rdc.cli import read_model as read_cli
from tests.sfm.video_fixtures import VideoModel

FOCAL, CX, CY = 250.0, 160.0, 120.0
POINTS = np.array([[0.5, -0.4, 6.0], [-1.0, 0.3, 8.0], [0.2, 0.9, 5.0]])
TRACKS = ((1, 2), (1, 2), (2,))
"""The images (ids) that see each point."""
OFFSETS_PX = (np.array([3.0, 4.0]), np.array([0.0, 1.0]), np.array([-6.0, 8.0]))
"""Each point's observations lie this far from its projection (errors 5, 1 and 10 px)."""
CENTRES = {1: np.array([0.0, 0.0, 0.0]), 2: np.array([1.0, 0.0, 0.0])}


def _measured_model(folder: Path, fmt: str) -> pycolmap.Reconstruction:
    """Two cameras (the second unused), images 1 and 2 (identity rotation, centres
    `CENTRES`), three points seen with known offsets."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(
            model="PINHOLE", width=320, height=240, params=[FOCAL, FOCAL, CX, CY], camera_id=1
        )
    )
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(
            model="SIMPLE_RADIAL", width=400, height=300, params=[300, 200, 150, 0.01], camera_id=2
        )
    )
    keypoints: dict[int, list[np.ndarray]] = {1: [], 2: []}
    for point, track, offset in zip(POINTS, TRACKS, OFFSETS_PX, strict=True):
        for image_id in track:
            local = point - CENTRES[image_id]
            pixel = FOCAL * local[:2] / local[2] + np.array([CX, CY])
            keypoints[image_id].append(pixel + offset)
    for image_id, centre in CENTRES.items():
        image = pycolmap.Image(
            name=f"Individual_pictures/p{image_id}.jpg",
            keypoints=np.array(keypoints[image_id]),
            camera_id=1,
            image_id=image_id,
        )
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0, 0, 1])), -centre)
        rec.add_image_with_trivial_frame(image, pose)
    used = {1: 0, 2: 0}
    for point, track in zip(POINTS, TRACKS, strict=True):
        elements = []
        for image_id in track:
            elements.append(pycolmap.TrackElement(image_id, used[image_id]))
            used[image_id] += 1
        rec.add_point3D(point, pycolmap.Track(elements))
    rec.update_point_3d_errors()
    folder.mkdir(parents=True)
    if fmt == "bin":
        rec.write_binary(folder)
    else:
        rec.write_text(folder)
    return rec


@pytest.mark.parametrize("fmt", ["bin", "txt"])
def test_read_model_prints_the_models_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str
) -> None:
    folder = tmp_path / "model"
    _measured_model(folder, fmt)
    assert read_cli.main(["--input_model", str(folder), "--max_images", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"COLMAP model {folder} ({'binary' if fmt == 'bin' else 'text'})"
    expected_error = np.mean([np.linalg.norm(o) for o in OFFSETS_PX])  # 16 / 3 px
    assert lines[1:] == [
        "cameras: 2",
        "  camera 1: PINHOLE 320x240, fx=250, fy=250, cx=160, cy=120",
        "  camera 2: SIMPLE_RADIAL 400x300, f=300, cx=200, cy=150, k=0.01",
        "images: 2, 2 registered, 5 observations",
        "3D points: 3",
        "mean track length: 1.67 images",  # (2 + 2 + 1) / 3
        "mean observations per registered image: 2.5",  # 5 / 2
        f"mean reprojection error: {expected_error:.3f} px",
        "first 2 images (by id):",
        "  image 1: Individual_pictures/p1.jpg, camera 1, centre 0.000 0.000 0.000, 2 observations",
        "  image 2: Individual_pictures/p2.jpg, camera 1, centre 1.000 0.000 0.000, 3 observations",
    ]


def test_read_model_of_a_model_without_points(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "model"
    rec = _measured_model(folder, "bin")
    rec.delete_all_points2D_and_points3D()
    bare = tmp_path / "bare"
    bare.mkdir()
    rec.write_text(bare)
    assert read_cli.main(["--input_model", str(bare), "--max_images", "5", "-q"]) == 0
    out = capsys.readouterr().out
    assert "3D points: 0\n" in out and "mean track length" not in out
    assert "image 2: Individual_pictures/p2.jpg, camera 1, centre 1.000 0.000 0.000, 0 obs" in out
    # The original's format option: accepted with or without the dot, checked against the files.
    assert read_cli.main(["--input_model", str(bare), "--input_format", ".txt"]) == 0
    assert read_cli.main(["--input_model", str(bare), "--input_format", "bin"]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert f"{bare}: the format given is bin but this model's files are .txt" in err


def test_read_model_takes_the_originals_command_line_and_writes_the_model_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "model"
    rec = _measured_model(folder, "bin")
    out = tmp_path / "as_text"
    assert read_cli.main([str(folder), ".bin", "--output_model", str(out)]) == 0
    assert "3D points: 3" in capsys.readouterr().out
    assert (out / "points3D.txt").is_file()  # the original's default output format
    again = pycolmap.Reconstruction(out)
    assert again.num_points3D() == 3 and set(again.images) == set(rec.images)
    np.testing.assert_allclose(
        again.compute_mean_reprojection_error(), rec.compute_mean_reprojection_error()
    )
    assert read_cli.main([str(folder), ".txt"]) == EXIT_USER_ERROR
    assert "the format given is .txt but this model's files are .bin" in capsys.readouterr().err
    assert read_cli.main([str(folder), "--input_model", str(folder)]) == EXIT_USER_ERROR
    assert "give the model once" in capsys.readouterr().err
    assert read_cli.main([]) == EXIT_USER_ERROR
    inside = [str(folder), "--output_model", str(folder / "copy")]
    assert read_cli.main(inside) == EXIT_USER_ERROR
    assert "is inside the input folder" in capsys.readouterr().err
    assert not (folder / "copy").exists()


def test_read_model_names_a_folder_that_is_no_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "cameras.txt").write_text("")
    assert read_cli.main(["--input_model", str(tmp_path)]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert f"{tmp_path}: no COLMAP model here" in err
    assert read_cli.main(["--input_model", str(tmp_path / "x")]) == EXIT_USER_ERROR
    assert "option --input_model: no such folder" in capsys.readouterr().err


def test_extract_pictures_keeps_the_listed_pictures(
    video_model: VideoModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    listing = tmp_path / "pictures.txt"
    listing.write_text("Individual_pictures/p2.jpg\nIndividual_pictures/p0.jpg\nnot/there.jpg\n")
    out = tmp_path / "out"
    argv = ["--input_model", str(video_model.folder), "--output_model", str(out)]
    assert pictures_cli.main([*argv, "--picture_list_path", str(listing)]) == 0
    assert "2 pictures written" in capsys.readouterr().out
    assert (out / "images.txt").is_file()  # the original's default: a text model
    final = pycolmap.Reconstruction(out)
    assert sorted(image.name for image in final.images.values()) == [
        "Individual_pictures/p0.jpg",
        "Individual_pictures/p2.jpg",
    ]
    assert set(final.cameras) == {2} and final.num_points3D() == 0
    for image_id, image in final.images.items():
        np.testing.assert_allclose(
            image.cam_from_world().matrix(),
            video_model.rec.images[image_id].cam_from_world().matrix(),
        )
    # A metadata CSV's image_path column, the original's .bin spelling.
    metadata = tmp_path / "metadata.csv"
    pd.DataFrame({"image_path": video_model.names[10:13], "x": 0.0}).to_csv(metadata, index=False)
    assert (
        pictures_cli.main([*argv, "--metadata_path", str(metadata), "--output_format", ".bin"]) == 0
    )
    final = pycolmap.Reconstruction(out)
    assert (out / "images.bin").is_file() and not (out / "images.txt").exists()
    assert sorted(image.name for image in final.images.values()) == video_model.names[10:13]
    assert set(final.cameras) == {1}


def test_extract_pictures_keeps_a_single_picture_alone(
    video_model: VideoModel, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    listing = tmp_path / "one.txt"
    listing.write_text("Individual_pictures/p1.jpg\n")
    out = tmp_path / "out"
    argv = ["--input_model", str(video_model.folder), "--output_model", str(out)]
    assert pictures_cli.main([*argv, "--picture_list_path", str(listing)]) == 0
    final = pycolmap.Reconstruction(out)
    assert [image.name for image in final.images.values()] == ["Individual_pictures/p1.jpg"]
    assert "ETH3D's GroundTruthCreator needs two" in caplog.text


def test_extract_pictures_refuses_bad_input_and_writes_nothing(
    video_model: VideoModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    listing = tmp_path / "none.txt"
    listing.write_text("Individual_pictures/x/a.jpg\n")
    out = tmp_path / "out"
    argv = ["--input_model", str(video_model.folder), "--output_model", str(out)]
    assert pictures_cli.main([*argv, "--picture_list_path", str(listing)]) == EXIT_USER_ERROR
    assert "none.txt: none of the 1 listed pictures" in capsys.readouterr().err
    empty = tmp_path / "empty.csv"
    empty.write_text("image_path\n")
    assert pictures_cli.main([*argv, "--metadata_path", str(empty)]) == EXIT_USER_ERROR
    assert "empty.csv: no image_path in this CSV" in capsys.readouterr().err
    assert not out.exists()
    inside = [
        "--input_model",
        str(video_model.folder),
        "--output_model",
        str(video_model.folder / "o"),
    ]
    assert pictures_cli.main([*inside, "--picture_list_path", str(listing)]) == EXIT_USER_ERROR
    assert "is inside the input folder" in capsys.readouterr().err
    assert pictures_cli.main(argv) == EXIT_USER_ERROR  # neither a list nor a CSV
    assert "one of the arguments --metadata_path --picture_list_path is required" in (
        capsys.readouterr().err
    )
