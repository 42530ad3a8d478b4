"""The coordinate-frame conversions of docs/formats.md (`rdc.frames`)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rdc import frames


def _random_rotations(n: int, seed: int = 0) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


def test_contract_matrices() -> None:
    assert np.array_equal(frames.world2NED, [[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    assert np.array_equal(frames.NED2cam, [[0, 1, 0], [0, 0, 1], [1, 0, 0]])
    assert np.allclose(frames.WORLD_FROM_NED @ frames.NED_FROM_WORLD, np.eye(3))
    assert np.allclose(frames.BODY_FROM_CAM @ frames.CAM_FROM_BODY, np.eye(3))
    # world east is NED east, world up is NED -down; body forward is camera z
    assert np.allclose(frames.NED_FROM_WORLD @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(frames.NED_FROM_WORLD @ [0, 0, 1], [0, 0, -1])
    assert np.allclose(frames.CAM_FROM_BODY @ [1, 0, 0], [0, 0, 1])


def test_quaternion_matrix_round_trip_and_convention() -> None:
    # 90 degrees about z, scalar first
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    r = frames.quat_wxyz_to_matrix(q)
    assert np.allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    rotations = _random_rotations(20)
    quats = frames.matrix_to_quat_wxyz(rotations)
    assert quats.shape == (20, 4)
    assert np.all(quats[:, 0] >= 0)
    assert np.allclose(frames.quat_wxyz_to_matrix(quats), rotations)
    assert np.allclose(frames.quat_wxyz_to_matrix(-quats), rotations)  # sign does not matter
    assert np.allclose(frames.quat_wxyz_to_matrix(2 * quats[0]), rotations[0])  # nor the norm
    with pytest.raises(ValueError):
        frames.quat_wxyz_to_matrix([1.0, 0.0, 0.0])


def test_level_camera_looking_north_has_identity_attitude() -> None:
    # camera x = east, y = down, z = north: the body (forward, right, down) is NED itself
    cam_from_world = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    q = frames.ned_quat_from_cam_from_world(cam_from_world)
    assert np.allclose(q, [1, 0, 0, 0])
    assert np.allclose(frames.cam_from_world_from_ned_quat([1, 0, 0, 0]), cam_from_world)


def test_yaw_90_degrees_looks_east() -> None:
    q = Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True)  # NED yaw
    cam_from_world = frames.cam_from_world_from_ned_quat(q)
    # the optical axis (camera z) points east in the world frame
    assert np.allclose(cam_from_world[2], [1, 0, 0])
    assert np.allclose(cam_from_world[1], [0, 0, -1])  # image down is world down


def test_metadata_conversion_matches_the_contract_formula_and_inverts() -> None:
    rotations = _random_rotations(30, seed=1)
    q = frames.ned_quat_from_cam_from_world(rotations)
    ned_from_body = Rotation.from_quat(q, scalar_first=True).as_matrix()
    formula = frames.NED2cam @ np.swapaxes(ned_from_body, 1, 2) @ frames.world2NED
    assert np.allclose(formula, rotations)
    assert np.allclose(frames.cam_from_world_from_ned_quat(q), rotations)


def test_centre_translation_round_trip() -> None:
    rotations = _random_rotations(5, seed=2)
    centres = np.random.default_rng(0).normal(size=(5, 3)) * 10
    t = frames.translation_from_centre(rotations, centres)
    assert np.allclose(np.einsum("nij,nj->ni", rotations, centres) + t, 0)  # centre -> origin
    assert np.allclose(frames.camera_centre(rotations, t), centres)


def test_rotation_angle() -> None:
    a = _random_rotations(4, seed=3)
    b = a @ Rotation.from_euler("x", 7, degrees=True).as_matrix()
    assert np.allclose(frames.rotation_angle_deg(a, b), 7)
    assert np.allclose(frames.rotation_angle_deg(a, a), 0, atol=1e-5)
