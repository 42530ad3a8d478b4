"""The report as a person sees it: opened from file:// in Debian's headless Chromium, with
no console error and every image shown (`chromium_page`); a screenshot is kept."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from chromium_page import chromium_executable, open_page
from report_run import IN_MODEL, write_small_run

from rdc.report import write_report

pytestmark = pytest.mark.skipif(
    chromium_executable() is None,
    reason="missing chromium: not installed (apt-get install -y chromium; .ci/run installs it)",
)
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _is_png(data: bytes) -> bool:
    return data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000


def test_the_checker_sees_a_broken_page(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "shown.png"), np.zeros((8, 8, 3), np.uint8))
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><head><meta charset="utf-8"><link rel="icon" href="data:,">'
        '<title>broken</title></head><body><img src="shown.png" alt="a"><img src="gone.png" '
        'alt="b"><script>console.error("an error")</script></body></html>'
    )
    check = open_page(page)
    assert check.images == 2 and check.broken_images == ["gone.png"]
    assert any("an error" in e for e in check.console_errors)
    assert any("gone.png" in f for f in check.failed_loads)


def test_small_run_report_in_chromium(tmp_path: Path) -> None:
    run = write_small_run(tmp_path)
    dataset = run.layout.converted.video_dataset("64x48", "v")
    dataset.mkdir(parents=True)
    for k in range(1, IN_MODEL + 1):
        cv2.imwrite(str(dataset / f"v_{k:05d}.jpg"), np.full((12, 16, 3), 25 * k, np.uint8))
        np.save(dataset / f"v_{k:05d}.npy", np.full((12, 16), 4.0, np.float32))
    index = write_report(run.layout, log=run.log)
    check = open_page(index)
    (tmp_path / "screenshot.png").write_bytes(check.screenshot_png)
    assert check.problems == []
    assert check.images == 6  # trajectory, frames, 3 four-panel frames, residuals
    assert check.title.startswith("rdc report")
    assert _is_png(check.screenshot_png)


@pytest.mark.slow
def test_tiny_scene_report_in_chromium(  # type: ignore[no-untyped-def]
    tiny_partial_workspace, tiny_scene: Path, tmp_path: Path
) -> None:
    run = tiny_partial_workspace
    # the pipeline's own report, written by its last step's hook
    hook_report = run.converted / "report" / "index.html"
    assert hook_report.is_file()
    assert open_page(hook_report).problems == []
    # the command line's, with the log's warnings, beside (the fixture stays as it is)
    out = tmp_path / "report"
    command = [
        sys.executable, "-m", "rdc.cli.report", "--workspace", str(run.workspace),
        "--raw_output_folder", str(run.raw), "--converted_output_folder", str(run.converted),
        "--input_folder", str(run.input), "--log", str(run.root / "main.log"), "--out", str(out),
        "--truth", str(tiny_scene / "truth"),
    ]  # fmt: skip
    started = time.monotonic()
    done = subprocess.run(command, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
    seconds = time.monotonic() - started
    assert done.returncode == 0, done.stderr[-2000:]
    print(f"python -m rdc.cli.report on the tiny scene: {seconds:.1f} s")  # BENCHMARKS.md's row
    check = open_page(out / "index.html", height=1100)
    screenshot = tmp_path / "tiny_report.png"
    screenshot.write_bytes(check.screenshot_png)
    print(f"screenshot: {screenshot}")
    assert check.problems == []
    text = (out / "index.html").read_text()
    assert "11 of 11 steps done" in text and "Missing or not done" not in text
    assert "flight_01" in text and "registration_residuals.png" in text
    assert "computed now against the truth" in text and "median |relative error|" in text
    # a trajectory, a frames figure and 3 four-panel frames per video, and the residuals
    videos = text.count("_trajectory.png")
    assert videos >= 1 and check.images == 5 * videos + 1
    assert _is_png(check.screenshot_png)


def test_evaluation_toolkit_page_in_chromium(tmp_path: Path) -> None:
    from evaluation_toolkit.evaluation import evaluate, write_results

    (tmp_path / "s").mkdir()
    files = []
    for k in range(3):
        np.save(tmp_path / "s" / f"f{k}.npy", np.full((6, 8), 2.0 + k, np.float32))
        files.append(f"s/f{k}.jpg")
    np.savez(tmp_path / "e.npz", **{f: np.full((6, 8), 2.5) for f in files})
    written = write_results(evaluate(tmp_path, {"constant": tmp_path / "e.npz"}, files), tmp_path)
    check = open_page(written[-1])
    assert check.problems == [] and check.images >= 4
