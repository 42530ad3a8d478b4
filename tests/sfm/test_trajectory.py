from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rdc.sfm.trajectory import FilterSettings, filter_trajectory
from tests.sfm.video_fixtures import truth_trajectory


def test_injected_outliers_are_dropped_and_interpolated_near_the_truth() -> None:
    n = 300
    t, centres, quats = truth_trajectory(n)
    rng = np.random.default_rng(1)
    observed_c = centres + rng.normal(0, 0.001, centres.shape)
    observed_q = quats.copy()
    observed_q[::5] *= -1
    position_outliers = [30, 31, 120, 200, 201, 202, 260]
    observed_c[position_outliers] += rng.normal(0, 0.3, (len(position_outliers), 3))
    rotation_outliers = [75, 180]
    observed_q[rotation_outliers] = (
        Rotation.from_quat(quats[rotation_outliers]) * Rotation.from_rotvec([[0.05, 0, 0]] * 2)
    ).as_quat()
    missing = [0, 1, 2, 50, 51, 52, 53, 299]
    observed_c[missing] = np.nan
    observed_q[missing] = np.nan

    result = filter_trajectory(t, observed_c, observed_q)

    injected = sorted(position_outliers + rotation_outliers)
    assert list(np.flatnonzero(result.rejected)) == injected
    assert list(np.flatnonzero(result.interpolated)) == sorted([*injected, 50, 51, 52, 53])
    # never extrapolated: the first frames and the last one stay unlocalized
    assert not result.localized[[0, 1, 2, 299]].any()
    error = np.linalg.norm(result.centres - centres, axis=1)
    assert np.nanmax(error[result.interpolated]) < 0.05
    angles = (
        Rotation.from_quat(result.quats_xyzw[3:299]).inv() * Rotation.from_quat(quats[3:299])
    ).magnitude()
    assert angles.max() < np.radians(0.1)


def test_kept_frames_keep_their_pose() -> None:
    t, centres, quats = truth_trajectory(90)
    result = filter_trajectory(t, centres, quats)
    assert not result.rejected.any() and not result.interpolated.any()
    np.testing.assert_allclose(result.centres, centres)
    same = np.abs(np.sum(result.quats_xyzw * quats, axis=1))
    np.testing.assert_allclose(same, 1.0, atol=1e-12)


def test_thresholds_decide() -> None:
    t, centres, quats = truth_trajectory(90)
    shifted = centres.copy()
    shifted[45] += [0.02, 0, 0]
    assert filter_trajectory(t, shifted, quats).rejected[45]
    loose = FilterSettings(threshold_t=0.05)
    assert not filter_trajectory(t, shifted, quats, loose).rejected.any()


def test_too_few_frames_are_left_alone() -> None:
    t, centres, quats = truth_trajectory(4)
    result = filter_trajectory(t, centres, quats)
    np.testing.assert_allclose(result.centres, centres)


def test_bad_shapes_and_times_are_refused() -> None:
    t, centres, quats = truth_trajectory(10)
    with pytest.raises(ValueError, match="expected"):
        filter_trajectory(t, centres[:5], quats)
    with pytest.raises(ValueError, match="increasing"):
        filter_trajectory(t[::-1].copy(), centres, quats)
