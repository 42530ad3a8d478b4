"""Step 6's next video prepared in another process while the current one is localized.

A video's registration, low-fps mapping and merging run on one core, and pycolmap's
mapper holds Python's lock meanwhile: a thread computing features beside a registration
computed frames at about an eighth of its rate alone (docs/sfm_profile.md, "Step 6's
next video beside its registration"), so the other core idled. When the videos run in
this process (no Dask cluster), one worker process (`WorkerProcess`, a new interpreter),
started once for the step, prepares the next video from the moment the current one's
registration begins (started earlier, it only took the cores from the matching and the
extraction):

1. it extracts the frames and makes their sky masks;
2. it makes OpenCV's SIFT features of the frames that the thorough scan does not hold, one
   frame at a time and in the order they are needed (the low-fps frames first), into files
   of a scratch folder (`rdc.sfm.opencv_sift.compute_ahead`);
3. the video's extraction takes them from there.

A frame whose features are not begun by then is made by the extraction itself, as without
the look-ahead, and a failure of the worker only leaves its work to the main process. The
features are the same function's on the same image, mask and settings: the databases hold
what they would without it.
"""

from __future__ import annotations

import logging
import pickle
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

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


# --------------------------------------------------------------------------- the worker

_LENGTH = struct.Struct("<Q")


def _send(stream: IO[bytes], message: object) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def _receive(stream: IO[bytes]) -> Any:
    header = stream.read(_LENGTH.size)
    if len(header) < _LENGTH.size:
        raise EOFError("the look-ahead's worker has gone")
    (size,) = _LENGTH.unpack(header)
    return pickle.loads(stream.read(size))


def serve() -> None:
    """The worker's loop: calls read from standard input, their results written to standard
    output, until standard input closes (the main process is done or gone) or Ctrl-C.
    Its OpenCV runs on one thread: it is there for the core the main process leaves."""
    import cv2

    cv2.setNumThreads(1)
    requests, replies = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # what the calls print stays off the replies' channel
    try:
        while True:
            try:
                function, args = _receive(requests)
            except EOFError:
                return
            try:
                reply = (True, function(*args))
            except Exception as error:
                reply = (False, f"{type(error).__name__}: {error}")
            _send(replies, reply)
    except (KeyboardInterrupt, BrokenPipeError):  # the run was interrupted: nothing to say
        return


class WorkerProcess(Executor):
    """One Python process running calls one at a time, in the order submitted.

    Not `multiprocessing`: its spawned processes import the main module again (a script
    without `if __name__ == "__main__"` would run a second time, on the same workspace),
    and forked ones inherit OpenCV's thread pool, which hangs them. This one starts a new
    interpreter on `serve`. A call is sent only once the worker is free, so that those
    waiting can still be cancelled; functions and arguments travel pickled."""

    def __init__(self) -> None:
        self._process = subprocess.Popen(
            [sys.executable, "-c", "from rdc.sfm.look_ahead import serve; serve()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        self._waiting: deque[tuple[Future[Any], Callable[..., Any], tuple[Any, ...]]] = deque()
        self._ready = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="rdc-look-ahead", daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        if kwargs:
            raise TypeError("WorkerProcess.submit takes positional arguments only")
        future: Future[Any] = Future()
        with self._ready:
            if self._closed:
                raise RuntimeError("the look-ahead's worker is closed")
            self._waiting.append((future, fn, args))
            self._ready.notify()
        return future

    def _run(self) -> None:
        assert self._process.stdin is not None and self._process.stdout is not None
        while True:
            with self._ready:
                while not self._waiting and not self._closed:
                    self._ready.wait()
                if not self._waiting:
                    break
                future, fn, args = self._waiting.popleft()
            if not future.set_running_or_notify_cancel():
                continue
            try:
                _send(self._process.stdin, (fn, args))
                ok, value = _receive(self._process.stdout)
            except (OSError, EOFError, pickle.PickleError) as error:
                future.set_exception(RuntimeError(f"the look-ahead's worker failed: {error}"))
                self._fail_waiting()
                break
            if ok:
                future.set_result(value)
            else:
                future.set_exception(RuntimeError(value))

    def _fail_waiting(self) -> None:
        with self._ready:
            self._closed = True
            waiting, self._waiting = list(self._waiting), deque()
        for future, _, _ in waiting:
            if future.set_running_or_notify_cancel():
                future.set_exception(RuntimeError("the look-ahead's worker failed"))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._ready:
            self._closed = True
            if cancel_futures:
                for future, _, _ in self._waiting:
                    future.cancel()
                self._waiting.clear()
            self._ready.notify()
        if wait:
            self._thread.join()
        if self._process.stdin is not None:
            self._process.stdin.close()
        if wait:
            self._process.wait()


class LookAhead:
    """One worker process preparing videos before their turn (module docstring)."""

    def __init__(self) -> None:
        self._scratch = Path(tempfile.mkdtemp(prefix="rdc_look_ahead_"))
        self._pool = WorkerProcess()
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

    def join(self) -> None:
        """Wait until the worker has done all it was given so far."""
        self._pool.submit(int).result()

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
