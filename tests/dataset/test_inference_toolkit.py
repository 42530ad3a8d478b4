"""The original's toolkit names (`inference_toolkit`, `inferenceFramework`, `max_rot`,
`depth_evaluation` and its options), through the original README's example calls as written,
on the converted tiny scene."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from dataset_scene import HEIGHT, RESOLUTION, STEM, WIDTH, TinyScene
from evaluation_toolkit.dataset import EvaluationError
from tqdm import tqdm

from rdc.cli import construct_evaluation_metadata as cem_cli

TOOLKIT = Path(__file__).resolve().parents[2] / "evaluation_toolkit"

README_INFERENCE = """\
{import_line}

engine = inferenceFramework(dataset_root, evaluation_list, lambda x: x.transpose(2, 0, 1).astype(np.float32)[None]/255)

for sample in tqdm(engine):
    latest_frame, latest_intrinsics, _ = sample.get_frame()
    previous_frame, previous_intrinsics, previous_pose = sample.get_previous_frame(displacement=0.3)
    estimated_depth_map = my_model(latest_frame, previous_frame, previous_pose)
    engine.finish_frame(estimated_depth_map)
mean_inference_time, output_depth_maps = engine.finalize(output_path='output.npz')
"""  # noqa: E501 (the original README's inference example, verbatim but its import line)

README_EVALUATION = (
    "depth_evaluation --dataset_root /path/to/dataset/root --est_depth output1.npz output2.npz "
    "--algorithm_names name1 name2 --evaluation_list_path /path/to/evaluation_list.txt "
    "--flight_path_vector_list /path/to/fligt_path_vector_list.txt <--scale_invariant> "
    "<--mask_path /path/to/mask.npy> --output_figures /path/to/figures/folder"
)
"""The original README's evaluation command, verbatim (`<...>`: optional)."""


def _dataset(converted: TinyScene) -> tuple[Path, list[str]]:
    root = converted.dataset_root
    assert cem_cli.main(["--dataset_dir", str(root), "--min_shift", "1", "--seed", "3"]) == 0
    evaluation_list = (root / "test_files.txt").read_text().splitlines()
    assert evaluation_list
    return root, evaluation_list


