"""Logging set-up shared by every entry point: `-q`, `-v`, `-vv` for the terminal, `--log FILE`
for everything.

On the terminal, by default, rdc's own progress (INFO) and every warning; the libraries'
information only from `-v`.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import TextIO

from rdc.sfm.native_log import keep_native_logs_off_disk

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


class _TerminalLevels(logging.Filter):
    """Lets through records of rdc's loggers from `own` up, the others' from `others` up."""

    def __init__(self, own: int, others: int):
        super().__init__()
        self.own, self.others = own, others

    def filter(self, record: logging.LogRecord) -> bool:
        mine = record.name == "rdc" or record.name.startswith("rdc.")
        return record.levelno >= (self.own if mine else self.others)


TERMINAL_LEVELS = {
    -1: (logging.WARNING, logging.WARNING),  # -q
    0: (logging.INFO, logging.WARNING),
    1: (logging.DEBUG, logging.INFO),  # -v
}
"""verbosity -> (rdc's level, the libraries' level) on the terminal; -vv and more: DEBUG."""


def setup_logging(verbosity: int = 0, log_file: Path | None = None) -> None:
    """Configure the root logger.

    On stderr: `verbosity` -1 (`-q`) warnings only; 0 rdc's progress too; 1 (`-v`) rdc's
    details and the libraries' information; 2 (`-vv`) everything. `log_file`, when given,
    receives everything at debug level, including the output of external programs (see
    `rdc.external`).
    """
    reset_logging()
    root = logging.getLogger()
    root.setLevel(logging.DEBUG)
    terminal = logging.StreamHandler(_terminal_stream())
    own, others = TERMINAL_LEVELS.get(max(verbosity, -1), (logging.DEBUG, logging.DEBUG))
    terminal.addFilter(_TerminalLevels(own, others))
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
    keep_native_logs_off_disk()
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
