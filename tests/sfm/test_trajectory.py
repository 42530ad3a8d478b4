from __future__ import annotations

import json
from pathlib import Path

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


def test_the_videos_own_noise_sets_the_thresholds() -> None:
    """A video localized with 1 cm of noise (from 50 m, as drones film): the original's fixed
    1 cm rejects a good share of its right frames; thresholds from its own noise reject the
    outliers alone, and say which were rejected for their rotation."""
    n = 300
    t, centres, quats = truth_trajectory(n)
    rng = np.random.default_rng(3)
    observed_c = centres + rng.normal(0, 0.01, centres.shape)
    observed_q = quats.copy()
    position_outliers, rotation_outliers = [40, 150, 151, 260], [100]
    observed_c[position_outliers] += rng.normal(0, 0.3, (len(position_outliers), 3))
    observed_q[rotation_outliers] = (
        Rotation.from_quat(quats[rotation_outliers]) * Rotation.from_rotvec([[0.05, 0, 0]])
    ).as_quat()
    fixed = filter_trajectory(t, observed_c, observed_q, FilterSettings(noise_multiple=None))
    assert fixed.rejected.sum() > 30 and fixed.threshold_t == 0.01
    own = filter_trajectory(t, observed_c, observed_q)
    assert list(np.flatnonzero(own.rejected)) == sorted(position_outliers + rotation_outliers)
    assert own.rejected_for_rotation is not None
    assert list(np.flatnonzero(own.rejected_for_rotation)) == rotation_outliers
    assert 0.02 < own.threshold_t < 0.1 and own.threshold_q == FilterSettings().threshold_q


def test_the_filter_report_reads_back_and_says_why() -> None:
    from rdc.sfm.video_model import FilterReport

    report = FilterReport(90, 88, ["a", "b", "c"], ["a", "b", "c", "d"], 0.0234, 0.005, 1)
    again = FilterReport.from_json(json.loads(json.dumps(report.to_json())))
    assert again.rejected == report.rejected and again.interpolated == report.interpolated
    assert again.threshold_t == report.threshold_t and again.rejected_for_rotation == 1
    assert again.threshold_q == pytest.approx(0.005)
    assert report.describe() == (
        "3 of 88 localized frames rejected by the trajectory filter (2 for their position, 1 "
        "for their rotation; thresholds 2.3 cm, 0.29 deg), 4 frames interpolated (no depth)"
    )


def test_the_summary_says_what_the_filter_took(tmp_path: Path) -> None:
    from rdc.layout import Layout
    from rdc.pipelines.driver import summary
    from rdc.sfm.video_model import FilterReport

    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    for stem, rejected in (("kept_all", []), ("lost_two", ["f1", "f2"])):
        models = layout.workspace.video_workspace("64x48", stem)
        models.root.mkdir(parents=True)
        report = FilterReport(10, 10, rejected, rejected, 0.01, 0.005)
        models.trajectory_filter.write_text(json.dumps(report.to_json()))
    text = summary([], 1.0, layout)
    assert "64x48/lost_two: 2 of 10 localized frames rejected by the trajectory filter" in text
    assert "kept_all" not in text
