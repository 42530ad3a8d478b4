"""`main_pipeline.py --add_new_videos`: a video added to a finished workspace, on the truth."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rdc.layout import Layout
from tests.conftest import TINY_HELD_BACK_VIDEO, TINY_PIPELINE_FLAGS, PartialWorkspace

PROJECT_ROOT = Path(__file__).resolve().parents[1]
OLD, NEW = ("320x240", "flight_01"), ("320x240", "flight_02")


def _files(*folders: Path) -> dict[str, bytes]:
    """Every file under `folders` (or each file given), by path."""
    found = {}
    for folder in folders:
        paths = [folder] if folder.is_file() else sorted(folder.rglob("*"))
        found.update({str(p): p.read_bytes() for p in paths if p.is_file()})
    return found


@pytest.mark.slow
def test_a_video_added_to_a_finished_workspace(
    tiny_scene: Path, tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    from rdc.formats.database import existing_images
    from rdc.media.metadata import read_video_metadata
    from rdc.synthetic.evaluate import evaluate

    partial = tiny_partial_workspace.copy(tmp_path)
    layout = Layout.from_folders(partial.input, partial.workspace, partial.raw, partial.converted)
    ws, raw, conv = layout.workspace, layout.raw, layout.converted
    old_folder = ws.video_folder(*OLD)
    old_outputs = [
        old_folder.root,  # metadata.csv, lists, georef.txt, video.json, frames
        ws.video_frames_for_thorough_scan,
        ws.georef_txt,
        ws.georef,
        raw.video_models(*OLD).final_model,
        raw.video_depth(OLD[1]),
        conv.video_dataset(*OLD),
    ]
    before = _files(*old_outputs)
    assert any(name.endswith(".npy") for name in before)
    rows_before = existing_images(ws.thorough_db)
    old_rows = {n: v for n, v in rows_before.items() if n.startswith("Videos/320x240/flight_01/")}
    assert len(old_rows) == len(read_video_metadata(old_folder.metadata))

    for name in TINY_HELD_BACK_VIDEO:
        shutil.copy2(partial.held / "Videos" / name, partial.input / "Videos" / name)
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *partial.folder_args(),
        *TINY_PIPELINE_FLAGS,
    ]  # fmt: skip
    log = tmp_path / "add.log"
    started = time.monotonic()
    result = subprocess.run(
        [*command, "--add_new_videos", "--resume_work", "--log", str(log)],
        env=env, capture_output=True, text=True, timeout=1500,
    )  # fmt: skip
    add_s = time.monotonic() - started
    assert result.returncode == 0, result.stderr[-3000:]
    for step in (1, 2, 4, 5, 8):
        assert f"step {step:>2} " in result.stdout
        line = next(x for x in result.stdout.splitlines() if x.startswith(f"  step {step:>2} "))
        assert "skipped (--add_new_videos)" in line, line
    for step in (3, 6, 10, 11):
        line = next(x for x in result.stdout.splitlines() if x.startswith(f"  step {step:>2} "))
        assert ": done" in line, line
    # flight_01's localization, ground truth and conversion units were kept
    assert log.read_text().count("done before, kept (--add_new_videos)") == 3

    # flight_01 exactly as it was: its frames, lists, database rows, models, depth, dataset
    assert _files(*old_outputs) == before
    rows = existing_images(ws.thorough_db)
    assert {n: rows[n] for n in rows_before} == rows_before
    new_table = read_video_metadata(ws.video_folder(*NEW).metadata)
    assert not new_table["sampled"].any()
    assert new_table["db_id"].min() > max(i for i, _ in rows_before.values())
    assert set(new_table["camera_id"]).isdisjoint({c for _, c in rows_before.values()})

    scores = evaluate(tiny_scene / "truth", conv.dataset)
    new, old = scores["videos"]["/".join(NEW)], scores["videos"]["/".join(OLD)]
    print(
        f"fixture (main pipeline) {tiny_partial_workspace.seconds:.0f} s, --add_new_videos "
        f"{add_s:.0f} s; flight_02: {new['frames_localized']}/{new['frames_in_truth']} localized, "
        f"{new['frames_with_depth']} with depth, median |rel| {new['abs_rel_median']:.4f}, "
        f"outliers {new['outlier_rate']:.4f}, density {new['density']:.3f}, "
        f"ATE {new['ate_rmse_m']:.3f} m; flight_01 (kept): median |rel| "
        f"{old['abs_rel_median']:.4f}, outliers {old['outlier_rate']:.4f}"
    )
    assert not scores["missing_videos"]
    assert new["frames_localized"] >= 0.9 * new["frames_in_truth"]
    # measured 2026-12-17: median |rel| 0.43 %, outliers 1.64 %, ATE 1.6 cm
    assert new["abs_rel_median"] < 0.01
    assert new["outlier_rate"] < 0.035
    assert new["ate_rmse_m"] < 0.035

    # Everything is done now: a plain resume (or adding again) does nothing.
    rerun = subprocess.run([*command, "--resume_work"], env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already done") == 11
    assert _files(*old_outputs) == before


def _noise_video(path: Path, frames: int, width: int, height: int, fps: int) -> None:
    """A real H.264 video of random noise: every frame different, nothing to match."""
    import av
    import numpy as np

    rng = np.random.default_rng(0)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for _ in range(frames):
            image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode())


@pytest.mark.slow
def test_a_video_that_cannot_be_localized_is_skipped_and_the_run_finishes(
    tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    from rdc.video_status import read_not_localized

    partial = tiny_partial_workspace.copy(tmp_path)
    layout = Layout.from_folders(partial.input, partial.workspace, partial.raw, partial.converted)
    # noise with the held-back flight's telemetry: positions, but nothing the model knows
    _noise_video(partial.input / "Videos" / "noise_01.mp4", 90, 320, 240, 30)
    shutil.copy2(
        partial.held / "Videos" / TINY_HELD_BACK_VIDEO[1],
        partial.input / "Videos" / "noise_01_metadata.csv",
    )
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *partial.folder_args(),
        *TINY_PIPELINE_FLAGS, "--add_new_videos", "--log", str(tmp_path / "add.log"),
    ]  # fmt: skip
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "320x240/noise_01 is not localized, later steps skip it" in result.stderr
    line = next(x for x in result.stdout.splitlines() if "320x240/noise_01:" in x)
    assert "not localized, skipped (" in line and "frames localized" in line, line
    assert "320x240/flight_01: " in result.stdout  # the other video keeps its dataset
    failed = read_not_localized(layout.workspace.videos_not_localized)
    assert list(failed) == ["320x240/noise_01"]
    assert not layout.raw.video_models("320x240", "noise_01").root.exists()
    assert not layout.converted.video_dataset("320x240", "noise_01").exists()
    assert layout.converted.video_dataset("320x240", "flight_01").is_dir()
