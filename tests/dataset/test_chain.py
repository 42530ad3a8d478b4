"""The whole chain on the tiny scene, through each command line's main(), and step 11."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from dataset_scene import (
    HEIGHT,
    INTERPOLATED,
    N_FRAMES,
    NOT_REGISTERED,
    RESOLUTION,
    STEM,
    UNCOMPRESSED,
    WIDTH,
    TinyScene,
    cam_from_world,
    true_depth,
)
from evaluation_toolkit.evaluation import main as evaluation_main
from evaluation_toolkit.inference import main as inference_main

from rdc.cli import EXIT_USER_ERROR
from rdc.cli import construct_evaluation_metadata as cem_cli
from rdc.cli import convert_dataset as convert_cli
from rdc.cli import split_dataset as split_cli
from rdc.dataset.conversion import find_conversion_units
from rdc.dataset.step import run_conversion
from rdc.options import PipelineOptions
from rdc.pipelines import PIPELINE_STEPS
from rdc.steps import StepRunner

CONSTANT_M = 6.0


def _convert(scene: TinyScene, *extra: str) -> int:
    return convert_cli.main(
        [
            "--depth_dir", str(scene.depth_dir),
            "--images_root_folder", str(scene.images_root),
            "--occ_dir", str(scene.occlusion_dir),
            "--metadata_path", str(scene.metadata),
            "--reg_matrix", str(scene.registration),
            "--dataset_output_dir", str(scene.dataset_root),
            "--video_output_dir", str(scene.layout.converted.visualization),
            "--interpolated_frames_list", str(scene.interpolated_list),
            "--final_model", str(scene.final_model),
            "--video", "--downscale", "2", "--threads", "1", *extra,
        ]
    )  # fmt: skip


def _small_gt(frame: int) -> np.ndarray:
    depth = true_depth(frame)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
    rows = np.minimum.reduceat(depth, np.arange(0, HEIGHT, 2), axis=0)
    return np.minimum.reduceat(rows, np.arange(0, WIDTH, 2), axis=1)


def _expected_fpv(frame: int) -> tuple[float, float]:
    """The flight path vector of `frame`: its motion (0.1, 0, 0.5) seen in its camera."""
    direction = cam_from_world(frame)[:3, :3] @ np.array([0.1, 0.0, 0.5])
    return 15.0 * direction[0] / direction[2] + 8.0, 15.0 * direction[1] / direction[2] + 6.0


def test_convert_evaluate_and_split(tiny_scene: TinyScene, tmp_path: Path) -> None:
    assert _convert(tiny_scene) == 0
    assert tiny_scene.video_dataset.is_dir() and tiny_scene.visualization.is_file()

    root = tiny_scene.dataset_root
    assert cem_cli.main(["--dataset_dir", str(root), "--min_shift", "1", "--seed", "3"]) == 0
    test_frames = [2, 3, 8, 9, 10]  # runs 1-3, 5, 7-10 (4 missing, 6 interpolated)
    test_files = [f"{RESOLUTION}/{STEM}/{STEM}_{f:05d}.jpg" for f in test_frames]
    assert (root / "test_files.txt").read_text().splitlines() == test_files
    assert (root / "train_folders.txt").read_text() == ""  # int(1 folder x 0.9) = 0
    fpv = np.loadtxt(root / "fpv.txt")
    np.testing.assert_allclose(fpv, [_expected_fpv(f) for f in test_frames], atol=1e-5)

    estimates = tmp_path / "constant.npz"
    assert (
        inference_main(
            [
                "--dataset_root", str(root),
                "--evaluation_list_path", str(root / "test_files.txt"),
                "--output", str(estimates),
                "--constant_depth", str(CONSTANT_M),
            ]
        )
        == 0
    )  # fmt: skip
    with np.load(estimates) as npz:
        assert sorted(npz.files) == test_files
        assert npz[test_files[0]].shape == (HEIGHT // 2, WIDTH // 2)

    out = tmp_path / "evaluation"
    assert (
        evaluation_main(
            [
                "--dataset_root", str(root),
                "--est_depth", str(estimates),
                "--algorithm_names", "constant",
                "--evaluation_list_path", str(root / "test_files.txt"),
                "--flight_path_vector_list", str(root / "fpv.txt"),
                "--output_dir", str(out),
            ]
        )
        == 0
    )  # fmt: skip
    results = pd.read_csv(out / "results.csv")
    assert results["averaging"].tolist() == ["pooled", "per_image", "norm", "lognorm"]
    assert list(results.columns[2:]) == [
        "AbsDiff", "StdDiff", "AbsRel", "SqRel", "StdRel", "AbsLog", "StdLog", "SILog",
        "a1", "a2", "a3",
    ]  # fmt: skip
    gts = [g[np.isfinite(g)] for g in (_small_gt(f) for f in test_frames)]
    pooled = np.concatenate(gts)
    row = results.set_index("averaging").loc["pooled"]
    assert row["AbsDiff"] == pytest.approx(np.mean(np.abs(CONSTANT_M - pooled)), rel=1e-5)
    assert row["StdDiff"] == pytest.approx(np.sqrt(np.mean((CONSTANT_M - pooled) ** 2)), rel=1e-5)
    assert row["AbsRel"] == pytest.approx(np.mean(np.abs(CONSTANT_M - pooled) / pooled), rel=1e-5)
    ratio = np.maximum(CONSTANT_M / pooled, pooled / CONSTANT_M)
    assert row["a1"] == pytest.approx(np.mean(ratio < 1.25), rel=1e-5)
    per_image = np.mean([np.mean(np.abs(CONSTANT_M - g)) for g in gts])
    assert results.set_index("averaging").loc["per_image", "AbsDiff"] == pytest.approx(
        per_image, rel=1e-5
    )
    for plot in ("depth_distributions", "error_vs_gt_depth", "error_vs_fpv_distance"):
        assert (out / f"{plot}.png").stat().st_size > 0
    assert (out / "error_map_constant.png").is_file()
    assert "| constant | pooled |" in (out / "results.md").read_text()

    train = tmp_path / "train"
    args = ["--dataset_dir", str(root), "--output_dir", str(train), "--min_num_frames", "2"]
    assert split_cli.main([*args, "--min_displacement", "0.5"]) == 0
    assert (train / "train.txt").read_text().split() == [
        f"{RESOLUTION}_{STEM}_00_00",
        f"{RESOLUTION}_{STEM}_02_00",
    ]  # frames 1-3 and 7-10; frame 5 alone is too short
    sequence = train / f"{RESOLUTION}_{STEM}_02_00"
    assert sorted(p.name for p in sequence.glob("*.jpg")) == [
        f"{STEM}_{f:05d}.jpg" for f in (7, 8, 9, 10)
    ]
    poses = np.loadtxt(sequence / "poses.txt").reshape(-1, 3, 4)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(poses[1][:, 3]), 2 * np.hypot(0.1, 0.5))
    np.testing.assert_allclose(
        np.loadtxt(sequence / "cam.txt"), [[15, 0, 8], [0, 15, 6], [0, 0, 1]]
    )
    assert split_cli.main([*args, "--min_displacement", "1.5"]) == 0  # every other frame
    assert sorted(p.name for p in (train / f"{RESOLUTION}_{STEM}_02_00").glob("*.jpg")) == [
        f"{STEM}_00007.jpg",
        f"{STEM}_00009.jpg",
    ]


def test_cli_errors_exit_with_the_user_error_status(
    tiny_scene: TinyScene, capsys: pytest.CaptureFixture[str]
) -> None:
    tiny_scene.metadata.write_text("frame,time\n1,0\n")
    assert _convert(tiny_scene) == EXIT_USER_ERROR
    assert "no image_path column" in capsys.readouterr().err
    assert not tiny_scene.dataset_root.exists()
    assert cem_cli.main(["--dataset_dir", str(tiny_scene.root / "nothing")]) == EXIT_USER_ERROR


def test_step_11_converts_every_video_and_resumes(tiny_scene: TinyScene) -> None:
    layout = tiny_scene.layout
    (layout.raw.models / RESOLUTION / "no_gt" / "final").mkdir(parents=True)  # no depth: skipped
    units = find_conversion_units(layout)
    assert [u.key for u in units] == [f"{RESOLUTION}/{STEM}"]
    assert units[0].sources.interpolated_frames_list == tiny_scene.interpolated_list

    step = dataclasses.replace(
        next(s for s in PIPELINE_STEPS if s.number == 11), implementation=run_conversion
    )
    runner = StepRunner([step], layout.workspace.state)
    options = PipelineOptions(resume_work=True)
    assert [r.status for r in runner.run(options, layout)] == ["done"]
    folder = tiny_scene.video_dataset
    assert np.load(folder / f"{STEM}_00001.npy").shape == (HEIGHT // 4, WIDTH // 4)
    assert tiny_scene.visualization.is_file()
    test_files = (layout.converted.test_files).read_text().splitlines()
    expected = [f for f in range(1, N_FRAMES + 1) if f not in (NOT_REGISTERED, INTERPOLATED)]
    assert test_files == [f"{RESOLUTION}/{STEM}/{STEM}_{f:05d}.jpg" for f in expected]

    assert [r.status for r in StepRunner([step], layout.workspace.state).run(options, layout)] == [
        "already done"
    ]
    # Without the step's marker, the video itself is still known as done: not converted again.
    mtime = (folder / "poses.txt").stat().st_mtime_ns
    runner.marker_path(step).unlink()
    assert [r.status for r in StepRunner([step], layout.workspace.state).run(options, layout)] == [
        "done"
    ]
    assert (folder / "poses.txt").stat().st_mtime_ns == mtime


def _convert_as_the_original(scene: TinyScene, *extra: str) -> int:
    """convert_dataset's main() with the required options only, and `extra`."""
    return convert_cli.main(
        [
            "--depth_dir", str(scene.depth_dir),
            "--images_root_folder", str(scene.images_root),
            "--metadata_path", str(scene.metadata),
            "--dataset_output_dir", str(scene.dataset_root),
            "--final_model", str(scene.final_model),
            "--downscale", "2", "-j", "1", *extra,
        ]
    )  # fmt: skip


