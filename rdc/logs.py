"""Logging set-up shared by every entry point: `-v`/`-vv` for the terminal, `--log FILE` for all."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import TextIO

_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"
_installed: list[logging.Handler] = []
_terminal_streams: dict[int, TextIO] = {}


def _terminal_stream() -> TextIO:
    """A text stream on a duplicate of the current stderr (made once per descriptor).

    Native output captured from file descriptor 2 (`rdc.sfm.native_log`) must
    not capture our own terminal messages as well.
    """
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # a replaced sys.stderr, e.g. pytest's
        return sys.stderr
    if fd not in _terminal_streams:
        _terminal_streams[fd] = os.fdopen(
            os.dup(fd), "w", buffering=1, encoding="utf-8", errors="replace"
        )
    return _terminal_streams[fd]


def setup_logging(verbosity: int = 0, log_file: Path | None = None) -> None:
    """Configure the root logger.

    verbosity 0 shows warnings, 1 (`-v`) information, 2 (`-vv`) debug messages
    on stderr. `log_file`, when given, receives everything at debug level,
    including the output of external programs (see `rdc.runner`).
    """
    reset_logging()
    root = logging.getLogger()
    root.setLevel(logging.DEBUG)
    terminal = logging.StreamHandler(_terminal_stream())
    terminal.setLevel({0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG))
    terminal.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    _installed.append(terminal)
    if log_file is not None:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        to_file = logging.FileHandler(log_file, encoding="utf-8")
        to_file.setLevel(logging.DEBUG)
        to_file.setFormatter(logging.Formatter(_FORMAT))
        _installed.append(to_file)
    for handler in _installed:
        root.addHandler(handler)
    # Libraries that chatter at debug level.
    for noisy in ("matplotlib", "PIL", "numba", "urllib3"):
        logging.getLogger(noisy).setLevel(logging.WARNING)


def reset_logging() -> None:
    """Remove the handlers `setup_logging` installed (e.g. between tests)."""
    root = logging.getLogger()
    while _installed:
        handler = _installed.pop()
        root.removeHandler(handler)
        handler.close()
