"""Frustum culling of the block index, and the occlusion-boundary band."""

from __future__ import annotations

import numpy as np
import pycolmap

from rdc.gt.boundary import boundary_mask, sliding_extreme
from rdc.gt.camera import camera_rays, pixel_of, project_points
from rdc.gt.spatial_index import BlockIndex, Frustum
from tests.gt.demo_scene import look_at


def test_culling_keeps_every_point_that_projects_into_the_image() -> None:
    rng = np.random.default_rng(0)
    xyz = rng.uniform([-50, -50, 0], [50, 50, 10], size=(200_000, 3)).astype(np.float32)
    index = BlockIndex(xyz, points_per_block=500)
    assert index.num_blocks > 100 and len(index) == len(xyz)
    camera = pycolmap.Camera(
        model="OPENCV", width=160, height=120, params=[100, 100, 80, 60, -0.1, 0.01, 0, 0]
    )
    pose = look_at(np.array([0.0, -40.0, 20.0]), np.array([5.0, 0.0, 0.0]))
    rays = camera_rays(camera)
    frustum = Frustum(pose[:, :3], pose[:, 3], 0.1, 60.0, rays.bounds)
    selected = index.points_in(frustum)
    assert len(selected) < 0.5 * len(xyz)  # culling works

    def seen(points: np.ndarray) -> np.ndarray:
        cam = points.astype(np.float64) @ pose[:, :3].T + pose[:, 3]
        ok = (cam[:, 2] > 0.1) & (cam[:, 2] < 60.0)
        _, inside = pixel_of(project_points(camera, cam), 160, 120)
        return points[ok & inside]

    expected = {tuple(p) for p in seen(index.xyz)}
    assert expected <= {tuple(p) for p in seen(selected)}
    assert len(expected) > 1000


def test_sliding_extreme_is_a_square_filter() -> None:
    a = np.random.default_rng(1).random((30, 40)).astype(np.float32)
    got = sliding_extreme(a, 2, take_min=True)
    padded = np.pad(a, 2, constant_values=np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, (5, 5))
    np.testing.assert_array_equal(got, windows.min(axis=(2, 3)))


def test_boundary_band_marks_both_sides_of_an_edge_and_spares_slopes() -> None:
    height, width, focal = 40, 60, 50.0
    occlusion = np.full((height, width), 20.0, dtype=np.float32)
    occlusion[:, :30] = 10.0  # a foreground wall on the left half
    slope = np.linspace(15.0, 16.0, height, dtype=np.float32)[:, None]  # a gentle ramp
    occlusion[:, 45:] = slope
    depth = occlusion.copy()
    mask = boundary_mask(depth, occlusion, radius_m=0.5, focal_px=focal)
    # the band is measured at the nearer side's depth: 0.5 m at 10 m is 2.5 -> 3 px each side
    assert mask[:, 27:33].all() and not mask[:, :27].any() and not mask[:, 33:43].any()
    # at the 20 m / 15 m step: 0.5 m at 15 m is 1.7 -> 2 px each side
    assert mask[:, 43:47].all()
    assert not mask[:, 47:].any()  # the ramp itself is continuous
    for method in ("gather", "filter"):
        np.testing.assert_array_equal(
            boundary_mask(depth, occlusion, 0.5, focal, method=method), mask
        )
    assert not boundary_mask(depth, occlusion, 0.0, focal).any()
