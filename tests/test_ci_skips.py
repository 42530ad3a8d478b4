"""`.ci/skips.py`: a run's skips listed from pytest's JUnit report, and a skip for a tool the
machine should have had failing CI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]

TESTS = """
import pytest

def test_runs():
    pass

@pytest.mark.skipif(True, reason="missing colmap: no colmap on the PATH (apt-get install colmap)")
def test_colmap():
    pass

def test_cuda():
    pytest.skip("this colmap has CUDA")
"""


def _skips(tmp_path: Path, *expect: str, tests: str = TESTS) -> subprocess.CompletedProcess[str]:
    (tmp_path / "test_some.py").write_text(tests)
    report = tmp_path / "report.xml"
    subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
         str(tmp_path / "test_some.py")],
        cwd=tmp_path, capture_output=True, check=False,
    )  # fmt: skip
    return subprocess.run(
        [sys.executable, str(PROJECT_ROOT / ".ci" / "skips.py"), str(report), "--expect", *expect],
        capture_output=True, text=True, check=False,
    )  # fmt: skip


def test_every_skip_is_listed_and_an_unexpected_tool_passes(tmp_path: Path) -> None:
    result = _skips(tmp_path, "ffmpeg", "chromium")
    assert result.returncode == 0, result.stdout
    assert "1 tests ran, 2 skipped" in result.stdout
    assert "test_colmap: missing colmap: no colmap on the PATH" in result.stdout
    assert "test_cuda: this colmap has CUDA" in result.stdout


def test_a_skip_for_an_expected_tool_fails(tmp_path: Path) -> None:
    result = _skips(tmp_path, "ffmpeg", "colmap")
    assert result.returncode == 1
    assert "tests skipped for tools this machine should have: colmap (1 tests)" in result.stdout


def test_no_test_run_fails(tmp_path: Path) -> None:
    result = _skips(tmp_path, tests="import pytest\n\ndef test_a():\n    pytest.skip('no')\n")
    assert result.returncode == 1
    assert "0 tests ran, 1 skipped" in result.stdout and "no test ran" in result.stdout
