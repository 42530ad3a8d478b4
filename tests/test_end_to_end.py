"""The whole pipeline on the tiny synthetic scene, run as the demo, scored against its truth."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from rdc.demo import DEMO_SETTINGS, DemoFolders, demo_options, format_scores
from rdc.options import MatchMethod, PipelineOptions
from rdc.synthetic.model_errors import model_errors

PROJECT_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_demo_on_the_tiny_scene(tiny_scene: Path, tmp_path: Path) -> None:
    folders = DemoFolders(tmp_path / "demo")
    shutil.copytree(tiny_scene, folders.scene)  # the demo finds its scene already generated
    before = sorted((p, p.stat().st_mtime_ns) for p in folders.input.rglob("*"))
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"),
        "--demo", str(folders.root), "--demo_preset", "tiny",  # main_pipeline.py's defaults
        "--inspect_dataset", "--gt_images", "--log", str(tmp_path / "run.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    # killed (SIGKILL) in the middle of a video's localization, then of the ground truth;
    # each time the same command starts again and goes on
    for step, delay_s in ((6, 20.0), (10, 1.0)):
        _kill_when_step_starts(command, env, step, delay_s, tmp_path / f"killed_{step}.txt")
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Summary:" in result.stdout and "Scores against the truth" in result.stdout
    assert "step 10 Ground truth creation: done" in result.stdout
    assert "320x240/flight_01:" in result.stdout and "frames with ground truth" in result.stdout
    assert (result.stdout + result.stderr).count("report/index.html") == 1  # said once
    # written twice at that one path: the pipeline's report, then the demo's with the scores
    index = folders.converted_output / "report" / "index.html"
    assert f"the demo&#x27;s {folders.scores}" in index.read_text()
    assert sorted((p, p.stat().st_mtime_ns) for p in folders.input.rglob("*")) == before
    # --gt_images: the pictures' folders converted as the videos are
    pictures = folders.converted_output / "dataset" / "individual_pictures"
    for folder in ("grid", "orbit"):
        assert len(list((pictures / folder).glob("*.npy"))) >= 5, folder
    inspection = folders.workspace / "inspection"
    for point in ("1_registration", "2_occlusion_mesh", "3_flight_01", "3_flight_02"):
        assert len(list((inspection / point).glob("*.png"))) >= 4, point

    scores = json.loads(folders.scores.read_text())
    overall = scores["overall"]
    assert not scores["missing_videos"]
    assert overall["frames_localized"] >= 0.9 * overall["frames_in_truth"]
    assert overall["frames_with_depth"] >= 0.7 * overall["frames_in_truth"]
    # Figures on tiny at the defaults (2026-12-25, benchmarks/defaults.py): 180/180 localized
    # and with depth, ATE 1.1 cm, median |rel| 0.28 %, outliers 0.53 %, density 60 %. Bounds
    # about twice those.
    assert overall["frames_localized"] == overall["frames_in_truth"]
    assert overall["ate_rmse_m"] < 0.02
    assert overall["abs_rel_median"] < 0.005
    assert overall["outlier_rate"] < 0.01
    assert overall["density"] > 0.45
    # the thorough scan's 100 images all registered (the wrong model of issue 23: 63)
    assert "thorough model: 100 of 100 images registered" in (tmp_path / "run.log").read_text()
    # issue 6: after georegistration (GPS of about 1 m noise) centres within 0.5 m, rotations
    # within 0.5 deg (median); tiny 2026-12-17: 0.32 m, 0.38 deg
    georef = model_errors(folders.truth, folders.workspace / "Thorough" / "georef")
    assert georef["images"] == 100
    assert georef["centre_error_median_m"] < 0.5 and georef["rotation_error_median_deg"] < 0.5

    rerun = subprocess.run(command, env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 11


def _kill_when_step_starts(
    command: list[str], env: dict[str, str], step: int, delay_s: float, stderr_path: Path
) -> None:
    """Run `command`; SIGKILL it (and its children) `delay_s` after step `step` starts."""
    with stderr_path.open("w") as stderr:
        process = subprocess.Popen(
            command, env=env, stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=True
        )
        deadline = time.monotonic() + 1500
        try:
            while f"step {step}:" not in stderr_path.read_text():
                assert process.poll() is None, stderr_path.read_text()[-3000:]
                assert time.monotonic() < deadline, f"step {step} never started"
                time.sleep(0.5)
            time.sleep(delay_s)
            assert process.poll() is None, f"finished within {delay_s} s of step {step}"
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def test_demo_options_keep_what_the_command_line_sets(tmp_path: Path) -> None:
    folders = DemoFolders(tmp_path)
    plain = demo_options(PipelineOptions(input_folder=Path("elsewhere")), folders)
    assert plain.input_folder == folders.input and plain.workspace == folders.workspace
    assert plain.raw_output_folder == folders.raw_output
    assert plain.converted_output_folder == folders.converted_output
    for name, value in DEMO_SETTINGS.items():
        assert getattr(plain, name) == value, name
    # nothing else differs from main_pipeline.py's defaults: the demo measures what users get
    folder_names = ("input_folder", "workspace", "raw_output_folder", "converted_output_folder")
    defaults = replace(PipelineOptions(), **{name: getattr(plain, name) for name in folder_names})
    assert replace(plain, **DEMO_SETTINGS) == replace(defaults, **DEMO_SETTINGS)
    chosen = demo_options(
        PipelineOptions(total_frames=40, match_method=MatchMethod.SPATIAL, verbose=2), folders
    )
    assert chosen.total_frames == 40 and chosen.match_method == MatchMethod.SPATIAL
    assert chosen.verbose == 2 and chosen.resume_work


def test_scores_are_printed_per_video_and_overall() -> None:
    metrics = {
        "frames_localized": 90, "frames_in_truth": 90, "frames_with_depth": 80,
        "density": 0.5, "abs_rel_median": 0.003, "outlier_rate": 0.0087, "ate_rmse_m": 0.011,
    }  # fmt: skip
    text = format_scores({"videos": {"320x240/flight_01": metrics}, "overall": metrics})
    lines = text.splitlines()
    assert lines[-2].startswith("320x240/flight_01") and lines[-1].startswith("overall")
    assert "90/90" in lines[-1] and "0.87 %" in lines[-1] and "0.011 m" in lines[-1]
    assert "scale" in lines[-3] and lines[-1].endswith(" -")  # no scale_error: none shown
    scaled = format_scores({"videos": {}, "overall": {**metrics, "scale_error": 0.0123}})
    assert scaled.splitlines()[-1].endswith("1.23 %")
    missing = {**metrics, "ate_rmse_m": None, "density": None}
    assert " - " in format_scores({"videos": {}, "overall": missing})
