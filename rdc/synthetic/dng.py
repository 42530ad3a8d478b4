"""A minimal DNG writer: an RGB picture as the Bayer mosaic a camera's RAW file holds.

`write_dng` writes what LibRaw (rawpy) decodes as a DNG, laid out as cameras and
Adobe's converter lay theirs out: IFD0 is a small RGB preview (what Pillow opens, with
the EXIF and GPS sub-IFDs, so EXIF readers find the GPS position there), and its
`SubIFDs` tag points to the raw image, 16-bit samples of an RGGB colour filter array,
uncompressed, with `BlackLevel`, `WhiteLevel`, `ColorMatrix1` and `AsShotNeutral`.

The mosaic is made so that a development with LibRaw's defaults gives the source back:
the source's 8-bit values are linearized by the inverse of LibRaw's default output curve
(BT.709: power 1 / 2.222, slope 4.5 below 0.018), `ColorMatrix1` is the inverse of
LibRaw's sRGB-to-XYZ matrix (so the camera's colours are linear sRGB) and the as-shot
white is neutral (camera white balance = 1, 1, 1). What a development then loses is what
demosaicing and LibRaw's automatic brightness (its 99th percentile made white) change.
"""

from __future__ import annotations

import datetime
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

BLACK_LEVEL = 256
WHITE_LEVEL = 65535 - 256
PREVIEW_WIDTH = 256
#: LibRaw's sRGB (D65) to XYZ matrix (`LibRaw_constants::xyz_rgb`).
LIBRAW_XYZ_FROM_RGB = np.array(
    [[0.412453, 0.357580, 0.180423], [0.212671, 0.715160, 0.072169], [0.019334, 0.119193, 0.950227]]
)
_GAMMA, _SLOPE = 1 / 0.45, 4.5  # LibRaw's default `gamma=(2.222, 4.5)`: BT.709
_TOE = 0.018  # where BT.709's linear toe meets its power curve

# TIFF field types
_BYTE, _ASCII, _SHORT, _LONG, _RATIONAL, _SRATIONAL = 1, 2, 3, 4, 5, 10
_FORMATS = {_BYTE: "B", _ASCII: "B", _SHORT: "H", _LONG: "I", _RATIONAL: "I", _SRATIONAL: "i"}


@dataclass(frozen=True)
class DngTags:
    """What the DNG says besides its pixels (the EXIF a drone camera writes)."""

    make: str = "RDC"
    model: str = "Synthetic RAW camera"
    gps: tuple[float, float, float] | None = None
    """(latitude, longitude, altitude): degrees WGS84, metres."""
    focal_mm: float | None = None
    focal_35mm: int | None = None
    taken: datetime.datetime | None = None


@dataclass(frozen=True)
class _Entry:
    tag: int
    kind: int
    values: tuple[int, ...]  # RATIONAL and SRATIONAL: numerator, denominator, ...

    @property
    def count(self) -> int:
        pairs = self.kind in (_RATIONAL, _SRATIONAL)
        return len(self.values) // 2 if pairs else len(self.values)

    def payload(self) -> bytes:
        return struct.pack(f"<{len(self.values)}{_FORMATS[self.kind]}", *self.values)


def _ascii(tag: int, text: str) -> _Entry:
    return _Entry(tag, _ASCII, (*text.encode("ascii"), 0))


def _rationals(tag: int, values: Sequence[float], *, signed: bool = False) -> _Entry:
    flat: list[int] = []
    for value in values:
        fraction = Fraction(value).limit_denominator(1_000_000)
        flat += [fraction.numerator, fraction.denominator]
    return _Entry(tag, _SRATIONAL if signed else _RATIONAL, tuple(flat))


def _dms(degrees: float) -> list[float]:
    value = abs(degrees)
    whole = int(value)
    minutes = int((value - whole) * 60)
    return [whole, minutes, round((value - whole - minutes / 60) * 3600, 6)]


