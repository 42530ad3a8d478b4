"""Coordinate-frame conversions of `docs/formats.md`, defined once for the whole project.

Frames (see `docs/formats.md`):

- world: system CRS (x east, y north, z up) minus the centroid, metres.
- camera (COLMAP): x right, y down, z forward; poses are `cam_from_world`
  (`X_cam = R @ X_world + t`).
- body (video metadata): x forward (optical axis), y right, z down.
- NED: x north, y east, z down.

Quaternions are `(qw, qx, qy, qz)` (scalar first) everywhere, as COLMAP and the
metadata CSV write them; the helpers here convert them with
`scipy.spatial.transform.Rotation` and return the canonical sign (`qw >= 0`).
All functions accept a single item or a stack (`(..., 4)` quaternions,
`(..., 3, 3)` matrices).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]

#: `world2NED` of docs/formats.md: maps world (east, north, up) axes to NED (north, east, down).
NED_FROM_WORLD: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: Its inverse (it is its own inverse: a swap of x, y and a flip of z).
WORLD_FROM_NED: FloatArray = NED_FROM_WORLD.T.copy()
#: `NED2cam` of docs/formats.md: maps body axes (forward, right, down) to COLMAP camera axes
#: (right, down, forward), i.e. it is `cam_from_body`.
CAM_FROM_BODY: FloatArray = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
BODY_FROM_CAM: FloatArray = CAM_FROM_BODY.T.copy()

#: The names docs/formats.md uses.
world2NED = NED_FROM_WORLD
NED2cam = CAM_FROM_BODY


def quat_wxyz_to_matrix(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrices `(..., 3, 3)` from quaternions `(..., 4)` given as (qw, qx, qy, qz).

    The quaternion need not be normalised.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f"{q.shape=} but expected (..., 4) quaternions (qw, qx, qy, qz)")
    flat = q.reshape(-1, 4)
    matrices = Rotation.from_quat(flat, scalar_first=True).as_matrix()
    return matrices.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat_wxyz(rotation: ArrayLike) -> FloatArray:
    """Quaternions `(..., 4)` as (qw, qx, qy, qz) with `qw >= 0` from rotation matrices."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"{r.shape=} but expected (..., 3, 3) rotation matrices")
    flat = r.reshape(-1, 3, 3)
    quats = Rotation.from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return quats.reshape(*r.shape[:-2], 4)


def cam_from_world_from_ned_quat(q_body_to_ned_wxyz: ArrayLike) -> FloatArray:
    """COLMAP `cam_from_world` rotation from a metadata quaternion (rotation body -> NED).

    `R_cam_from_world = NED2cam @ R(q)^T @ world2NED` (docs/formats.md).
    """
    ned_from_body = quat_wxyz_to_matrix(q_body_to_ned_wxyz)
    body_from_ned = np.swapaxes(ned_from_body, -1, -2)
    return CAM_FROM_BODY @ body_from_ned @ NED_FROM_WORLD


def ned_quat_from_cam_from_world(cam_from_world: ArrayLike) -> FloatArray:
    """Metadata quaternion (rotation body -> NED, qw >= 0) from a `cam_from_world` rotation.

    The inverse of `cam_from_world_from_ned_quat`:
    `R(q) = world2NED @ R_cam_from_world^T @ NED2cam`.
    """
    r = np.asarray(cam_from_world, dtype=np.float64)
    ned_from_body = NED_FROM_WORLD @ np.swapaxes(r, -1, -2) @ CAM_FROM_BODY
    return matrix_to_quat_wxyz(ned_from_body)


def camera_centre(cam_from_world_r: ArrayLike, cam_from_world_t: ArrayLike) -> FloatArray:
    """Camera centre(s) in world frame, `C = -R^T t`, from `cam_from_world` (R `(...,3,3)`, t)."""
    r = np.asarray(cam_from_world_r, dtype=np.float64)
    t = np.asarray(cam_from_world_t, dtype=np.float64)
    return -np.einsum("...ji,...j->...i", r, t)


def translation_from_centre(cam_from_world_r: ArrayLike, centre_world: ArrayLike) -> FloatArray:
    """`cam_from_world` translation `t = -R C` from the rotation and the camera centre."""
    r = np.asarray(cam_from_world_r, dtype=np.float64)
    c = np.asarray(centre_world, dtype=np.float64)
    return -np.einsum("...ij,...j->...i", r, c)


def rotation_angle_deg(rotation_a: ArrayLike, rotation_b: ArrayLike) -> FloatArray:
    """Angle in degrees of the rotation `A^T @ B` between two (stacks of) rotation matrices."""
    a = np.asarray(rotation_a, dtype=np.float64)
    b = np.asarray(rotation_b, dtype=np.float64)
    trace = np.einsum("...ij,...ij->...", a, b)  # trace(A^T B)
    cos = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def similarity_scale(matrix: ArrayLike) -> float:
    """The scale `s` of a 4 x 4 (or 3 x 3) similarity `s R | t`: the cube root of the
    determinant of its 3 x 3 part (negative for a mirror)."""
    linear = np.asarray(matrix, dtype=np.float64)[:3, :3]
    return float(np.cbrt(np.linalg.det(linear)))
