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


def keep_native_logs_off_disk() -> None:
    """Stop glog (COLMAP's logging, inside pycolmap) from writing its own log files."""
    import pycolmap

    levels = pycolmap.logging
    for level in (levels.INFO, levels.WARNING, levels.ERROR, levels.FATAL):
        levels.set_log_destination(level, "")


@contextlib.contextmanager
def native_output_to_log(name: str = "pycolmap") -> Iterator[None]:
    keep_native_logs_off_disk()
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
    try:
        for fd in (1, 2):
            os.dup2(write_fd, fd)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(write_fd)
        thread.join(timeout=10)
