"""A JPEG's GPS written (`rdc.media.exif.set_gps`, `edit_exif.py`): positions in every
hemisphere read back within a millimetre, by Pillow and by ExifTool; the image data and
every other tag kept (a real iPhone photo's maker notes, a thumbnail); the original's
`set_gps_location` / `get_gps_location`; bad input refused."""

from __future__ import annotations

import importlib
import json
import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import ExifTags, Image

from rdc.cli.edit_exif import main
from rdc.errors import RdcError
from rdc.media.exif import read_gps, set_gps, write_gps

PROJECT_ROOT = Path(__file__).resolve().parents[2]
EXIFTOOL = shutil.which("exiftool")
needs_exiftool = pytest.mark.skipif(
    EXIFTOOL is None,
    reason="missing exiftool: not installed (apt-get install -y libimage-exiftool-perl; "
    ".ci/run installs it)",
)
EARTH_M_PER_DEG = 111_320.0

POSITIONS = [
    (48.8583701, 2.2944813, 35.0),  # north, east
    (-33.8567844, 151.2152967, -12.3456),  # south, east, below sea level
    (40.6892494, -74.0445004, 0.0),  # north, west
    (-22.9519, -43.2105, 8848.8601),  # south, west
    (10.999999999999, -0.0000001, 0.00004),  # the seconds round up into the degrees
    (-89.99999999, 179.99999999, -430.5),
]


def _berlin(real_data_dir: Path, tmp_path: Path, name: str = "01.jpg") -> Path:
    copy = tmp_path / name
    shutil.copy(real_data_dir / "gps_images" / "berlin" / "images" / name, copy)
    return copy


def _picture(path: Path, *, exif: bool = True) -> Path:
    """A small JPEG with Pillow's EXIF (make, model, an Exif sub-IFD) but no GPS, or none."""
    rng = np.random.default_rng(0)
    image = Image.fromarray((rng.random((24, 32, 3)) * 255).astype(np.uint8))
    tags = Image.Exif()
    tags[0x010F], tags[0x0110] = "RDC", "Test camera"
    tags.get_ifd(ExifTags.IFD.Exif)[0x9003] = "2024:05:01 10:00:00"
    image.save(path, quality=90, **({"exif": tags.tobytes()} if exif else {}))
    return path


def _error_m(found: tuple[float, float, float | None], expected: tuple[float, ...]) -> float:
    lat, lon, alt = expected
    north = (found[0] - lat) * EARTH_M_PER_DEG
    east = (found[1] - lon) * EARTH_M_PER_DEG * math.cos(math.radians(lat))
    up = (found[2] or 0.0) - alt
    return max(abs(north), abs(east), abs(up))


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image)


@pytest.mark.parametrize("position", POSITIONS)
def test_every_hemisphere_round_trips_within_a_millimetre(
    tmp_path: Path, position: tuple[float, float, float]
) -> None:
    source = _picture(tmp_path / "a.jpg")
    out = write_gps(source, *position, output=tmp_path / "b.jpg")
    found = read_gps(out)
    assert found is not None and found[2] is not None
    assert _error_m(found, position) < 6e-5  # 1e-6 arcsecond, 0.1 mm of altitude
    assert (found[0] < 0) == (position[0] < 0) and (found[1] < 0) == (position[1] < 0)
    assert (found[2] < 0) == (position[2] < 0)
    with Image.open(out) as image:
        exif = image.getexif()
        gps = exif.get_ifd(ExifTags.IFD.GPSInfo)
        assert exif[0x010F] == "RDC" and exif.get_ifd(ExifTags.IFD.Exif)[0x9003]
    assert all(float(v).is_integer() for v in gps[2][:2])  # whole degrees and minutes
    assert float(gps[2][1]) < 60 and float(gps[2][2]) < 60
    assert np.array_equal(_pixels(source), _pixels(out))
    assert read_gps(source) is None  # the input is not written


