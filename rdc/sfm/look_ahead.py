"""Step 6's next video prepared in another process while the current one is localized.

A video's registration, low-fps mapping and merging run on one core and hold Python's
lock all along (pycolmap's mapper does not release it: a thread computing features beside
a registration made 1.4 frames a second instead of 11.5), so the other core idles. When
the videos run in this process (no Dask cluster), one worker process, started once for
the step, prepares the next video meanwhile: it extracts its frames, makes their sky
masks, then OpenCV's SIFT features of its frames that the thorough scan does not hold, one
frame at a time and in the order they are needed (the low-fps frames first), into files
of a scratch folder (`rdc.sfm.opencv_sift.compute_ahead`). The video's extraction takes
them from there; a frame whose features are not begun by then is made by the extraction
itself, as without the look-ahead, and a failure of the worker only means the main
process does the work. The features are the same function's on the same image, mask and
settings: the databases hold what they would without it.
"""

from __future__ import annotations

import logging
import multiprocessing
import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from rdc.sfm.opencv_sift import SiftSettings, compute_ahead, forget_ahead

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FeaturesAhead:
    """The OpenCV features to make ahead for a video: its frames `names` under
    `image_root`, with their masks under `mask_root`."""

    image_root: Path
    names: Sequence[str]
    settings: SiftSettings
    mask_root: Path | None = None


def _one_opencv_thread() -> None:
    """The worker's OpenCV on one thread: it is there for the core the main process leaves."""
    import cv2

    cv2.setNumThreads(1)


class LookAhead:
    """One worker process preparing videos before their turn (module docstring)."""

    def __init__(self) -> None:
        self._scratch = Path(tempfile.mkdtemp(prefix="rdc_look_ahead_"))
        self._pool = ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"), initializer=_one_opencv_thread
        )
        self._frames: dict[str, Future[object]] = {}
        self._prepared: set[str] = set()

    def prepare(
        self, key: str, frames: Callable[[], object], features: FeaturesAhead | None
    ) -> None:
        """`frames()` (a picklable call making the video's frames and masks), then the
        features of `features`, on the worker after what it has already; nothing when `key`
        was prepared already."""
        if key in self._prepared:
            return
        self._prepared.add(key)
        try:
            self._frames[key] = self._pool.submit(frames)
            if features is not None:
                queued = compute_ahead(
                    self._pool,
                    features.image_root,
                    features.names,
                    features.settings,
                    self._scratch,
                    mask_root=features.mask_root,
                )
                logger.debug("%s: features of %d frames queued ahead", key, queued)
        except RuntimeError as error:  # a broken or closed pool: the main process does it
            logger.debug("%s not prepared ahead: %s", key, error)

    def wait(self, key: str) -> None:
        """Wait until `key`'s frames and masks are made, where it was prepared; a failure is
        left for the main process to meet again, with its own message."""
        future = self._frames.pop(key, None)
        if future is None:
            return
        try:
            future.result()
        except Exception as error:
            logger.debug("%s: frames prepared ahead failed (%s)", key, error)

    def close(self) -> None:
        """Stop the worker (what it has not begun is cancelled) and remove the scratch
        folder with the features not taken."""
        dropped = forget_ahead()
        for future in self._frames.values():
            future.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(self._scratch, ignore_errors=True)
        if dropped:
            logger.debug("look-ahead: the features of %d frames not taken", dropped)

    def __enter__(self) -> LookAhead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
