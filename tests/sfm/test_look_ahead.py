"""Step 6's look-ahead (`rdc.sfm.look_ahead`): frames and features made in another process
and taken by the extraction, the very features it would make itself."""

from __future__ import annotations

import functools
import logging
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from rdc.sfm.backend import ExtractionOptions
from rdc.sfm.look_ahead import FeaturesAhead, LookAhead, WorkerProcess
from rdc.sfm.opencv_sift import SiftSettings, compute_ahead, forget_ahead, sift_features
from rdc.sfm.pycolmap_backend import PycolmapBackend
from tests.sfm.test_opencv_sift import textured

SETTINGS = SiftSettings(first_octave=-1)


def stored_features(database: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    with pycolmap.Database.open(database) as db:
        image = db.read_image_with_name(name)
        return db.read_keypoints(image.image_id), db.read_descriptors(image.image_id).data


def test_features_made_ahead_are_taken_and_are_the_extractions_own(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    root = tmp_path / "images"
    (root / "video").mkdir(parents=True)
    images = {f"video/{i}.png": textured((320, 240), i) for i in range(3)}
    names = list(images)
    for name in names[1:]:
        cv2.imwrite(str(root / name), images[name])
    with LookAhead() as look_ahead:
        # the first frame is written by the worker, then the features made there
        frames = functools.partial(cv2.imwrite, str(root / names[0]), images[names[0]])
        look_ahead.prepare("video", frames, FeaturesAhead(root, names, SETTINGS))
        look_ahead.wait("video")
        assert all((root / name).is_file() for name in names)
        look_ahead.join()  # every frame's features made: all are taken
        database = tmp_path / "db.db"
        with caplog.at_level(logging.DEBUG, logger="rdc.sfm.opencv_sift"):
            PycolmapBackend().extract_features(
                database, root, names, ExtractionOptions(opencv=True, first_octave=-1)
            )
    assert "3 images (3 made ahead)" in caplog.text
    for name, image in images.items():
        keypoints, descriptors = stored_features(database, name)
        expected = sift_features(image, SETTINGS)
        assert np.array_equal(keypoints, expected.keypoints)
        assert np.array_equal(descriptors, expected.descriptors)


def test_features_not_begun_are_made_by_the_extraction(tmp_path: Path) -> None:
    """A pool that never runs what it is given (shut down): the extraction cancels the
    queued work and makes the features itself, with another image's settings untouched."""
    root = tmp_path / "images"
    root.mkdir()
    image = textured((320, 240), 7)
    cv2.imwrite(str(root / "a.png"), image)

    class Idle:
        """An executor whose futures are never begun."""

        def submit(self, *args: object, **kwargs: object) -> object:
            from concurrent.futures import Future

            return Future()

    assert compute_ahead(Idle(), root, ["a.png"], SETTINGS, tmp_path) == 1  # type: ignore[arg-type]
    assert compute_ahead(Idle(), root, ["a.png"], SETTINGS, tmp_path) == 0  # queued already
    database = tmp_path / "db.db"
    PycolmapBackend().extract_features(
        database, root, ["a.png"], ExtractionOptions(opencv=True, first_octave=-1)
    )
    keypoints, _ = stored_features(database, "a.png")
    assert np.array_equal(keypoints, sift_features(image, SETTINGS).keypoints)
    assert forget_ahead() == 0  # taken (cancelled), nothing left


def test_a_failed_preparation_is_left_to_the_main_process() -> None:
    with LookAhead() as look_ahead:
        # a call that fails in the worker (a None cannot take that shape)
        look_ahead.prepare("video", functools.partial(np.reshape, None, (2, 2)), None)
        look_ahead.wait("video")  # does not raise: the main process meets it again
        look_ahead.wait("another")  # never prepared: nothing to wait for


def test_the_worker_does_not_run_the_main_script_again(tmp_path: Path) -> None:
    """A script without `if __name__ == "__main__"` runs once: the worker is a new
    interpreter on `serve`, not a multiprocessing child importing the main module."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from rdc.sfm.look_ahead import WorkerProcess\n"
        "print('main ran', flush=True)\n"
        "worker = WorkerProcess()\n"
        "print(worker.submit(abs, -3).result(), flush=True)\n"
        "worker.shutdown()\n"
    )
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    assert out.split() == ["main", "ran", "3"]


def test_a_worker_that_dies_fails_its_calls_and_takes_no_more() -> None:
    worker = WorkerProcess()
    try:
        assert worker.submit(divmod, 7, 2).result() == (3, 1)
        with pytest.raises(RuntimeError, match="ZeroDivisionError"):
            worker.submit(divmod, 1, 0).result()  # an error in a call: the worker goes on
        assert worker.submit(abs, -1).result() == 1
        with pytest.raises(RuntimeError, match="worker failed"):
            worker.submit(os._exit, 3).result()
        with pytest.raises(RuntimeError, match="closed"):
            worker.submit(abs, -1)
    finally:
        worker.shutdown()