def _my_model(latest: np.ndarray, previous: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """A stand-in method: 1 x 3 x H x W frames in [0, 1] (the README's transform) in, a depth
    map out, scaled by the pose's translation so that the pose is used."""
    assert latest.shape == previous.shape == (1, 3, HEIGHT // 2, WIDTH // 2)
    assert latest.dtype == np.float32 and latest.max() <= 1.0 and pose.shape == (3, 4)
    return np.full(latest.shape[-2:], 5.0 * max(float(np.linalg.norm(pose[:, 3])), 0.1))


@pytest.mark.parametrize(
    "import_line",
    [
        "from evaluation_toolkit import inferenceFramework",  # the original README's
        "from inference_toolkit import inferenceFramework",  # the original's module
        "from evaluation_toolkit.inference_toolkit import inferenceFramework",
    ],
)
def test_the_original_readmes_inference_example_runs_as_written(
    converted: TinyScene, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, import_line: str
) -> None:
    dataset_root, evaluation_list = _dataset(converted)
    monkeypatch.chdir(tmp_path)
    scope = {"np": np, "tqdm": tqdm, "my_model": _my_model}
    scope |= {"dataset_root": dataset_root, "evaluation_list": evaluation_list}
    exec(README_INFERENCE.format(import_line=import_line), scope)
    assert scope["mean_inference_time"] >= 0
    assert sorted(scope["output_depth_maps"]) == sorted(evaluation_list)
    with np.load(tmp_path / "output.npz") as npz:
        assert sorted(npz.files) == sorted(evaluation_list)
        assert npz[evaluation_list[0]].shape == (HEIGHT // 2, WIDTH // 2)


def test_max_rot_and_max_shift_as_the_original_names_them(converted: TinyScene) -> None:
    from inference_toolkit import inferenceFramework

    from evaluation_toolkit import InferenceFramework

    test_file = f"{RESOLUTION}/{STEM}/{STEM}_{9:05d}.jpg"
    engine = inferenceFramework(converted.dataset_root, [test_file], 10)  # max_shift, third
    assert isinstance(engine, InferenceFramework) and engine.max_shift == 10
    sample = engine[0]
    _, _, pose = sample.get_previous_frame(displacement=2.1, max_rot=1)
    _, _, today = InferenceFramework(converted.dataset_root, [test_file])[0].get_previous_frame(
        displacement=2.1, max_rotation=1.0
    )
    np.testing.assert_array_equal(pose, today)
    with pytest.raises(EvaluationError, match="rotated"):
        sample.get_previous_frame(displacement=2.1, max_rot=0.01)  # 0.02 rad per frame
    _, _, poses = sample.get_previous_frames(displacements=[1.0, 2.1], max_rot=1)
    assert len(poses) == 2
    with pytest.raises(TypeError, match="two frame transforms"):
        inferenceFramework(converted.dataset_root, [test_file], lambda x: x, lambda x: x)


def _depth_evaluation(*args: str) -> subprocess.CompletedProcess[str]:
    """`depth_evaluation ARGS`: the console script the toolkit's pyproject declares, run as
    its entry point runs it, from the toolkit's source tree."""
    scripts = tomllib.loads((TOOLKIT / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, function = scripts["depth_evaluation"].partition(":")
    code = f"import sys; from {module} import {function}; sys.exit({function}())"
    path = os.pathsep.join([str(TOOLKIT), os.environ.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"},
    )


def test_depth_evaluation_as_the_original_readme_calls_it(
    converted: TinyScene, tmp_path: Path
) -> None:
    help_text = _depth_evaluation("--help")
    assert help_text.returncode == 0, help_text.stderr
    for option in ("--est_depth", "--algorithm_names", "--output_figures", "--mask_path"):
        assert option in help_text.stdout, option
    installed = Path(sys.executable).parent / "depth_evaluation"
    if installed.is_file():  # the toolkit installed in this environment: its script too
        result = subprocess.run([str(installed), "--help"], capture_output=True, text=True)
        assert result.returncode == 0 and "--output_figures" in result.stdout, result.stderr

    dataset_root, evaluation_list = _dataset(converted)
    shape = (HEIGHT // 2, WIDTH // 2)
    for name, depth_m in (("output1", 4.0), ("output2", 8.0)):
        np.savez(tmp_path / f"{name}.npz", **{f: np.full(shape, depth_m) for f in evaluation_list})
    np.save(tmp_path / "mask.npy", np.ones(shape, dtype=bool))
    filled = {
        "/path/to/dataset/root": str(dataset_root),
        "output1.npz": str(tmp_path / "output1.npz"),
        "output2.npz": str(tmp_path / "output2.npz"),
        "/path/to/evaluation_list.txt": str(dataset_root / "test_files.txt"),
        "/path/to/fligt_path_vector_list.txt": str(dataset_root / "fpv.txt"),
        "/path/to/mask.npy": str(tmp_path / "mask.npy"),
        "/path/to/figures/folder": str(tmp_path / "figures"),
    }
    words = README_EVALUATION.replace("<", "").replace(">", "").split()
    assert words[0] == "depth_evaluation"
    result = _depth_evaluation(*[filled.get(word, word) for word in words[1:]])
    assert result.returncode == 0, result.stderr
    results = pd.read_csv(tmp_path / "figures" / "results.csv")
    assert sorted(set(results["algorithm"])) == ["name1", "name2"]
    # --scale_invariant: both constants scaled to the ground truth's median, the same scores
    pooled = results[results["averaging"] == "pooled"].set_index("algorithm")
    assert pooled.loc["name1", "AbsRel"] == pytest.approx(pooled.loc["name2", "AbsRel"])
    assert (tmp_path / "figures" / "results.html").is_file()
