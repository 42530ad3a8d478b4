"""EXIF reading and GPS conversion, on written JPEGs and on real iPhone photos."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyproj
import pytest

from rdc.errors import RdcError
from rdc.media.exif import read_exif
from rdc.media.gps import check_system, gps_to_enu, gps_to_system
from tests.media.helpers import write_jpeg


def test_gps_and_focal_are_read(tmp_path: Path) -> None:
    path = write_jpeg(tmp_path / "a.jpg", (80, 60), gps=(48.8566, -2.3522, 35.25), focal_35mm=28)
    info = read_exif(path)
    assert info.problem is None and info.has_gps
    assert info.latitude == pytest.approx(48.8566, abs=1e-7)
    assert info.longitude == pytest.approx(-2.3522, abs=1e-7)
    assert info.altitude == pytest.approx(35.25)
    assert info.focal_px() == pytest.approx(28 / 36 * 80)


def test_picture_without_exif(tmp_path: Path) -> None:
    info = read_exif(write_jpeg(tmp_path / "a.jpg"))
    assert not info.has_gps and info.focal_px() is None and info.problem is None


def test_corrupt_exif_is_a_problem_not_an_error(tmp_path: Path) -> None:
    path = write_jpeg(tmp_path / "a.jpg", gps=(48.0, 2.0, 10.0))
    data = bytearray(path.read_bytes())
    start = data.index(b"Exif\x00\x00")
    data[start + 6 : start + 40] = b"\xff" * 34  # scramble the TIFF header
    path.write_bytes(bytes(data))
    info = read_exif(path)
    assert not info.has_gps
    assert info.problem is not None


def test_gps_to_system_matches_pyproj() -> None:
    xyz = gps_to_system([48.85, np.nan], [2.35, 2.0], [35.0, 1.0], "epsg:2154")
    x, y = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2154", always_xy=True).transform(
        2.35, 48.85
    )
    np.testing.assert_allclose(xyz[0], [x, y, 35.0])
    assert np.isnan(xyz[1]).all()


def test_system_must_be_projected() -> None:
    with pytest.raises(RdcError, match=r"not a projected CRS"):
        check_system("epsg:4326")


def test_real_exif_gps_matches_the_reconstruction_enu(real_data_dir: Path) -> None:
    """Berlin iPhone photos: EXIF GPS -> local ENU within 1 cm of OpenSfM's gps_position."""
    folder = real_data_dir / "gps_images" / "berlin"
    reconstruction = json.loads((folder / "reconstruction_example.json").read_text())[0]
    reference = reconstruction["reference_lla"]
    lla = (reference["latitude"], reference["longitude"], reference["altitude"])
    errors = []
    for name, shot in reconstruction["shots"].items():
        info = read_exif(folder / "images" / name)
        assert info.has_gps and info.altitude is not None, name
        enu = gps_to_enu(info.latitude, info.longitude, info.altitude, lla)[0]
        errors.append(np.linalg.norm(enu - np.array(shot["gps_position"])))
    assert len(errors) == 3
    assert max(errors) < 0.01
