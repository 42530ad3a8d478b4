"""The synthetic DNG: LibRaw (rawpy, the real decoder) reads its tags and develops the
source picture back; Pillow finds its EXIF GPS in IFD0."""

from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np
import pytest
import rawpy

from rdc.media.exif import read_exif
from rdc.synthetic.dng import (
    BLACK_LEVEL,
    WHITE_LEVEL,
    DngTags,
    bayer_mosaic,
    linear_from_display,
    write_dng,
)
from tests.media.helpers import scene_picture


def test_libraw_reads_the_mosaic_and_its_levels(tmp_path: Path) -> None:
    source = scene_picture()
    path = write_dng(tmp_path / "a.dng", source)
    with rawpy.imread(str(path)) as raw:
        assert (raw.sizes.width, raw.sizes.height) == (160, 120)
        assert raw.color_desc == b"RGBG"
        assert raw.raw_pattern.tolist() == [[0, 1], [3, 2]]  # R G / G B
        assert raw.black_level_per_channel == [BLACK_LEVEL] * 4
        assert raw.white_level == WHITE_LEVEL
        assert raw.camera_whitebalance[:3] == [1.0, 1.0, 1.0]
        mosaic = bayer_mosaic(linear_from_display(source))
        np.testing.assert_array_equal(raw.raw_image_visible, mosaic)


@pytest.mark.parametrize("auto_bright", [True, False])
def test_developed_with_libraw_defaults_it_is_the_source(tmp_path: Path, auto_bright: bool) -> None:
    source = scene_picture()
    path = write_dng(tmp_path / "a.dng", source)
    with rawpy.imread(str(path)) as raw:
        rgb = raw.postprocess(use_camera_wb=True, output_bps=8, no_auto_bright=not auto_bright)
    assert rgb.shape == source.shape
    error = np.abs(rgb.astype(int) - source.astype(int))
    # measured: mean 0.38, 99th percentile 2 levels (demosaicing at the sky's edge: up to 134)
    assert error.mean() < 0.5
    assert np.percentile(error, 99) <= 4
    assert np.abs(rgb.mean(axis=(0, 1)) - source.mean(axis=(0, 1))).max() < 0.5


def test_without_highlights_libraw_brightens_it(tmp_path: Path) -> None:
    """What the automatic brightness does to a dull picture: the DNG is right, LibRaw's
    default development scales it (`no_auto_bright` keeps it)."""
    source = scene_picture(sky_rows=0)
    path = write_dng(tmp_path / "dull.dng", source)
    with rawpy.imread(str(path)) as raw:
        brightened = raw.postprocess(use_camera_wb=True, output_bps=8)
    with rawpy.imread(str(path)) as raw:
        kept = raw.postprocess(use_camera_wb=True, output_bps=8, no_auto_bright=True)
    assert np.abs(kept.astype(int) - source.astype(int)).mean() < 0.5
    assert brightened.mean() > source.mean() + 10


def test_exif_gps_and_focal_are_where_pillow_reads_them(tmp_path: Path) -> None:
    tags = DngTags(
        gps=(-33.8688, 151.2093, 42.5),
        focal_mm=4.5,
        focal_35mm=24,
        taken=datetime.datetime(2024, 5, 1, 12, 30),
    )
    info = read_exif(write_dng(tmp_path / "a.dng", scene_picture(), tags))
    assert info.problem is None
    assert info.latitude == pytest.approx(-33.8688, abs=1e-8)
    assert info.longitude == pytest.approx(151.2093, abs=1e-8)
    assert info.altitude == pytest.approx(42.5)
    assert (info.focal_mm, info.focal_35mm) == (pytest.approx(4.5), 24)


def test_an_odd_size_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="even size"):
        write_dng(tmp_path / "a.dng", scene_picture(161, 120))
    assert not (tmp_path / "a.dng").exists()
