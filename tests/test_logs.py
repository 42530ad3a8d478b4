"""What the terminal shows at each verbosity (`rdc.logs.setup_logging`), and `-q`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rdc.cli._common import add_verbosity, parser

SNIPPET = """
import logging, sys
from rdc.logs import setup_logging
setup_logging(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else None)
for name in ("rdc.steps", "somelib"):
    log = logging.getLogger(name)
    log.debug("%s debug", name)
    log.info("%s info", name)
    log.warning("%s warning", name)
"""


def _terminal(verbosity: int, log: Path | None = None) -> set[str]:
    argv = [sys.executable, "-c", SNIPPET, str(verbosity), *([str(log)] if log else [])]
    done = subprocess.run(argv, capture_output=True, text=True, check=True)
    return {line.split(": ", 1)[1] for line in done.stderr.splitlines()}


@pytest.mark.parametrize(
    ("verbosity", "shown"),
    [
        (-1, {"rdc.steps warning", "somelib warning"}),
        (0, {"rdc.steps info", "rdc.steps warning", "somelib warning"}),
        (1, {"rdc.steps debug", "rdc.steps info", "rdc.steps warning", "somelib info"}),
    ],
)
def test_progress_is_shown_by_default_and_libraries_only_from_v(
    verbosity: int, shown: set[str]
) -> None:
    found = _terminal(verbosity)
    if verbosity == 1:
        shown = shown | {"somelib warning"}
    assert found == shown


def test_everything_goes_to_the_log_file_even_when_quiet(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    assert _terminal(-1, log) == {"rdc.steps warning", "somelib warning"}
    text = log.read_text()
    for name in ("rdc.steps", "somelib"):
        for level in ("debug", "info", "warning"):
            assert f"{name} {level}" in text


def test_scripts_take_q_and_refuse_it_with_v() -> None:
    p = parser("test")
    add_verbosity(p)
    assert p.parse_args(["-q"]).verbose == -1
    assert p.parse_args(["-vv"]).verbose == 2
    assert p.parse_args([]).verbose == 0
    with pytest.raises(SystemExit):
        p.parse_args(["-q", "-v"])


GLOG_SNIPPET = """
import sys
import pycolmap
if sys.argv[1] == "rdc":
    from rdc.logs import setup_logging
    setup_logging(0)
pycolmap.logging.info("a line COLMAP logs")
pycolmap.logging.warning("a warning COLMAP logs")
"""


@pytest.mark.parametrize("setup", ["rdc", "none"])
def test_colmap_logs_leave_no_files_in_the_temporary_folder(tmp_path: Path, setup: str) -> None:
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    argv = [sys.executable, "-c", GLOG_SNIPPET, setup]
    done = subprocess.run(argv, capture_output=True, text=True, check=True, env=env)
    assert "a warning COLMAP logs" in done.stderr
    written = list(tmp_path.iterdir())
    # Without rdc's logging, glog writes its files there (the control: the check can fail).
    assert (written == []) == (setup == "rdc"), written
