"""Camera models of the synthetic scene, through pycolmap so that they match COLMAP exactly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pycolmap
from numpy.typing import NDArray

#: Sensor width of the simulated picture camera (for the EXIF focal length), millimetres.
SENSOR_WIDTH_MM = 6.17


@dataclass(frozen=True)
class SyntheticCamera:
    """A COLMAP camera: model name, image size (pixels) and parameters in COLMAP order."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def colmap(self) -> pycolmap.Camera:
        """The pycolmap camera."""
        return pycolmap.Camera(
            model=self.model, width=self.width, height=self.height, params=list(self.params)
        )

    @property
    def focal_px(self) -> float:
        """Mean focal length, pixels."""
        return float(self.colmap().mean_focal_length())

    def pixel_rays(self) -> NDArray[np.float64]:
        """(H*W, 3) ray of every pixel centre in the camera frame, scaled to z = 1.

        Row-major over the image; the centre of the top-left pixel is (0.5, 0.5)
        (COLMAP convention), so a point at z-depth `d` along ray `r` is `d * r`.
        """
        cols, rows = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        pixels = np.column_stack([cols.ravel(), rows.ravel()])
        normalized = self.colmap().cam_from_img(pixels)
        if not np.all(np.isfinite(normalized)):
            raise ValueError(f"camera {self} cannot undistort every pixel; reduce its distortion")
        return np.column_stack([normalized, np.ones(len(normalized))])

    def project(self, points_cam: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pixel coordinates (N, 2) of points (N, 3) in the camera frame (z > 0)."""
        points = np.ascontiguousarray(points_cam, dtype=np.float64)
        return np.asarray(self.colmap().img_from_cam(points))

    def scaled(self, factor: int) -> SyntheticCamera:
        """The camera of images downscaled by an integer `factor` (focal and centre / factor)."""
        if self.model != "PINHOLE":
            raise ValueError(f"only PINHOLE cameras are scaled here, not {self.model}")
        fx, fy, cx, cy = self.params
        return SyntheticCamera(
            "PINHOLE",
            self.width // factor,
            self.height // factor,
            (fx / factor, fy / factor, cx / factor, cy / factor),
        )

    def to_json(self) -> dict[str, Any]:
        """`{"camera_model", "camera_params", "width", "height"}` as scene.json writes it."""
        return {
            "camera_model": self.model,
            "camera_params": [float(p) for p in self.params],
            "width": self.width,
            "height": self.height,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SyntheticCamera:
        """Inverse of `to_json`."""
        return cls(
            str(data["camera_model"]),
            int(data["width"]),
            int(data["height"]),
            tuple(float(p) for p in data["camera_params"]),
        )


def focal_from_hfov(width: int, hfov_deg: float) -> float:
    """Focal length in pixels of a horizontal field of view."""
    return width / 2 / np.tan(np.radians(hfov_deg) / 2)


def video_camera(
    size: tuple[int, int], hfov_deg: float, focal_scale: float = 1.0
) -> SyntheticCamera:
    """PINHOLE video camera: square pixels, principal point slightly off the image centre."""
    w, h = size
    f = round(focal_from_hfov(w, hfov_deg) * focal_scale, 3)
    return SyntheticCamera(
        "PINHOLE", w, h, (f, f, round(w / 2 + 0.004 * w, 3), round(h / 2 - 0.003 * h, 3))
    )


def picture_camera(size: tuple[int, int], hfov_deg: float, variant: int) -> SyntheticCamera:
    """OPENCV picture camera with a real radial and tangential distortion (k1, k2, p1, p2)."""
    w, h = size
    f = focal_from_hfov(w, hfov_deg) * (1.0, 1.12)[variant]
    k1, k2, p1, p2 = ((-0.06, 0.025, 0.0006, -0.0004), (-0.035, 0.012, -0.0003, 0.0005))[variant]
    return SyntheticCamera(
        "OPENCV",
        w,
        h,
        (
            round(f, 3),
            round(f * 1.0008, 3),
            round(w / 2 - 0.006 * w, 3),
            round(h / 2 + 0.005 * h, 3),
            k1,
            k2,
            p1,
            p2,
        ),
    )