def test_visualize_writes_pngs_beside_the_dataset(tiny_scene: TinyScene) -> None:
    pngs = tiny_scene.layout.converted.visualization / RESOLUTION / STEM
    assert _convert_as_the_original(tiny_scene) == 0
    assert not tiny_scene.layout.converted.visualization.exists()  # none asked for
    assert _convert_as_the_original(tiny_scene, "--visualize") == 0
    assert len(list(pngs.glob("*.png"))) == N_FRAMES


def test_interpolated_frames_path_is_the_interpolated_list(tiny_scene: TinyScene) -> None:
    interpolated = tiny_scene.video_dataset / f"{STEM}_{INTERPOLATED:05d}.npy"
    assert _convert_as_the_original(tiny_scene) == 0
    assert interpolated.is_file()  # not known to be interpolated: its depth is kept
    argv = ["--interpolated_frames_path", str(tiny_scene.interpolated_list)]
    assert _convert_as_the_original(tiny_scene, *argv) == 0
    assert not interpolated.exists()
    metadata = pd.read_csv(tiny_scene.video_dataset / "metadata.csv")
    assert metadata["interpolated"].tolist() == [f == INTERPOLATED for f in range(1, N_FRAMES + 1)]


def test_j_converts_on_that_many_workers(
    tiny_scene: TinyScene, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rdc.dataset.convert as convert_module

    workers: list[int] = []
    original = convert_module.convert_frames

    def recording(jobs, threads=1):  # type: ignore[no-untyped-def]
        workers.append(threads)
        return original(jobs, threads)

    monkeypatch.setattr(convert_module, "convert_frames", recording)
    assert _convert_as_the_original(tiny_scene, "-j", "2") == 0
    assert workers == [2]
    np.testing.assert_array_equal(
        np.load(tiny_scene.video_dataset / f"{STEM}_00001.npy"), _small_gt(1)
    )


def test_compressed_refuses_an_uncompressed_depth_map(
    tiny_scene: TinyScene, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = tiny_scene.depth_dir / f"{STEM}_{UNCOMPRESSED:05d}.jpg"
    assert raw.is_file()  # the tiny scene holds one uncompressed map, read without the flag
    assert _convert_as_the_original(tiny_scene, "--compressed") == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert f"{raw}: this depth map is not gzip-compressed" in err and "--compressed" in err
    assert not tiny_scene.dataset_root.exists()
    raw.unlink()
    assert _convert_as_the_original(tiny_scene, "--compressed") == 0
    assert (tiny_scene.video_dataset / f"{STEM}_00001.npy").is_file()
    assert not (tiny_scene.video_dataset / f"{STEM}_{UNCOMPRESSED:05d}.npy").exists()


def test_sample_sequences_scales_the_displacement_by_the_depth() -> None:
    from rdc.dataset.split import SplitOptions, sample_sequences

    poses = np.tile(np.eye(4)[:3], (10, 1, 1))
    poses[:, 0, 3] = np.arange(10.0)  # 1 m a frame
    intrinsics = np.tile([15.0, 15.0, 8.0, 6.0], (10, 1))
    options = SplitOptions(min_displacement=1.5, min_num_frames=1)
    assert sample_sequences(poses, intrinsics, options) == [[0, 2, 4, 6, 8]]
    # nearest depths 10 m then 40 m, reference 25 m: 0.6 m wanted, then 2.4 m
    scale = np.array([10.0] * 5 + [40.0] * 5) / 25.0
    assert sample_sequences(poses, intrinsics, options, scale) == [[0, 1, 2, 3, 4, 5, 8]]


def test_adapt_min_disp_to_depth_keeps_more_frames_of_a_nearer_scene(
    converted: TinyScene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = converted.video_dataset
    for frame in (7, 8, 9, 10):  # nearest depth 3 m -> 1.5 m: a median of 2.25 m
        path = folder / f"{STEM}_{frame:05d}.npy"
        np.save(path, np.load(path) / 2)
    train = tmp_path / "train"
    args = ["--dataset_dir", str(converted.dataset_root), "--output_dir", str(train),
            "--min_num_frames", "2", "--min_displacement", "1.5"]  # fmt: skip
    sequence = train / f"{RESOLUTION}_{STEM}_02_00"

    def kept() -> list[int]:
        return sorted(int(p.stem[-5:]) for p in sequence.glob("*.jpg"))

    assert split_cli.main(args) == 0
    assert kept() == [7, 9]  # 1.02 m a frame
    assert split_cli.main([*args, "--adapt_min_disp_to_depth"]) == 0
    assert kept() == [7, 8, 9, 10]  # 1.5 m x 1.5 / 2.25 = 1 m wanted
    for npy in folder.glob("*.npy"):
        npy.unlink()
    assert split_cli.main([*args, "--adapt_min_disp_to_depth"]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert "no frame of the scenes has a depth map" in err and str(converted.dataset_root) in err


def test_step_11_downscale_is_the_runs_option_and_a_change_converts_again(
    tiny_scene: TinyScene,
) -> None:
    layout = tiny_scene.layout
    step = dataclasses.replace(
        next(s for s in PIPELINE_STEPS if s.number == 11), implementation=run_conversion
    )
    first = tiny_scene.video_dataset / f"{STEM}_00001.npy"

    def run(downscale: int) -> list[str]:
        runner = StepRunner([step], layout.workspace.state)
        options = PipelineOptions(resume_work=True, downscale=downscale)
        return [r.status for r in runner.run(options, layout)]

    assert run(2) == ["done"]
    assert np.load(first).shape == (HEIGHT // 2, WIDTH // 2)
    marker = StepRunner([step], layout.workspace.state).marker_path(step)
    assert '"downscale": 2' in marker.read_text()
    assert run(2) == ["already done"]
    assert run(4) == ["done"]  # the marker's options changed: converted again
    assert np.load(first).shape == (HEIGHT // 4, WIDTH // 4)
