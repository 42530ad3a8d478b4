"""extract_video_from_model.py, filter_colmap_model.py and resize_colmap_cameras.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli import extract_video_from_model as extract_cli
from rdc.cli import filter_colmap_model as filter_cli
from rdc.cli import resize_colmap_cameras as resize_cli
from rdc.formats.colmap_model import images_by_name
from rdc.sfm.cameras import rescale_cameras
from tests.sfm.video_fixtures import VideoModel


def test_extract_keeps_only_the_videos_frames(video_model: VideoModel, tmp_path: Path) -> None:
    out = tmp_path / "final"
    code = extract_cli.main(
        ["--input_model", str(video_model.folder), "--output_model", str(out),
         "--metadata_path", str(video_model.metadata_path), "--output_format", "bin"]
    )  # fmt: skip
    assert code == 0
    final = pycolmap.Reconstruction(out)
    names = {image.name for image in final.images.values()}
    assert names == set(video_model.names) - {video_model.names[i] for i in (0, 1, 40, 41, 42, 119)}
    assert final.num_points3D() == 0
    assert set(final.cameras) == {1}
    for image_id, image in final.images.items():
        source = video_model.rec.images[image_id]
        assert image.name == source.name
        np.testing.assert_allclose(
            image.cam_from_world().matrix(), source.cam_from_world().matrix()
        )


def test_filter_interpolates_gaps_and_lists_them(video_model: VideoModel, tmp_path: Path) -> None:
    images_txt = video_model.folder / "images.txt"
    output = tmp_path / "filtered" / "images.txt"
    listing = tmp_path / "interpolated.txt"
    code = filter_cli.main(
        ["--input_images_colmap", str(images_txt), "--output_images_colmap", str(output),
         "--metadata", str(video_model.metadata_path), "--interpolated_frames_list", str(listing),
         "--visualize"]
    )  # fmt: skip
    assert code == 0
    interpolated = listing.read_text().split()
    assert interpolated == [video_model.names[i] for i in (40, 41, 42)]
    assert output.with_suffix(".png").stat().st_size > 0
    # The images file reads back with the model's cameras.
    model = tmp_path / "check"
    model.mkdir()
    (model / "images.txt").write_text(output.read_text())
    (model / "cameras.txt").write_text((video_model.folder / "cameras.txt").read_text())
    (model / "points3D.txt").write_text("")
    rec = pycolmap.Reconstruction(model)
    by_name = images_by_name(rec)
    assert video_model.names[0] not in by_name and video_model.names[119] not in by_name
    image = rec.images[by_name[video_model.names[41]]]
    assert image.image_id == 141 and image.camera_id == 1  # ids reserved in the metadata
    assert np.linalg.norm(image.projection_center() - video_model.centres[41]) < 0.01


def test_filter_refuses_a_bad_output_name(video_model: VideoModel, tmp_path: Path) -> None:
    code = filter_cli.main(
        ["--input_images_colmap", str(video_model.folder / "images.txt"),
         "--output_images_colmap", str(tmp_path / "images.json"),
         "--metadata", str(video_model.metadata_path),
         "--interpolated_frames_list", str(tmp_path / "i.txt")]
    )  # fmt: skip
    assert code == EXIT_USER_ERROR
    assert not (tmp_path / "i.txt").exists()


def test_metadata_without_times_is_refused(
    video_model: VideoModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    pd.read_csv(video_model.metadata_path).drop(columns=["time"]).to_csv(bad, index=False)
    code = extract_cli.main(
        ["--input_model", str(video_model.folder), "--output_model", str(tmp_path / "out"),
         "--metadata_path", str(bad)]
    )  # fmt: skip
    assert code == EXIT_USER_ERROR
    assert "bad.csv: missing column 'time'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_missing_model_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = extract_cli.main(
        ["--input_model", str(tmp_path / "none"), "--output_model", str(tmp_path / "out"),
         "--metadata_path", str(tmp_path / "m.csv")]
    )  # fmt: skip
    assert code == EXIT_USER_ERROR
    assert "option --input_model: no such folder" in capsys.readouterr().err


MODEL_PARAMS = {
    "SIMPLE_PINHOLE": [300, 160, 120],
    "PINHOLE": [300, 310, 160, 120],
    "SIMPLE_RADIAL": [300, 160, 120, 0.05],
    "RADIAL": [300, 160, 120, 0.05, -0.01],
    "OPENCV": [300, 310, 160, 120, 0.05, -0.01, 0.001, 0.002],
    "OPENCV_FISHEYE": [300, 310, 160, 120, 0.05, -0.01, 0.001, 0.002],
    "FULL_OPENCV": [300, 310, 160, 120, 0.05, -0.01, 0.001, 0.002, 0.01, 0.0, 0.0, 0.0],
    "FOV": [300, 310, 160, 120, 0.9],
    "SIMPLE_RADIAL_FISHEYE": [300, 160, 120, 0.05],
    "RADIAL_FISHEYE": [300, 160, 120, 0.05, -0.01],
    "THIN_PRISM_FISHEYE": [300, 310, 160, 120, 0.05, -0.01, 0.001, 0.002, 0.0, 0.0, 0.001, 0.0],
}


@pytest.mark.parametrize("model", sorted(MODEL_PARAMS))
def test_rescaled_cameras_project_points_to_scaled_pixels(model: str) -> None:
    rec = pycolmap.Reconstruction()
    camera = pycolmap.Camera(
        model=model, width=320, height=240, params=MODEL_PARAMS[model], camera_id=1
    )
    rec.add_camera_with_trivial_rig(camera)
    points = np.array([[0.1, -0.05, 1.0], [-0.3, 0.2, 2.0], [0.0, 0.0, 5.0]])
    before = camera.img_from_cam(points)
    rescale_cameras(rec, new_width=416)
    after = rec.cameras[1].img_from_cam(points)
    assert (rec.cameras[1].width, rec.cameras[1].height) == (416, 312)
    np.testing.assert_allclose(after, before * 1.3, rtol=1e-9, atol=1e-9)


def test_resize_cli_on_a_cameras_file(video_model: VideoModel, tmp_path: Path) -> None:
    output = tmp_path / "cameras.bin"
    code = resize_cli.main(
        ["--input_cameras_colmap", str(video_model.folder / "cameras.txt"),
         "--output_cameras_colmap", str(output), "--rescale", "0.5"]
    )  # fmt: skip
    assert code == 0
    check = tmp_path / "check"
    check.mkdir()
    (check / "cameras.bin").write_bytes(output.read_bytes())
    for name in ("images", "points3D"):
        (check / f"{name}.bin").write_bytes(b"\0" * 8)
    cameras = pycolmap.Reconstruction(check).cameras
    assert (cameras[1].width, cameras[1].height) == (160, 120)
    np.testing.assert_allclose(cameras[1].params, [125.0, 125.0, 80.0, 60.0])


def test_resize_cli_takes_the_originals_short_flags(
    video_model: VideoModel, tmp_path: Path
) -> None:
    output = tmp_path / "cameras.txt"
    code = resize_cli.main(
        ["-i", str(video_model.folder / "cameras.txt"), "-o", str(output), "-w", "160"]
    )
    assert code == 0
    assert output.read_text().split("\n")[-2].split()[2:4] == ["160", "120"]
    short = tmp_path / "half.txt"
    code = resize_cli.main(["-i", str(output), "-o", str(short), "-r", "0.5"])
    assert code == 0
    assert short.read_text().split("\n")[-2].split()[2:4] == ["80", "60"]


def test_filter_takes_the_originals_metadata_path(video_model: VideoModel, tmp_path: Path) -> None:
    listing = tmp_path / "interpolated.txt"
    code = filter_cli.main(
        ["--input_images_colmap", str(video_model.folder / "images.txt"),
         "--output_images_colmap", str(tmp_path / "images.txt"),
         "--metadata_path", str(video_model.metadata_path),
         "--interpolated_frames_list", str(listing)]
    )  # fmt: skip
    assert code == 0
    assert listing.read_text().split() == [video_model.names[i] for i in (40, 41, 42)]


def test_filter_names_a_missing_metadata_path(
    video_model: VideoModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = filter_cli.main(
        ["--input_images_colmap", str(video_model.folder / "images.txt"),
         "--output_images_colmap", str(tmp_path / "images.txt"),
         "--metadata_path", str(tmp_path / "none.csv"),
         "--interpolated_frames_list", str(tmp_path / "i.txt")]
    )  # fmt: skip
    assert code == EXIT_USER_ERROR
    assert "none.csv" in capsys.readouterr().err
    assert not (tmp_path / "images.txt").exists()


def test_extract_keeps_only_the_listed_pictures(video_model: VideoModel, tmp_path: Path) -> None:
    listing = tmp_path / "pictures.txt"
    wanted = [video_model.names[i] for i in (5, 6, 41, 80)]  # 41 is not localized
    listing.write_text("".join(f"{n}\n" for n in [*wanted, "Videos/none/absent.jpg"]))
    out = tmp_path / "final"
    code = extract_cli.main(
        ["--input_model", str(video_model.folder), "--output_model", str(out),
         "--picture_list_path", str(listing), "--output_format", "bin"]
    )  # fmt: skip
    assert code == 0
    final = pycolmap.Reconstruction(out)
    names = {image.name for image in final.images.values()}
    assert names == {video_model.names[i] for i in (5, 6, 80)}
    assert final.num_points3D() == 0


def test_extract_refuses_a_picture_list_the_model_does_not_hold(
    video_model: VideoModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    listing = tmp_path / "pictures.txt"
    listing.write_text("Individual_pictures/x/a.jpg\n")
    argv = ["--input_model", str(video_model.folder), "--output_model", str(tmp_path / "out")]
    assert extract_cli.main([*argv, "--picture_list_path", str(listing)]) == EXIT_USER_ERROR
    assert "pictures.txt: none of the 1 listed pictures" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    both = ["--picture_list_path", str(listing), "--metadata_path", str(video_model.metadata_path)]
    assert extract_cli.main([*argv, *both]) == EXIT_USER_ERROR
    assert "not allowed with" in capsys.readouterr().err