def test_a_real_photos_image_data_and_other_tags_are_kept(
    real_data_dir: Path, tmp_path: Path
) -> None:
    source = _berlin(real_data_dir, tmp_path)
    before = source.read_bytes()
    with Image.open(source) as image:
        old = image.getexif()
        old_ifd0 = dict(old)
        old_sub = dict(old.get_ifd(ExifTags.IFD.Exif))
        old_gps = dict(old.get_ifd(ExifTags.IFD.GPSInfo))
    after = set_gps(before, -41.2865, 174.7762, 14.5)
    # Only the EXIF segment changed: what comes after it (the other segments, the image
    # data) is the same bytes.
    start = before.index(b"Exif\x00\x00") - 4
    old_end = start + 2 + int.from_bytes(before[start + 2 : start + 4], "big")
    new_end = start + 2 + int.from_bytes(after[start + 2 : start + 4], "big")
    assert after[:start] == before[:start] and after[new_end:] == before[old_end:]
    out = tmp_path / "out.jpg"
    out.write_bytes(after)
    assert np.array_equal(_pixels(source), _pixels(out))
    with Image.open(out) as image:
        new = image.getexif()
        assert {k: v for k, v in new.items() if k != ExifTags.IFD.GPSInfo} == {
            k: v for k, v in old_ifd0.items() if k != ExifTags.IFD.GPSInfo
        }
        assert dict(new.get_ifd(ExifTags.IFD.Exif)) == old_sub  # the maker note too
        gps = dict(new.get_ifd(ExifTags.IFD.GPSInfo))
    assert 0x927C in old_sub  # the iPhone's maker note, compared above
    assert gps[11] == old_gps[11]  # GPSDOP, not a position tag, is kept
    assert gps[1] == "S" and gps[3] == "E"
    found = read_gps(out)
    assert found is not None and _error_m(found, (-41.2865, 174.7762, 14.5)) < 1e-3
    # again, without an altitude: the old altitude tags go
    again = set_gps(after, 1.0, 2.0)
    out.write_bytes(again)
    assert read_gps(out) == pytest.approx((1.0, 2.0, None))  # type: ignore[arg-type]
    with Image.open(out) as image:
        assert 6 not in image.getexif().get_ifd(ExifTags.IFD.GPSInfo)


def test_a_jpeg_without_exif_gets_one_after_its_jfif_segment(tmp_path: Path) -> None:
    source = _picture(tmp_path / "plain.jpg", exif=False)
    data = source.read_bytes()
    assert b"Exif\x00\x00" not in data and data[2:4] == b"\xff\xe0"
    out = write_gps(source, -0.5, -0.25, -1.0, output=tmp_path / "gps.jpg")
    edited = out.read_bytes()
    jfif_end = 4 + int.from_bytes(data[4:6], "big")
    assert edited[jfif_end : jfif_end + 2] == b"\xff\xe1"
    assert read_gps(out) == pytest.approx((-0.5, -0.25, -1.0))  # type: ignore[arg-type]
    assert np.array_equal(_pixels(source), _pixels(out))


def test_a_damaged_gps_block_is_replaced_by_a_new_one(tmp_path: Path) -> None:
    source = write_gps(_picture(tmp_path / "a.jpg"), 10.0, 20.0, 30.0, output=tmp_path / "b.jpg")
    data = bytearray(source.read_bytes())
    tiff = data.index(b"Exif\x00\x00") + 6
    order = "<" if data[tiff : tiff + 2] == b"II" else ">"
    (ifd0,) = struct.unpack(order + "I", data[tiff + 4 : tiff + 8])
    (count,) = struct.unpack(order + "H", data[tiff + ifd0 : tiff + ifd0 + 2])
    for k in range(count):
        entry = tiff + ifd0 + 2 + 12 * k
        if struct.unpack(order + "H", data[entry : entry + 2])[0] == 0x8825:
            (gps,) = struct.unpack(order + "I", data[entry + 8 : entry + 12])
    data[tiff + gps : tiff + gps + 40] = b"\xff" * 40  # its entry count and first entries
    with pytest.raises(RdcError, match=r"damaged\.jpg: .*unreadable GPS"):
        read_gps(_written(tmp_path / "damaged.jpg", bytes(data)))
    fixed = _written(tmp_path / "fixed.jpg", set_gps(bytes(data), -5.0, -6.0, 7.0))
    assert read_gps(fixed) == pytest.approx((-5.0, -6.0, 7.0))  # type: ignore[arg-type]
    with Image.open(fixed) as image:
        assert sorted(image.getexif().get_ifd(ExifTags.IFD.GPSInfo)) == [0, 1, 2, 3, 4, 5, 6]


