"""Exact COLMAP camera models: projection of points and one ray per pixel, every model.

Everything goes through pycolmap's own `Camera.img_from_cam` and
`Camera.cam_ray_from_img`, which pycolmap 4.2.1 vectorises over (N, 3) and
(N, 2) arrays, fast enough whatever the model (docs/gt_benchmark.md, "On the
procedural site"), so the distortion is COLMAP's to the last bit and no distortion
model is re-implemented here. The one exception is `point_pixels` for the two models
without distortion (a division and an affine map), done in float32 where a
frame's million points make the float64 copy and the call a tenth of step 10.

Conventions (docs/formats.md): pixel coordinates are COLMAP's, the centre of the
top-left pixel is (0.5, 0.5), so a projection `(u, v)` falls in pixel
`(floor(u), floor(v))`; camera frame x right, y down, z forward; depth is the
z coordinate in the camera frame, metres.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pycolmap

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

MIN_RAY_Z = 1e-6
"""Rays whose unit bearing has z below this (at or beyond 90 degrees off axis) have no z-depth."""


def copy_camera(camera: pycolmap.Camera) -> pycolmap.Camera:
    """An independent copy of `camera` (same id, model, size and parameters)."""
    return pycolmap.Camera(
        camera_id=camera.camera_id,
        model=camera.model,
        width=camera.width,
        height=camera.height,
        params=np.array(camera.params, dtype=np.float64),
    )


def rescaled_camera(
    camera: pycolmap.Camera, rescale: float = 1.0, width: int | None = None
) -> pycolmap.Camera:
    """A copy of `camera` for images rescaled by `rescale`, or to `width` pixels wide.

    `width` wins over `rescale`; the height follows the aspect ratio (rounded).
    Focal lengths and principal point scale with the image, as COLMAP's
    `Camera::Rescale` (and the original's `resize_colmap_cameras.py`) do.
    """
    out = copy_camera(camera)
    if width is not None:
        if width <= 0:
            raise RdcError(f"output width {width} is not positive", fix="give a width > 0")
        height = max(1, round(camera.height * width / camera.width))
        if (width, height) != (camera.width, camera.height):
            out.rescale(int(width), int(height))
        return out
    if not rescale > 0:
        raise RdcError(f"output rescale {rescale} is not positive", fix="give a factor in (0, 1]")
    if rescale != 1.0:
        out.rescale(float(rescale))
    return out


def camera_key(camera: pycolmap.Camera) -> tuple[str, int, int, bytes]:
    """A hashable key of what a camera's rays depend on (model, size, parameters)."""
    params = np.asarray(camera.params, dtype=np.float64)
    return (camera.model_name, int(camera.width), int(camera.height), params.tobytes())


def project_points(camera: pycolmap.Camera, points_cam: np.ndarray) -> np.ndarray:
    """(N, 2) float64 pixel coordinates of (N, 3) points in the camera frame (metres).

    Exactly COLMAP's `img_from_cam` with its cheirality check: points that the
    model cannot project (behind the camera, outside a fisheye's domain) get NaN.
    """
    points_cam = np.ascontiguousarray(points_cam, dtype=np.float64)
    if points_cam.ndim != 2 or points_cam.shape[1] != 3:
        raise ValueError(f"{points_cam.shape=} but expected (N, 3).")
    if len(points_cam) == 0:
        return np.empty((0, 2), dtype=np.float64)
    return np.asarray(camera.img_from_cam(points_cam), dtype=np.float64)


def pixel_of(uv: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(row-major pixel index (N,) int64, inside mask (N,)) of (N, 2) COLMAP pixel coordinates.

    A coordinate `(u, v)` lies in pixel column `floor(u)`, row `floor(v)`
    (pixel centres at half-integers); NaN and outside coordinates are not inside.
    """
    return pixel_index(uv[:, 0], uv[:, 1], width, height)


def pixel_index(
    u: np.ndarray, v: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """`pixel_of` for the coordinates given apart, (N,) each."""
    with np.errstate(invalid="ignore"):  # NaN and huge values: outside, their index unused
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        # inside, coordinates are non-negative: truncation is the floor
        index = v.astype(np.int64) * width + u.astype(np.int64)
    index[~inside] = 0
    return index, inside


PINHOLE_MODELS = frozenset({"SIMPLE_PINHOLE", "PINHOLE"})


def point_pixels(
    camera: pycolmap.Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`pixel_of(project_points(camera, points))` for points in front of the camera given by
    their camera-frame coordinates, (N,) each, metres.

    The pinhole models in float32: the pixel COLMAP's float64 projection gives,
    except for points within about 1e-4 pixel of a pixel's edge (3x faster on a
    frame's million points); every other model through `project_points`.
    """
    width, height = int(camera.width), int(camera.height)
    if camera.model_name not in PINHOLE_MODELS:
        uv = project_points(camera, np.stack([x, y, z], axis=1))
        return pixel_of(uv, width, height)
    params = np.asarray(camera.params, dtype=np.float32)
    fx, fy, cx, cy = params[[0, 0, 1, 2]] if len(params) == 3 else params
    with np.errstate(divide="ignore", invalid="ignore"):  # z = 0: inf or NaN, outside
        inverse_z = np.float32(1) / np.asarray(z, dtype=np.float32)
        u = np.asarray(x, dtype=np.float32) * inverse_z
        u *= fx
        u += cx
        v = np.asarray(y, dtype=np.float32) * inverse_z
        v *= fy
        v += cy
    return pixel_index(u, v, width, height)


def pixel_centres(width: int, height: int) -> np.ndarray:
    """(H * W, 2) float64 COLMAP coordinates of every pixel centre, row-major."""
    u = np.arange(width, dtype=np.float64) + 0.5
    v = np.arange(height, dtype=np.float64) + 0.5
    grid = np.empty((height, width, 2), dtype=np.float64)
    grid[:, :, 0] = u[None, :]
    grid[:, :, 1] = v[:, None]
    return grid.reshape(-1, 2)


@dataclass(frozen=True)
class CameraRays:
    """The rays through every pixel centre of one camera, in the camera frame.

    Attributes:
        width, height: image size, pixels.
        pixels: (P,) int64 row-major indices of the pixels whose ray has a
            positive z (every pixel of a perspective camera).
        directions: (P, 3) float32 ray directions scaled to z = 1, so that a
            ray parameter t is the z-depth of the point it reaches (metres).
        bounds: (x_min, x_max, y_min, y_max) of the rays' normalized
            coordinates x/z, y/z, widened by a margin; None when some pixel
            looks at or beyond 90 degrees off axis (no bounded frustum).
        focal_px: mean focal length, pixels (the size of a pixel at depth d is d / focal_px;
            for a spherical model, pixels per radian).
    """

    width: int
    height: int
    pixels: np.ndarray
    directions: np.ndarray
    bounds: tuple[float, float, float, float] | None
    focal_px: float

    @property
    def num_pixels(self) -> int:
        return self.width * self.height


def camera_rays(camera: pycolmap.Camera, margin_px: float = 2.0) -> CameraRays:
    """The `CameraRays` of `camera`: `cam_ray_from_img` of every pixel centre, distortion included.

    `margin_px` widens the normalized bounds (for frustum culling) by that many
    pixels at the focal length, plus 1 % of their span.
    """
    width, height = int(camera.width), int(camera.height)
    rays = np.asarray(camera.cam_ray_from_img(pixel_centres(width, height)), dtype=np.float64)
    with np.errstate(invalid="ignore"):
        forward = np.isfinite(rays).all(axis=1) & (rays[:, 2] > MIN_RAY_Z)
    pixels = np.flatnonzero(forward).astype(np.int64)
    directions = rays[forward] / rays[forward, 2:3]
    focal = float(camera.mean_focal_length())
    if not focal > 0:  # a spherical model (EQUIRECTANGULAR): pixels per radian
        focal = width / (2 * np.pi)
    bounds: tuple[float, float, float, float] | None = None
    if len(pixels) == width * height and len(pixels) > 0:
        x_min, y_min = directions[:, :2].min(axis=0)
        x_max, y_max = directions[:, :2].max(axis=0)
        pad_x = 0.01 * (x_max - x_min) + margin_px / focal
        pad_y = 0.01 * (y_max - y_min) + margin_px / focal
        bounds = (
            float(x_min - pad_x),
            float(x_max + pad_x),
            float(y_min - pad_y),
            float(y_max + pad_y),
        )
    elif len(pixels) < width * height:
        logger.info(
            "camera %s %dx%d: %d pixels look 90 degrees or more off axis and get no depth",
            camera.model_name,
            width,
            height,
            width * height - len(pixels),
        )
    return CameraRays(
        width=width,
        height=height,
        pixels=pixels,
        directions=np.ascontiguousarray(directions, dtype=np.float32),
        bounds=bounds,
        focal_px=focal,
    )


def pose_matrix(cam_from_world: pycolmap.Rigid3d | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) float64 of a `cam_from_world` pose: x_cam = R @ x_world + t."""
    matrix = (
        np.asarray(cam_from_world.matrix(), dtype=np.float64)
        if isinstance(cam_from_world, pycolmap.Rigid3d)
        else np.asarray(cam_from_world, dtype=np.float64)
    )
    if matrix.shape not in ((3, 4), (4, 4)):
        raise ValueError(f"{matrix.shape=} but expected (3, 4) or (4, 4).")
    return matrix[:3, :3].copy(), matrix[:3, 3].copy()