def linear_from_display(rgb: NDArray[np.uint8]) -> NDArray[np.float64]:
    """The linear values (0 to 1) that LibRaw's default output curve turns into `rgb`."""
    v = rgb.astype(np.float64) / 255.0
    toe = _TOE * _SLOPE
    return np.where(v < toe, v / _SLOPE, ((v + 0.099) / 1.099) ** _GAMMA)


def bayer_mosaic(linear: NDArray[np.float64]) -> NDArray[np.uint16]:
    """The RGGB mosaic of an (H, W, 3) linear image (even H and W) as raw samples between
    `BLACK_LEVEL` and `WHITE_LEVEL`."""
    height, width, _ = linear.shape
    if height % 2 or width % 2:
        raise ValueError(f"a Bayer mosaic needs an even size, got {width}x{height}")
    channel = np.empty((height, width), dtype=np.intp)
    channel[0::2, 0::2], channel[0::2, 1::2] = 0, 1
    channel[1::2, 0::2], channel[1::2, 1::2] = 1, 2
    rows, cols = np.indices((height, width))
    values = np.clip(linear[rows, cols, channel], 0.0, 1.0)
    return np.round(BLACK_LEVEL + values * (WHITE_LEVEL - BLACK_LEVEL)).astype(np.uint16)


def _preview(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    from PIL import Image

    height, width, _ = rgb.shape
    size = (min(PREVIEW_WIDTH, width), max(1, round(height * min(PREVIEW_WIDTH, width) / width)))
    return np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BILINEAR))


def _exif_entries(tags: DngTags) -> list[_Entry]:
    entries = []
    if tags.taken is not None:
        entries.append(_ascii(0x9003, tags.taken.strftime("%Y:%m:%d %H:%M:%S")))
    if tags.focal_mm is not None:
        entries.append(_rationals(0x920A, [tags.focal_mm]))
    if tags.focal_35mm is not None:
        entries.append(_Entry(0xA405, _SHORT, (int(tags.focal_35mm),)))
    return entries


def _gps_entries(gps: tuple[float, float, float]) -> list[_Entry]:
    latitude, longitude, altitude = gps
    return [
        _Entry(0, _BYTE, (2, 3, 0, 0)),
        _ascii(1, "N" if latitude >= 0 else "S"),
        _rationals(2, _dms(latitude)),
        _ascii(3, "E" if longitude >= 0 else "W"),
        _rationals(4, _dms(longitude)),
        _Entry(5, _BYTE, (0 if altitude >= 0 else 1,)),
        _rationals(6, [abs(altitude)]),
    ]


class _TiffWriter:
    """Lays out IFDs and strips in one little-endian TIFF buffer (offsets fixed in place)."""

    def __init__(self) -> None:
        self.data = bytearray(b"II*\x00\x00\x00\x00\x00")

    def _align(self) -> None:
        if len(self.data) % 2:
            self.data += b"\x00"

    def blob(self, payload: bytes) -> int:
        self._align()
        offset = len(self.data)
        self.data += payload
        return offset

    def ifd(self, entries: Sequence[_Entry]) -> int:
        """Write one IFD (entries sorted by tag, no next IFD); returns its offset."""
        entries = sorted(entries, key=lambda e: e.tag)
        self._align()
        offset = len(self.data)
        table_size = 2 + 12 * len(entries) + 4
        extra = bytearray()
        table = bytearray(struct.pack("<H", len(entries)))
        for entry in entries:
            payload = entry.payload()
            table += struct.pack("<HHI", entry.tag, entry.kind, entry.count)
            if len(payload) <= 4:
                table += payload.ljust(4, b"\x00")
            else:
                if len(extra) % 2:
                    extra += b"\x00"
                table += struct.pack("<I", offset + table_size + len(extra))
                extra += payload
        table += struct.pack("<I", 0)
        self.data += table + extra
        return offset

    def first_ifd(self, offset: int) -> None:
        self.data[4:8] = struct.pack("<I", offset)


