"""Small inputs written in `tmp_path`: videos (PyAV), metadata CSVs, JPEGs with EXIF GPS, and
a picture for the RAW (DNG) tests."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pandas as pd
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from rdc.frames import ned_quat_from_cam_from_world


def write_video(
    path: Path,
    n_frames: int = 30,
    width: int = 64,
    height: int = 48,
    fps: int = 10,
    *,
    faststart: bool = False,
) -> Path:
    """An H.264 video whose frame `n` (1-based) shows `n` as its mean grey level step
    (with `faststart`, its index before the frames, as cameras write it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    options = {"movflags": "faststart"} if faststart else {}
    with av.open(str(path), mode="w", format="mp4", options=options) as container:
        stream = container.add_stream("libx264", rate=Fraction(fps, 1))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"preset": "ultrafast", "crf": "10"}
        stream.codec_context.time_base = Fraction(1, fps)
        yy, xx = np.mgrid[0:height, 0:width]
        for i in range(n_frames):
            image = np.zeros((height, width, 3), np.uint8)
            image[..., 0] = (xx * 4 + i * 7) % 256
            image[..., 1] = (yy * 4) % 256
            image[..., 2] = (8 * i) % 256
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            frame.pts = i
            frame.time_base = Fraction(1, fps)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    return path


def orbit(n: int, radius: float = 30.0, height: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """`(n, 3)` world camera centres on a circle and `(n, 3, 3)` cam_from_world rotations
    looking at the origin."""
    angle = np.linspace(0.0, np.pi, n)
    centres = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.full(n, height)], 1)
    rotations = []
    for c in centres:
        forward = -c / np.linalg.norm(c)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rotations.append(np.stack([right, down, forward]))
    return centres, np.array(rotations)


def metadata_frame(
    n: int,
    centroid: np.ndarray,
    fps: int = 10,
    params: str = "(50.0, 50.0, 32.0, 24.0)",
    model: str = "PINHOLE",
    valid: bool = True,
) -> tuple[pd.DataFrame, np.ndarray, np.ndarray]:
    """A metadata table (docs/formats.md) of an orbit, with the true world centres and
    cam_from_world rotations."""
    centres, rotations = orbit(n)
    q = ned_quat_from_cam_from_world(rotations)
    system = centres + centroid
    table = pd.DataFrame(
        {
            "time": (np.arange(n) * 1e6 / fps).round().astype(np.int64),
            "camera_model": model,
            "camera_params": params,
            "x": system[:, 0],
            "y": system[:, 1],
            "z": system[:, 2],
            "frame_quat_w": q[:, 0],
            "frame_quat_x": q[:, 1],
            "frame_quat_y": q[:, 2],
            "frame_quat_z": q[:, 3],
            "location_valid": int(valid),
        }
    )
    return table, centres, rotations


def _rational(value: float, denominator: int = 10000) -> IFDRational:
    return IFDRational(round(value * denominator), denominator)


def write_jpeg(
    path: Path,
    size: tuple[int, int] = (64, 48),
    gps: tuple[float, float, float] | None = None,
    focal_35mm: int | None = None,
    seed: int = 0,
) -> Path:
    """A JPEG with optional EXIF GPS (latitude, longitude, altitude) and 35 mm focal."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    image = Image.fromarray((rng.random((size[1], size[0], 3)) * 255).astype(np.uint8))
    exif = Image.Exif()
    if gps is not None:
        lat, lon, alt = gps

        def dms(value: float) -> tuple[IFDRational, ...]:
            value = abs(value)
            d = int(value)
            m = int((value - d) * 60)
            s = (value - d - m / 60) * 3600
            return (IFDRational(d, 1), IFDRational(m, 1), _rational(s))

        exif[0x8825] = {
            1: "N" if lat >= 0 else "S",
            2: dms(lat),
            3: "E" if lon >= 0 else "W",
            4: dms(lon),
            5: 0 if alt >= 0 else 1,
            6: _rational(abs(alt), 1000),
        }
    if focal_35mm is not None:
        exif[0x8769] = {0xA405: focal_35mm}
    image.save(path, quality=95, exif=exif.tobytes())
    return path


def scene_picture(width: int = 160, height: int = 120, *, sky_rows: int = 12) -> np.ndarray:
    """A smooth coloured texture under a white sky (LibRaw's automatic brightness makes
    the picture's 99th percentile white: a picture with 1 % white is developed unscaled)."""
    yy, xx = np.mgrid[0:height, 0:width] / 8.0
    red = 120 + 60 * np.sin(xx) * np.cos(yy / 2)
    green = 110 + 50 * np.cos(xx / 3 + yy)
    blue = 90 + 40 * np.sin((xx + yy) / 2)
    rgb = np.clip(np.stack([red, green, blue], axis=-1), 0, 255).astype(np.uint8)
    rgb[:sky_rows] = 255
    return rgb
