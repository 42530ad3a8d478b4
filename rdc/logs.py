"""Logging set-up shared by every entry point: `-v`/`-vv` for the terminal, `--log FILE` for all."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


def setup_logging(verbosity: int = 0, log_file: Path | None = None) -> None:
    """Configure the root logger.

    verbosity 0 shows warnings, 1 (`-v`) information, 2 (`-vv`) debug messages
    on stderr. `log_file`, when given, receives everything at debug level,
    including the output of external programs (see `rdc.runner`).
    """
    root = logging.getLogger()
    for handler in list(root.handlers):
        if getattr(handler, "_rdc", False):
            root.removeHandler(handler)
            handler.close()
    root.setLevel(logging.DEBUG)
    terminal = logging.StreamHandler(sys.stderr)
    terminal.setLevel({0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG))
    terminal.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    terminal._rdc = True  # type: ignore[attr-defined]
    root.addHandler(terminal)
    if log_file is not None:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        to_file = logging.FileHandler(log_file, encoding="utf-8")
        to_file.setLevel(logging.DEBUG)
        to_file.setFormatter(logging.Formatter(_FORMAT))
        to_file._rdc = True  # type: ignore[attr-defined]
        root.addHandler(to_file)
    # Libraries that chatter at debug level.
    for noisy in ("matplotlib", "PIL", "numba", "urllib3"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