def _image_entries(
    width: int, height: int, bits: Sequence[int], photometric: int, strip: int, size: int
) -> list[_Entry]:
    return [
        _Entry(256, _LONG, (width,)),
        _Entry(257, _LONG, (height,)),
        _Entry(258, _SHORT, tuple(bits)),
        _Entry(259, _SHORT, (1,)),  # no compression
        _Entry(262, _SHORT, (photometric,)),
        _Entry(273, _LONG, (strip,)),
        _Entry(274, _SHORT, (1,)),  # orientation: top left
        _Entry(277, _SHORT, (len(bits),)),
        _Entry(278, _LONG, (height,)),  # one strip
        _Entry(279, _LONG, (size,)),
        _Entry(284, _SHORT, (1,)),  # chunky
    ]


def write_dng(path: Path, rgb: NDArray[np.uint8], tags: DngTags = DngTags()) -> Path:
    """Write the (H, W, 3) 8-bit picture `rgb` (H and W even) as a DNG at `path`."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    height, width, _ = rgb.shape
    mosaic = bayer_mosaic(linear_from_display(rgb))
    preview = _preview(rgb)
    tiff = _TiffWriter()
    raw_strip = tiff.blob(mosaic.astype("<u2").tobytes())
    preview_strip = tiff.blob(preview.tobytes())
    raw_ifd = tiff.ifd(
        [
            _Entry(254, _LONG, (0,)),  # the full-resolution image
            *_image_entries(width, height, (16,), 32803, raw_strip, mosaic.nbytes),
            _Entry(33421, _SHORT, (2, 2)),  # CFARepeatPatternDim
            _Entry(33422, _BYTE, (0, 1, 1, 2)),  # CFAPattern: R G / G B
            _Entry(50710, _BYTE, (0, 1, 2)),  # CFAPlaneColor
            _Entry(50711, _SHORT, (1,)),  # CFALayout: rectangular
            _Entry(50714, _LONG, (BLACK_LEVEL,)),
            _Entry(50717, _LONG, (WHITE_LEVEL,)),
        ]
    )
    sub_ifds = []
    exif_entries = _exif_entries(tags)
    if exif_entries:
        sub_ifds.append(_Entry(34665, _LONG, (tiff.ifd(exif_entries),)))
    if tags.gps is not None:
        sub_ifds.append(_Entry(34853, _LONG, (tiff.ifd(_gps_entries(tags.gps)),)))
    camera_from_xyz = np.linalg.inv(LIBRAW_XYZ_FROM_RGB)
    preview_height, preview_width, _ = preview.shape
    entries = [
        _Entry(254, _LONG, (1,)),  # a reduced-resolution preview
        *_image_entries(preview_width, preview_height, (8, 8, 8), 2, preview_strip, preview.nbytes),
        _ascii(271, tags.make),
        _ascii(272, tags.model),
        _Entry(330, _LONG, (raw_ifd,)),  # SubIFDs
        _Entry(50706, _BYTE, (1, 4, 0, 0)),  # DNGVersion
        _Entry(50707, _BYTE, (1, 1, 0, 0)),  # DNGBackwardVersion
        _ascii(50708, f"{tags.make} {tags.model}"),  # UniqueCameraModel
        _rationals(50721, camera_from_xyz.ravel().tolist(), signed=True),  # ColorMatrix1
        _rationals(50728, [1.0, 1.0, 1.0]),  # AsShotNeutral
        _Entry(50778, _SHORT, (21,)),  # CalibrationIlluminant1: D65
        *sub_ifds,
    ]
    if tags.taken is not None:
        entries.append(_ascii(306, tags.taken.strftime("%Y:%m:%d %H:%M:%S")))
    tiff.first_ifd(tiff.ifd(entries))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(tiff.data))
    return path