def _written(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_what_is_not_a_jpeg_is_refused_naming_the_file(tmp_path: Path) -> None:
    png = tmp_path / "a.png"
    Image.new("RGB", (4, 4)).save(png)
    with pytest.raises(RdcError, match=r"a\.png: not a JPEG file"):
        write_gps(png, 1.0, 2.0, 3.0, output=tmp_path / "b.png")
    truncated = tmp_path / "cut.jpg"
    truncated.write_bytes(_picture(tmp_path / "c.jpg").read_bytes()[:30])
    with pytest.raises(RdcError, match=r"cut\.jpg: a corrupt JPEG file"):
        write_gps(truncated, 1.0, 2.0, 3.0, output=tmp_path / "d.jpg")
    with pytest.raises(ValueError, match="off the globe"):
        set_gps(_picture(tmp_path / "e.jpg").read_bytes(), 91.0, 0.0)
    assert not (tmp_path / "b.png").exists() and not (tmp_path / "d.jpg").exists()


def _exiftool(*args: str | Path) -> Any:
    assert EXIFTOOL is not None
    result = subprocess.run([EXIFTOOL, *map(str, args)], capture_output=True, text=True, check=True)
    return json.loads(result.stdout) if "-j" in args else result.stdout


def _tags(path: Path) -> dict[str, Any]:
    """Every tag ExifTool reads, by group, but the file system's and the GPS position's."""
    tags = _exiftool("-j", "-G1", "-a", "-n", "-b", path)[0]
    return {
        key: value
        for key, value in tags.items()
        if not key.startswith(("System:", "GPS:", "Composite:GPS", "ExifTool:"))
        and key != "SourceFile"
    }


@needs_exiftool
@pytest.mark.parametrize("position", POSITIONS)
def test_exiftool_reads_the_position_written(
    tmp_path: Path, position: tuple[float, float, float]
) -> None:
    out = write_gps(_picture(tmp_path / "a.jpg"), *position, output=tmp_path / "b.jpg")
    read = _exiftool(
        "-j", "-n", "-Composite:GPSLatitude", "-Composite:GPSLongitude", "-Composite:GPSAltitude",
        out,
    )[0]  # fmt: skip
    found = (read["GPSLatitude"], read["GPSLongitude"], read["GPSAltitude"])
    assert _error_m(found, position) < 6e-5  # 1e-6 arcsecond, 0.1 mm of altitude


@needs_exiftool
def test_exiftool_finds_every_other_tag_unchanged_and_no_new_warning(
    real_data_dir: Path, tmp_path: Path
) -> None:
    source = _berlin(real_data_dir, tmp_path)
    out = write_gps(source, -34.6037, -58.3816, -2.25, output=tmp_path / "out.jpg")
    assert _tags(out) == _tags(source)
    read = _exiftool("-j", "-n", "-Composite:GPSPosition", "-Composite:GPSAltitude", out)[0]
    assert read["GPSPosition"] == "-34.6037 -58.3816" and read["GPSAltitude"] == -2.25
    validate = ("-validate", "-warning", "-error", "-a")
    assert _exiftool(*validate, out) == _exiftool(*validate, source)

    # A picture whose EXIF has no GPS IFD (IFD0 gets the entry) and a thumbnail (IFD1).
    bare = _berlin(real_data_dir, tmp_path, "02.jpg")
    thumbnail = _picture(tmp_path / "thumbnail.jpg", exif=False)
    _exiftool("-q", "-overwrite_original", "-gps:all=", f"-ThumbnailImage<={thumbnail}", bare)
    assert read_gps(bare) is None
    out = write_gps(bare, 52.52, 13.405, 34.0, output=tmp_path / "bare_gps.jpg")
    assert _tags(out) == _tags(bare)
    assert EXIFTOOL is not None
    extracted = subprocess.run(
        [EXIFTOOL, "-b", "-ThumbnailImage", str(out)], capture_output=True, check=True
    ).stdout
    assert extracted == thumbnail.read_bytes()
    read = _exiftool("-j", "-n", "-Composite:GPSPosition", out)[0]
    assert read["GPSPosition"] == "52.52 13.405"
    assert _exiftool(*validate, out) == _exiftool(*validate, bare)


def test_the_command_prints_writes_and_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = _picture(tmp_path / "a.jpg")
    out = tmp_path / "b.jpg"
    assert main(["--image", str(source)]) == 1
    assert "no GPS position" in capsys.readouterr().out
    argv = ["--image", str(source), "--latitude", "-12.5", "--longitude", "-77.25"]
    assert main([*argv, "--altitude", "-3.5", "--output", str(out)]) == 0
    assert main(["--image", str(out)]) == 0
    assert "latitude -12.50000000, longitude -77.25000000, altitude -3.5000 m" in (
        capsys.readouterr().out
    )
    assert read_gps(source) is None
    assert main(argv) == 2  # neither --output nor --in_place
    assert "--in_place" in capsys.readouterr().err
    assert main(["--image", str(source), "--latitude", "1"]) == 2
    assert main([*argv[:3], "95", *argv[4:], "--in_place"]) == 2
    assert "option --latitude: must be >= -90 and <= 90, got 95" in capsys.readouterr().err
    assert read_gps(source) is None
    assert main([*argv, "--in_place"]) == 0
    assert read_gps(source) == pytest.approx((-12.5, -77.25, None))  # type: ignore[arg-type]
    text = tmp_path / "notes.txt"
    text.write_text("not a picture")
    assert main(["--image", str(text)]) == 2
    assert "notes.txt: not a picture" in capsys.readouterr().err


def test_the_originals_functions_import_from_the_root_script(tmp_path: Path) -> None:
    sys.path.insert(0, str(PROJECT_ROOT))
    try:
        edit_exif = importlib.import_module("edit_exif")
    finally:
        sys.path.remove(str(PROJECT_ROOT))
    picture = _picture(tmp_path / "a.jpg")
    assert edit_exif.get_gps_location(picture) is None
    edit_exif.set_gps_location(picture, -45.0, -70.5, -20.0)  # in place, as the original
    assert edit_exif.get_gps_location(picture) == pytest.approx((-45.0, -70.5, -20.0))
