"""Route what native libraries (COLMAP through pycolmap) print into the log.

COLMAP logs with glog straight to the process's stderr. Inside
`native_output_to_log()`, file descriptors 1 and 2 point to a pipe whose lines
go to the `rdc.external.<name>` logger at debug level (so `--log FILE` has
them, the terminal only with -vv). Python's own terminal logging writes to a
duplicate of the original stderr (`rdc.logs`), so it is not captured.

glog would also write a file per process and severity in the temporary folder
(`.<host>.<user>.log.INFO.<time>.<pid>`: hundreds over a day's runs);
`keep_native_logs_off_disk()` turns those files off, since everything they hold
reaches the log already.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass


def keep_native_logs_off_disk() -> None:
    """Stop glog (COLMAP's logging, inside pycolmap) from writing its own log files."""
    import pycolmap

    levels = pycolmap.logging
    for level in (levels.INFO, levels.WARNING, levels.ERROR, levels.FATAL):
        levels.set_log_destination(level, "")


@dataclass
class _Redirection:
    """File descriptors 1 and 2 sent into a pipe, and the thread logging its lines."""

    saved: dict[int, int]
    write_fd: int
    pump: threading.Thread
    users: int = 0


_lock = threading.Lock()
_active: _Redirection | None = None


def _redirect(name: str) -> _Redirection:
    logger = logging.getLogger(f"rdc.external.{name}")
    sys.stdout.flush()
    sys.stderr.flush()
    read_fd, write_fd = os.pipe()
    saved = {fd: os.dup(fd) for fd in (1, 2)}

    def pump() -> None:
        with os.fdopen(read_fd, "r", errors="replace") as stream:
            for line in stream:
                logger.debug("%s", line.rstrip("\n"))

    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    for fd in (1, 2):
        os.dup2(write_fd, fd)
    return _Redirection(saved, write_fd, thread)


def _restore(redirection: _Redirection) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    for fd, copy in redirection.saved.items():
        os.dup2(copy, fd)
        os.close(copy)
    os.close(redirection.write_fd)
    redirection.pump.join(timeout=10)


@contextlib.contextmanager
def native_output_to_log(name: str = "pycolmap") -> Iterator[None]:
    """Inside, what native code prints goes to the `rdc.external.<name>` logger (module
    docstring). Threads may be inside at once (a Dask worker with several threads): the first
    to enter redirects, the last to leave restores, and the lines go to the first's logger."""
    global _active
    keep_native_logs_off_disk()
    with _lock:
        if _active is None:
            _active = _redirect(name)
        _active.users += 1
    try:
        yield
    finally:
        with _lock:
            assert _active is not None
            _active.users -= 1
            if _active.users == 0:
                _restore(_active)
                _active = None
