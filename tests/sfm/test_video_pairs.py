"""Step 6's pairs of a video's new frames: the next frames, the registered frames nearest in
time, and registered images of other folders from the priors (`rdc.sfm.video_pairs`)."""

from __future__ import annotations

import math

import numpy as np
import pycolmap
import pytest

from rdc.sfm.pairs import ImagePrior
from rdc.sfm.video_pairs import (
    CHUNK_PAIRING,
    FramePairing,
    frame_pairs,
    registered_views,
)

HFOV = math.radians(70)
DOWN = np.array([0.0, 0.0, -1.0])


def _frame(i: int, video: str = "Videos/640x360/v") -> str:
    return f"{video}/v_{i:05d}.jpg"


def _view(x: float, direction: np.ndarray | None = DOWN) -> ImagePrior:
    return ImagePrior(np.array([x, 0.0, 30.0]), direction, HFOV)


def test_each_new_frame_gets_the_next_frames_and_the_registered_ones_around_it() -> None:
    # frames 0..20 of a video; 0, 10 and 20 registered (the low-fps ones)
    registered = {_frame(i): _view(float(i)) for i in (0, 10, 20)}
    new = [_frame(i) for i in range(21) if i % 10]
    pairs = set(frame_pairs(new, registered, {}, FramePairing(sequential=2, around=1)))
    # frame 4: its next two frames, the two it is next of, and the registered frames
    # before (0) and after (10) it
    partners = {a if b == _frame(4) else b for a, b in pairs if _frame(4) in (a, b)}
    assert partners == {_frame(i) for i in (2, 3, 5, 6, 0, 10)}
    # frame 9's next frames are 10 (registered) and 11: a pair is never listed twice
    assert (_frame(9), _frame(10)) in pairs and (_frame(9), _frame(11)) in pairs
    # registered images are not paired with each other: they are matched already
    assert not [p for p in pairs if p[0] in registered and p[1] in registered]
    assert all(a < b for a, b in pairs)
    # about 4 pairs a frame, where sequential matching with loop detection made 12
    assert len(pairs) <= 4 * len(new)


def test_more_registered_frames_around_and_the_ends_of_the_video() -> None:
    registered = {_frame(i): _view(float(i)) for i in (0, 5, 10, 15)}
    new = [_frame(i) for i in (1, 12, 18)]
    pairs = set(frame_pairs(new, registered, {}, FramePairing(sequential=0, around=2)))
    partners = {n: {a if b == n else b for a, b in pairs if n in (a, b)} for n in new}
    assert partners[_frame(1)] == {_frame(0), _frame(5), _frame(10)}
    assert partners[_frame(12)] == {_frame(5), _frame(10), _frame(15)}
    assert partners[_frame(18)] == {_frame(10), _frame(15)}


def test_other_folders_come_from_the_priors_only() -> None:
    # the video's new frame over x = 0, looking down; pictures at x = 0..90 looking down,
    # and one far away looking at the frame's ground from the side
    registered = {f"pics/p{k}.jpg": _view(10.0 * k) for k in range(10)}
    side = np.array([-1.0, 0.0, -0.3]) / np.hypot(1, 0.3)
    registered["pics/oblique.jpg"] = ImagePrior(np.array([90.0, 0.0, 27.0]), side, HFOV)
    new = [_frame(0)]
    without_priors = frame_pairs(new, registered, {}, FramePairing(1, 1, nearest=2, views=2))
    assert without_priors == []
    priors = {_frame(0): _view(0.0)}
    nearest = set(frame_pairs(new, registered, priors, FramePairing(0, 0, nearest=2)))
    assert nearest == {(_frame(0), "pics/p0.jpg"), (_frame(0), "pics/p1.jpg")}
    views = set(frame_pairs(new, registered, priors, FramePairing(0, 0, nearest=0, views=1)))
    # parallel nadir axes never meet: the oblique view is the only converging one
    assert views == {(_frame(0), "pics/oblique.jpg")}
    # no direction: no converging views, the nearest still
    no_direction = {_frame(0): _view(0.0, None)}
    assert frame_pairs(new, registered, no_direction, FramePairing(0, 0, views=3)) == []


def test_another_videos_frames_are_not_its_time_neighbours() -> None:
    registered = {_frame(i, "Videos/640x360/w"): _view(float(i)) for i in range(5)}
    registered[_frame(0)] = _view(0.0)
    pairs = frame_pairs([_frame(1)], registered, {}, CHUNK_PAIRING)
    assert pairs == [(_frame(0), _frame(1))]


def test_registered_views_are_the_models_poses() -> None:
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 360)
    )
    # a camera at (-1, -2, -3) looking along +z (the identity rotation)
    pose = pycolmap.Rigid3d(pycolmap.Rotation3d(), np.array([1.0, 2.0, 3.0]))
    for image_id in (1, 2):
        image = pycolmap.Image(name=f"im{image_id}.jpg", camera_id=1, image_id=image_id)
        rec.add_image_with_trivial_frame(image, pose)
    rec.deregister_frame(2)
    views = registered_views(rec)
    assert list(views) == ["im1.jpg"]
    np.testing.assert_allclose(views["im1.jpg"].position, [-1.0, -2.0, -3.0])
    np.testing.assert_allclose(views["im1.jpg"].direction, [0.0, 0.0, 1.0])
    assert views["im1.jpg"].hfov_rad == pytest.approx(2 * math.atan(320 / 500))
