"""Projection and pixel rays against pycolmap's own camera models, every one of them."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from rdc.gt.camera import (
    camera_rays,
    pixel_centres,
    pixel_of,
    point_pixels,
    project_points,
    rescaled_camera,
)
from rdc.media.cameras import camera_model_names

WIDTH, HEIGHT = 64, 48


def _camera(model: str) -> pycolmap.Camera:
    """A camera of `model` with pycolmap's default parameters plus small distortion."""
    camera = pycolmap.Camera.create_from_model_name(1, model, 40.0, WIDTH, HEIGHT)
    params = np.array(camera.params, dtype=np.float64)
    names = [n.strip() for n in camera.params_info.split(",")]
    for i, name in enumerate(names):
        if name.startswith("k"):
            params[i] = 0.02 if name in ("k1", "k") else 0.005
        elif name.startswith(("p", "s")):
            params[i] = 0.001
    camera.params = params
    return camera


def test_every_model_is_covered() -> None:
    assert len(camera_model_names()) >= 18
    assert "INVALID" not in camera_model_names()


@pytest.mark.parametrize("model", camera_model_names())
def test_projection_matches_pycolmap_point_by_point(model: str) -> None:
    camera = _camera(model)
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3))
    points[:, 2] = np.abs(points[:, 2]) + 0.5
    points[:5, 2] = -1.0  # behind: no projection
    uv = project_points(camera, points)
    for point, got in zip(points, uv, strict=True):
        expected = camera.img_from_cam(point)
        if expected is None or not np.isfinite(expected).all():
            assert not np.isfinite(got).all()
        else:
            np.testing.assert_allclose(got, np.ravel(expected), rtol=0, atol=1e-9)


@pytest.mark.parametrize("model", camera_model_names())
def test_pixel_rays_project_back_to_pixel_centres(model: str) -> None:
    camera = _camera(model)
    rays = camera_rays(camera)
    assert len(rays.pixels) >= 0.5 * WIDTH * HEIGHT  # a spherical model sees behind too
    assert rays.focal_px > 0
    np.testing.assert_allclose(rays.directions[:, 2], 1.0)
    uv = project_points(camera, rays.directions.astype(np.float64))
    centres = pixel_centres(WIDTH, HEIGHT)[rays.pixels]
    finite = np.isfinite(uv).all(axis=1)
    assert finite.mean() > 0.99
    np.testing.assert_allclose(uv[finite], centres[finite], atol=1e-3)
    index, inside = pixel_of(uv[finite], WIDTH, HEIGHT)
    assert inside.all()
    np.testing.assert_array_equal(index, rays.pixels[finite])


@pytest.mark.parametrize("model", camera_model_names())
def test_point_pixels_are_colmaps_projection_pixels(model: str) -> None:
    camera = _camera(model)
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.5, 1.5, size=(20_000, 3)).astype(np.float32)
    points[:, 2] = rng.uniform(0.5, 4.0, len(points))
    index, inside = point_pixels(camera, *points.T)
    uv = project_points(camera, points.astype(np.float64))
    expected_index, expected_inside = pixel_of(uv, WIDTH, HEIGHT)
    # float32 pinhole projection: the same pixel but within 1e-3 px of a pixel's edge
    with np.errstate(invalid="ignore"):
        clear = (np.abs(uv - np.round(uv)) > 1e-3).all(axis=1)
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(inside[clear], expected_inside[clear])
    both = clear & inside
    np.testing.assert_array_equal(index[both], expected_index[both])
    assert inside.mean() > 0.2
    if model != "EQUIRECTANGULAR":  # which sees every direction
        assert inside.mean() < 0.9  # the points straddle the image's border


def test_pixel_convention_top_left_centre_is_half() -> None:
    uv = np.array([[0.5, 0.5], [0.0, 0.0], [63.999, 47.999], [64.0, 1.0], [-0.001, 3.0]])
    index, inside = pixel_of(uv, WIDTH, HEIGHT)
    assert inside.tolist() == [True, True, True, False, False]
    assert index[:3].tolist() == [0, 0, WIDTH * HEIGHT - 1]
    _, inside = pixel_of(np.array([[np.nan, 1.0]]), WIDTH, HEIGHT)
    assert not inside.any()


def test_rescaled_camera_keeps_the_projection_of_scaled_pixels() -> None:
    camera = _camera("OPENCV")
    half = rescaled_camera(camera, rescale=0.5)
    assert (half.width, half.height) == (32, 24)
    point = np.array([[0.3, -0.2, 2.0]])
    np.testing.assert_allclose(project_points(half, point), 0.5 * project_points(camera, point))
    narrow = rescaled_camera(camera, rescale=0.5, width=16)
    assert (narrow.width, narrow.height) == (16, 12)
    assert rescaled_camera(camera).params.tolist() == camera.params.tolist()
