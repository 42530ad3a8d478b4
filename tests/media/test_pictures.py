"""Step 2: pictures copied with their tree, RAW developed, EXIF GPS into georef.txt,
one camera per leaf folder, the database rows."""

from __future__ import annotations

import logging
import sqlite3
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pyproj
import pytest
from PIL import Image

from rdc.errors import RdcError
from rdc.formats.centroid import write_centroid
from rdc.formats.database import existing_images
from rdc.layout import Layout
from rdc.media.step import run_pictures
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from rdc.steps import Context
from rdc.synthetic.dng import DngTags, write_dng
from tests.media.helpers import scene_picture, write_jpeg

CENTROID = np.array([651_000.0, 6_862_000.0, 30.0])


def _context(tmp_path: Path, **options: object) -> Context:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    options = PipelineOptions(system="epsg:2154", **options)  # type: ignore[arg-type]
    return step_context("pictures", options, layout)


def _lambert(lat: float, lon: float) -> tuple[float, float]:
    transformer = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2154", always_xy=True)
    x, y = transformer.transform(lon, lat)
    return float(x), float(y)


def test_pictures_step(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    write_centroid(ctx.layout.workspace.lidar / "scan_centroid.txt", CENTROID)
    write_jpeg(pictures / "drone/grid/01.jpg", (80, 60), gps=(48.8566, 2.3522, 60.0), focal_35mm=24)
    write_jpeg(pictures / "drone/grid/02.jpg", (80, 60), gps=(48.8567, 2.3523, 61.0), focal_35mm=24)
    write_jpeg(pictures / "drone/orbit/01.jpg", (64, 48))
    broken = write_jpeg(pictures / "phone/03.jpg", (64, 48), gps=(48.0, 2.0, 1.0))
    data = bytearray(broken.read_bytes())
    start = data.index(b"Exif\x00\x00")
    data[start + 6 : start + 8] = b"XX"
    broken.write_bytes(bytes(data))
    (pictures / "notes.txt").write_text("not a picture")

    with caplog.at_level(logging.WARNING):
        outputs = run_pictures(ctx)
    ws = ctx.layout.workspace
    assert ws.thorough_db in outputs
    assert "1 picture(s) with unreadable EXIF" in caplog.text and "phone/03.jpg" in caplog.text
    copied = sorted(p.relative_to(ws.individual_pictures).as_posix() for p in
                    ws.individual_pictures.rglob("*.jpg"))  # fmt: skip
    assert copied == [
        "drone/grid/01.jpg",
        "drone/grid/02.jpg",
        "drone/orbit/01.jpg",
        "phone/03.jpg",
    ]
    assert (ws.individual_pictures / "drone/grid/01.jpg").read_bytes() == (
        pictures / "drone/grid/01.jpg"
    ).read_bytes()

    georef = ws.georef_txt.read_text().splitlines()
    assert len(georef) == 2
    name, *xyz = georef[0].split()
    assert name == "Individual_pictures/drone/grid/01.jpg"
    x, y = _lambert(48.8566, 2.3522)
    np.testing.assert_allclose(
        [float(v) for v in xyz], np.array([x, y, 60.0]) - CENTROID, atol=1e-5
    )

    images = existing_images(ws.thorough_db)
    assert len(images) == 4
    grid = {images[f"Individual_pictures/drone/grid/0{i}.jpg"][1] for i in (1, 2)}
    assert len(grid) == 1 and images["Individual_pictures/drone/orbit/01.jpg"][1] not in grid
    with sqlite3.connect(ws.thorough_db) as db:
        cameras = {r[0]: r[1:] for r in db.execute(
            "SELECT camera_id, width, height, prior_focal_length FROM cameras")}  # fmt: skip
        assert db.execute("SELECT COUNT(*) FROM rigs").fetchone()[0] == 3
        assert db.execute("SELECT COUNT(*) FROM frames").fetchone()[0] == 4
    assert cameras[grid.pop()] == (80, 60, 1)
    table = pd.read_csv(ws.pictures_metadata)
    assert table["location_valid"].tolist() == [1, 1, 0, 0]
    mask = ws.mask_of("Individual_pictures/drone/grid/01.jpg")
    assert mask.is_file()


def test_without_lidar_the_first_gps_position_is_the_centroid(tmp_path: Path) -> None:
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    write_jpeg(pictures / "a/01.jpg", gps=(48.8566, 2.3522, 60.0))
    write_jpeg(pictures / "a/02.jpg", gps=(48.8567, 2.3522, 62.0))
    run_pictures(ctx)
    ws = ctx.layout.workspace
    x, y = _lambert(48.8566, 2.3522)
    np.testing.assert_allclose(np.loadtxt(ws.gps_centroid), [x, y, 60.0])
    first = ws.georef_txt.read_text().splitlines()[0].split()
    np.testing.assert_allclose([float(v) for v in first[1:]], 0.0, atol=1e-9)


def test_a_real_dng_is_developed_with_its_gps(tmp_path: Path) -> None:
    """Step 2 on a DNG that LibRaw decodes (rawpy, not a stand-in): developed into the image
    root, its EXIF GPS in georef.txt, its focal length in the folder's camera."""
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    write_centroid(ctx.layout.workspace.lidar / "scan_centroid.txt", CENTROID)
    source = scene_picture()  # 160x120
    tags = DngTags(gps=(48.8566, 2.3522, 60.0), focal_35mm=24)
    write_dng(pictures / "drone/IMG_1.DNG", source, tags)
    write_dng(pictures / "drone/IMG_2.DNG", source[:, ::-1].copy(), replace(tags, gps=None))
    (pictures / "drone/IMG_3.NEF").write_bytes(b"raw data")  # the camera's JPEG beside it
    write_jpeg(pictures / "drone/IMG_3.jpg", (160, 120))
    run_pictures(ctx)

    ws = ctx.layout.workspace
    folder = ws.individual_pictures / "drone"
    assert sorted(p.name for p in folder.iterdir()) == ["IMG_1.jpg", "IMG_2.jpg", "IMG_3.jpg"]
    assert not ws.unreadable_pictures.exists()
    with Image.open(folder / "IMG_1.jpg") as developed:
        assert developed.format == "JPEG" and developed.size == (160, 120)
        pixels = np.asarray(developed.convert("RGB")).astype(int)
    error = np.abs(pixels - source.astype(int))
    assert error.mean() < 2.0  # measured 0.99 (demosaicing, JPEG at quality 95)
    assert np.percentile(error, 99) <= 12  # measured 6 (the sky's edge)

    georef = dict(line.split(maxsplit=1) for line in ws.georef_txt.read_text().splitlines())
    assert list(georef) == ["Individual_pictures/drone/IMG_1.jpg"]  # IMG_2 has no GPS
    x, y = _lambert(48.8566, 2.3522)
    expected = np.array([x, y, 60.0]) - CENTROID
    xyz = [float(v) for v in georef["Individual_pictures/drone/IMG_1.jpg"].split()]
    np.testing.assert_allclose(xyz, expected, atol=1e-3)  # EXIF seconds to 1e-6
    table = pd.read_csv(ws.pictures_metadata)
    assert table["location_valid"].tolist() == [1, 0, 0]
    assert table["width"].tolist() == [160] * 3 and table["height"].tolist() == [120] * 3
    with sqlite3.connect(ws.thorough_db) as db:
        ((prior, params),) = db.execute("SELECT prior_focal_length, params FROM cameras")
    assert prior == 1  # the focal length came from the DNG's EXIF
    focal = np.frombuffer(params, dtype=np.float64)[0]
    assert focal == pytest.approx(24 * 160 / 36.0)


def test_unreadable_raw_and_mixed_sizes_are_refused(tmp_path: Path) -> None:
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    pictures.mkdir(parents=True)
    (pictures / "bad.DNG").write_bytes(b"not a raw file")
    with pytest.raises(RdcError, match=r"bad\.DNG: cannot develop this RAW picture"):
        run_pictures(ctx)
    assert not ctx.layout.workspace.individual_pictures.exists()
    assert not ctx.layout.workspace.thorough_db.exists()
    (pictures / "bad.DNG").unlink()
    write_jpeg(pictures / "f/a.jpg", (64, 48))
    write_jpeg(pictures / "f/b.jpg", (80, 60))
    with pytest.raises(RdcError, match=r"different sizes"):
        run_pictures(ctx)
    assert not ctx.layout.workspace.individual_pictures.exists()


def _truncate(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    return path


def test_an_unreadable_picture_is_skipped_by_its_input_name(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    for i in (1, 2):
        write_jpeg(pictures / f"drone/0{i}.jpg", (64, 48), gps=(48.8566, 2.3522 + i * 1e-4, 60.0))
    truncated = _truncate(write_jpeg(pictures / "drone/03.jpg", (64, 48), seed=3))
    (pictures / "drone/04.png").write_bytes(b"\x89PNG\r\n\x1a\n not a png")
    with caplog.at_level(logging.WARNING):
        outputs = run_pictures(ctx)
    ws = ctx.layout.workspace
    assert "2 of 4 pictures cannot be read and are skipped" in caplog.text
    assert f"{truncated}: cannot decode it" in caplog.text  # the input file, not the copy
    assert "Individual_pictures" not in caplog.text
    assert sorted(p.name for p in (ws.individual_pictures / "drone").iterdir()) == [
        "01.jpg",
        "02.jpg",
    ]
    assert len(existing_images(ws.thorough_db)) == 2
    listed = ws.unreadable_pictures.read_text().splitlines()
    assert [line.split("\t")[0] for line in listed] == [
        str(truncated),
        str(pictures / "drone/04.png"),
    ]
    assert ws.unreadable_pictures in outputs
    truncated.unlink()
    (pictures / "drone/04.png").unlink()
    run_pictures(ctx)  # all readable now: the list goes
    assert not ws.unreadable_pictures.exists()


def test_too_few_readable_pictures_stop_the_step_unless_videos_follow(tmp_path: Path) -> None:
    ctx = _context(tmp_path)
    pictures = ctx.layout.input.pictures
    write_jpeg(pictures / "a/01.jpg", (64, 48))
    bad = _truncate(write_jpeg(pictures / "a/02.jpg", (64, 48), seed=2))
    with pytest.raises(RdcError, match="leaves 1 and no video") as caught:
        run_pictures(ctx)
    assert f"{bad}: cannot decode it" in str(caught.value)
    assert not ctx.layout.workspace.individual_pictures.exists()
    (ctx.layout.input.videos).mkdir(parents=True)
    (ctx.layout.input.videos / "flight.mp4").write_bytes(b"frames come from here")
    run_pictures(ctx)
    assert len(existing_images(ctx.layout.workspace.thorough_db)) == 1
