from __future__ import annotations

import sys
from pathlib import Path

import pytest

from rdc.external import ExternalProgramError, run_program
from rdc.logs import reset_logging, setup_logging


def test_output_is_streamed_to_the_log_file(tmp_path: Path) -> None:
    log = tmp_path / "out.log"
    setup_logging(0, log)
    try:
        code = "import sys; print('to stdout'); print('to stderr', file=sys.stderr)"
        done = run_program([sys.executable, "-c", code])
    finally:
        reset_logging()  # no handler left on this test's (captured, then closed) stderr
    assert done.returncode == 0
    assert done.stdout_tail == ("to stdout",)
    text = log.read_text()
    assert "running:" in text and "to stdout" in text and "to stderr" in text


def test_failure_raises_with_the_last_lines_of_stderr() -> None:
    code = "import sys\nfor i in range(50): print(f'line {i}', file=sys.stderr)\nsys.exit(3)"
    with pytest.raises(ExternalProgramError) as error:
        run_program([sys.executable, "-c", code])
    message = str(error.value)
    assert "exit status 3" in message
    assert "line 49" in message and "line 29" not in message


def test_missing_program_names_it_and_the_fix(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_colmap"
    with pytest.raises(ExternalProgramError) as error:
        run_program([missing, "mapper"], fix="pass --colmap with the right path")
    assert str(missing) in str(error.value)
    assert "pass --colmap" in str(error.value)


def test_arguments_are_not_interpreted_by_a_shell(tmp_path: Path) -> None:
    done = run_program([sys.executable, "-c", "import sys; print(sys.argv[1])", "$HOME; ls"])
    assert done.stdout_tail == ("$HOME; ls",)
