"""Rescaling cameras (the original's `resize_colmap_cameras.py`)."""

from __future__ import annotations

import pycolmap

from rdc.errors import RdcError


def rescaled_size(
    width: int, height: int, *, new_width: int | None, scale: float | None
) -> tuple[int, int]:
    """The new (width, height): `new_width` keeps the aspect ratio; `scale` multiplies both."""
    if (new_width is None) == (scale is None):
        raise ValueError("give exactly one of new_width and scale")
    if new_width is not None:
        if new_width <= 0:
            raise RdcError(f"--width {new_width}: must be positive", fix="give a positive width")
        return new_width, max(1, round(height * new_width / width))
    assert scale is not None
    if scale <= 0:
        raise RdcError(f"--rescale {scale}: must be positive", fix="give a positive factor")
    return max(1, round(width * scale)), max(1, round(height * scale))


def rescale_cameras(
    rec: pycolmap.Reconstruction, *, new_width: int | None = None, scale: float | None = None
) -> None:
    """Rescale every camera of `rec` in place: size, focal lengths and principal point.

    Distortion parameters act on normalised coordinates, so they stay as they
    are; a pixel (u, v) of the old image (COLMAP's corner origin) maps to
    (u * sx, v * sy) in the new one.
    """
    for camera in rec.cameras.values():
        width, height = rescaled_size(camera.width, camera.height, new_width=new_width, scale=scale)
        camera.rescale(width, height)
