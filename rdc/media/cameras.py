"""COLMAP camera models: parameter counts, default parameters, parameter strings."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pycolmap

from rdc.errors import RdcError

#: COLMAP's default focal length for an unknown camera, relative to the larger image side.
DEFAULT_FOCAL_FACTOR = 1.2


def camera_model_names() -> list[str]:
    """Every camera model name pycolmap knows (`PINHOLE`, `OPENCV`, ...)."""
    return [name for name in pycolmap.CameraModelId.__members__ if name != "INVALID"]


def check_model_name(model: str, *, path: object = None, what: str = "camera model") -> str:
    """`model` if it is a COLMAP camera model name, else `RdcError` listing the valid ones."""
    if model not in camera_model_names():
        raise RdcError(
            f"unknown {what} {model!r}",
            path=path if path is None else str(path),
            fix=f"use one of {', '.join(camera_model_names())} (https://colmap.github.io/cameras.html)",
        )
    return model


def default_camera(
    model: str, width: int, height: int, focal_px: float | None = None
) -> pycolmap.Camera:
    """A camera of `model`, principal point at the centre, no distortion.

    `focal_px` (pixels) defaults to `DEFAULT_FOCAL_FACTOR * max(width, height)`,
    COLMAP's guess when nothing is known.
    """
    check_model_name(model)
    focal = focal_px if focal_px is not None else DEFAULT_FOCAL_FACTOR * max(width, height)
    return pycolmap.Camera.create_from_model_name(0, model, float(focal), int(width), int(height))


def param_count(model: str) -> int:
    """How many parameters a camera of `model` has."""
    return len(default_camera(model, 2, 2).params)


def param_names(model: str) -> str:
    """The parameter names of `model` in COLMAP order, e.g. `fx, fy, cx, cy`."""
    return str(default_camera(model, 2, 2).params_info)


def params_to_string(params: Sequence[float]) -> str:
    """`(fx, fy, cx, cy)`: the metadata CSV's tuple string (docs/formats.md), full precision."""
    return "(" + ", ".join(repr(float(p)) for p in params) + ")"


def params_from_string(text: str) -> tuple[float, ...]:
    """Parse `"(fx, fy, cx, cy)"` (or `[...]`, or bare comma-separated numbers) into floats.

    Raises `ValueError` with the offending text.
    """
    stripped = str(text).strip()
    if stripped[:1] in "([" and stripped[-1:] in ")]":
        stripped = stripped[1:-1]
    parts = [p.strip() for p in stripped.split(",") if p.strip()]
    if not parts:
        raise ValueError(f"no numbers in {text!r}")
    values = tuple(float(p) for p in parts)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"non-finite numbers in {text!r}")
    return values


SQUARE_PIXELS_TOLERANCE = 0.005
"""`square_pixels`: fx and fy within this share are one focal length (Parrot's fields of
view, quantized to 1/256 degree, give them 0.01 % apart)."""


def square_pixels(model: str, params: Sequence[float]) -> tuple[str, tuple[float, ...]]:
    """A PINHOLE camera whose fx and fy agree (`SQUARE_PIXELS_TOLERANCE`) as the
    SIMPLE_PINHOLE of their mean; any other camera as it is.

    A drone's pixels are square: a bundle adjustment that refines fx and fy of a video's
    camera apart lets their ratio absorb what the model's scale should (on the tiny demo
    with DJI SRT telemetry: fx and fy 0.3 % apart, the pictures' focal lengths 0.45 % long
    and the trajectory 0.47 % too large; one focal length: within 0.05 %)."""
    values = tuple(float(v) for v in params)
    if model == "PINHOLE" and abs(values[0] / values[1] - 1.0) <= SQUARE_PIXELS_TOLERANCE:
        return "SIMPLE_PINHOLE", ((values[0] + values[1]) / 2.0, values[2], values[3])
    return model, values
