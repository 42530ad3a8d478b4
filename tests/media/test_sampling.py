"""Optimal sampling, low-fps frames and chunks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from rdc.media.sampling import (
    canonical_quaternions,
    chunk_of_frames,
    chunk_ranges,
    lowfps_mask,
    optimal_sample,
    sampling_features,
    separate_groups,
)


def test_hovering_gives_one_frame_and_motion_the_rest() -> None:
    hover = np.zeros((500, 3))  # a drone still for 500 frames
    line = np.stack([np.linspace(1, 100, 99), np.zeros(99), np.zeros(99)], axis=1)
    chosen = optimal_sample(np.concatenate([hover, line]), 50)
    assert np.count_nonzero(chosen < 500) <= 1
    assert len(chosen) >= 45


def test_weights_pull_samples_to_better_frames() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 100, size=(4000, 3))
    weights = np.where(points[:, 0] < 50, 10.0, 1.0)
    chosen = optimal_sample(points, 100, weights)
    assert np.count_nonzero(points[chosen, 0] < 50) > 60


def test_65k_frames_into_1000_clusters_cover_the_flight() -> None:
    rng = np.random.default_rng(1)
    t = np.linspace(0, 60, 65_000)
    xyz = np.stack([100 * np.cos(t / 5), 80 * np.sin(t / 7), 20 + 5 * np.sin(t)], axis=1)
    q = canonical_quaternions(rng.normal(size=(65_000, 4)))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    weights = rng.choice([3840 * 2160 / 30, 1280 * 720 / 120], 65_000)
    started = time.perf_counter()
    chosen = optimal_sample(sampling_features(xyz, q, 1.0), 1000, weights)
    elapsed = time.perf_counter() - started
    assert 900 <= len(chosen) <= 1000
    distance, _ = cKDTree(xyz[chosen]).query(xyz)
    assert distance.max() < 10.0
    print(f"65k -> {len(chosen)} frames in {elapsed:.2f} s")


def test_quaternion_sign_does_not_matter() -> None:
    q = np.array([[0.5, 0.5, 0.5, 0.5], [-0.5, -0.5, -0.5, -0.5]])
    features = sampling_features(np.zeros((2, 3)), q, 2.0)
    np.testing.assert_allclose(features[0], features[1])
    unknown = sampling_features(np.zeros((1, 3)), np.full((1, 4), np.nan), 2.0)
    np.testing.assert_array_equal(unknown, np.zeros((1, 6)))


def test_relative_videos_are_set_apart() -> None:
    xyz = np.array([[0.0, 0, 0], [10, 0, 0], [0, 0, 0], [5, 0, 0], [0, 0, 0], [3, 0, 0]])
    moved = separate_groups(xyz, np.array([0, 0, 1, 1, 2, 2]))
    np.testing.assert_array_equal(moved[:2], xyz[:2])
    assert moved[2, 0] > 10 + 20 and moved[4, 0] > moved[3, 0] + 20
    assert moved[3, 0] - moved[2, 0] == pytest.approx(5)


def test_lowfps_takes_the_first_frame_of_each_second() -> None:
    time_us = np.arange(95) * 1e6 / 30
    mask = lowfps_mask(time_us, 1)
    np.testing.assert_array_equal(np.flatnonzero(mask), [0, 30, 60, 90])
    assert np.count_nonzero(lowfps_mask(time_us, 2)) == 7


def test_chunks_overlap_by_num_neighbours() -> None:
    ranges = chunk_ranges(25, 10, 3)
    assert ranges == [(0, 11), (8, 20), (17, 25)]
    owner = chunk_of_frames(ranges, 25)
    assert owner.tolist() == [0] * 8 + [1] * 9 + [2] * 8
    assert chunk_ranges(10, 10, 3) == [(0, 10)]
    assert chunk_ranges(0, 10, 3) == []
