"""Camera models: a telemetry PINHOLE camera with square pixels is one focal length."""

from __future__ import annotations

from rdc.media.cameras import square_pixels


def test_square_pixels_make_one_focal_length() -> None:
    # Parrot's fields of view, 1/256 degree apart: one focal length, their mean
    assert square_pixels("PINHOLE", (500.0, 500.04, 320, 240)) == (
        "SIMPLE_PINHOLE",
        (500.02, 320.0, 240.0),
    )
    assert square_pixels("PINHOLE", (500.0, 540.0, 320, 240))[0] == "PINHOLE"  # 8 % apart
    opencv = (500.0, 500.0, 320.0, 240.0, 0.01, 0.0, 0.0, 0.0)
    assert square_pixels("OPENCV", opencv) == ("OPENCV", opencv)
