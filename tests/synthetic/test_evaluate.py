"""The evaluator scores the truth itself as perfect and a perturbed copy as expected."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_support import run_module

from rdc.errors import RdcError
from rdc.synthetic import evaluate, write_dataset_from_truth
from rdc.synthetic.alignment import umeyama
from rdc.synthetic.dataset_from_truth import block_min
from rdc.synthetic.evaluate import DepthStats
from rdc.synthetic.truth import load_truth


def test_block_min_ignores_infinite_values() -> None:
    depth = np.array([[1.0, np.inf, 5.0, 6.0], [3.0, 2.0, np.inf, np.inf]], dtype=np.float32)
    assert block_min(depth, 2).tolist() == [[1.0, 5.0]]
    assert np.isinf(block_min(np.full((4, 4), np.inf), 2)).all()
    assert block_min(depth, 1).tolist() == depth.tolist()


def test_umeyama_recovers_a_similarity() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    rotation = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix()
    y = 2.5 * x @ rotation.T + [1.0, 2.0, 3.0]
    sim = umeyama(x, y)
    assert np.isclose(sim.scale, 2.5)
    assert np.allclose(sim.rotation, rotation)
    assert np.allclose(sim.apply(x), y)


def test_histogram_median_is_within_half_a_percent() -> None:
    rng = np.random.default_rng(1)
    true = rng.uniform(5, 50, size=(200, 300)).astype(np.float32)
    gt = true * (1 + rng.normal(0, 0.03, size=true.shape)).astype(np.float32)
    stats = DepthStats()
    stats.add(gt, true)
    expected = np.median(np.abs(gt.astype(np.float64) - true) / true)
    assert stats.median() == pytest.approx(expected, rel=5e-3)


@pytest.fixture(scope="module")
def perfect_dataset(tiny_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dataset") / "dataset"
    return write_dataset_from_truth(tiny_scene / "truth", out)


def test_the_truth_itself_scores_perfect(tiny_scene: Path, perfect_dataset: Path) -> None:
    result = evaluate(tiny_scene / "truth", perfect_dataset)
    assert sorted(result["videos"]) == ["320x240/flight_01", "320x240/flight_02"]
    for metrics in [*result["videos"].values(), result["overall"]]:
        assert metrics["frames_in_truth"] == metrics["frames_with_depth"]
        assert metrics["frames_localized"] == metrics["frames_in_truth"]
        assert metrics["density"] == 1.0
        assert metrics["abs_rel_median"] == 0.0 and metrics["abs_rel_mean"] == 0.0
        assert metrics["outlier_rate"] == 0.0 and metrics["gt_on_sky_rate"] == 0.0
        assert metrics["a1"] == 1.0
        assert metrics["ate_rmse_m"] < 1e-9
        assert metrics["rotation_error_median_deg"] < 1e-4
        assert metrics["scale"] == pytest.approx(1.0, abs=1e-9)
    assert result["overall"]["frames_in_truth"] == 180


def test_the_dataset_from_the_truth_has_the_conversions_columns(perfect_dataset: Path) -> None:
    import pandas as pd

    from rdc.dataset.convert import METADATA_COLUMNS

    table = pd.read_csv(perfect_dataset / "320x240" / "flight_01" / "metadata.csv")
    assert list(table.columns) == METADATA_COLUMNS
    assert table["time"].tolist()[:3] == [0, 33333, 66667]  # 30 fps
    assert set(table["width"]) == {320} and set(table["camera_model"]) == {"PINHOLE"}


def test_cli_prints_one_json_object(tiny_scene: Path, perfect_dataset: Path) -> None:
    status, stdout, stderr = run_module(
        "rdc.cli.synthetic_evaluate", "--truth", tiny_scene / "truth", "--dataset", perfect_dataset
    )
    assert status == 0, stderr
    result = json.loads(stdout)
    assert result["overall"]["abs_rel_mean"] == 0.0
    status, _, stderr = run_module(
        "rdc.cli.synthetic_evaluate", "--truth", perfect_dataset, "--dataset", perfect_dataset
    )
    assert status == 2 and "scene.json" in stderr


def test_a_dataset_without_the_truth_videos_is_a_user_error(
    tiny_scene: Path, tmp_path: Path
) -> None:
    (tmp_path / "640x480" / "someone_else").mkdir(parents=True)
    np.save(tmp_path / "640x480" / "someone_else" / "someone_else_00001.npy", np.ones((2, 2)))
    with pytest.raises(RdcError):
        evaluate(tiny_scene / "truth", tmp_path)


def _perturb_depth(
    folder: Path, stem: str, truth_depths: list[np.ndarray]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Scale known pixels by 1.02 and 1.10, drop some, add GT on the sky; the new maps."""
    written = []
    for frame, true in enumerate(truth_depths, start=1):
        path = folder / f"{stem}_{frame:05d}.npy"
        depth = np.load(path)
        h, w = depth.shape
        depth[:, : int(0.6 * w)] *= np.float32(1.02)  # within 5 %: not outliers
        depth[:10, int(0.6 * w) :] *= np.float32(1.10)  # outliers
        depth[h - 10 :, :] = np.inf  # no ground truth there
        sky = np.argwhere(~np.isfinite(true[: h - 10]))
        if len(sky):
            depth[tuple(sky[0])] = 10.0  # ground truth where the truth is sky
        np.save(path, depth)
        written.append(depth)
    return written, truth_depths


def _perturb_poses(folder: Path) -> None:
    """Scale positions by 2, shift them +-0.1 m (true metres), rotate +-2 deg; drop frame 5."""
    poses = np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)
    for i, pose in enumerate(poses):
        sign = 1.0 if i % 2 == 0 else -1.0
        pose[:, 3] = 2.0 * (pose[:, 3] + sign * 0.1 * pose[:, 0])
        pose[:, :3] = pose[:, :3] @ Rotation.from_euler("z", sign * 2.0, degrees=True).as_matrix()
    poses[4] = np.nan
    np.savetxt(folder / "poses.txt", poses.reshape(len(poses), 12))


def test_a_perturbed_copy_gets_the_right_numbers(tiny_scene: Path, tmp_path: Path) -> None:
    truth_dir = tiny_scene / "truth"
    dataset = write_dataset_from_truth(truth_dir, tmp_path / "dataset", downscale=2)
    folder = dataset / "320x240" / "flight_01"
    video = load_truth(truth_dir).video("flight_01")
    # the truth downscaled by hand: minimum of the finite values of each 2 x 2 block
    truth_small = []
    for frame in video.frames:
        d = video.depth(frame)
        truth_small.append(d.reshape(120, 2, 160, 2).min(axis=(1, 3)))
    gts, trues = _perturb_depth(folder, "flight_01", truth_small)
    _perturb_poses(folder)
    gt, true = np.stack(gts), np.stack(trues)
    gt_ok, true_ok = np.isfinite(gt), np.isfinite(true)
    both = gt_ok & true_ok
    rel = np.abs(gt[both].astype(np.float64) - true[both]) / true[both]
    on_sky = int((gt_ok & ~true_ok).sum())
    judged = len(rel) + on_sky

    result = evaluate(truth_dir, dataset)
    m = result["videos"]["320x240/flight_01"]
    assert m["downscale"] == 2
    assert m["frames_with_depth"] == 90 and m["frames_localized"] == 89
    assert m["density"] == pytest.approx(both.sum() / true_ok.sum(), rel=1e-12)
    assert m["abs_rel_mean"] == pytest.approx(rel.mean(), rel=1e-9)
    assert m["abs_rel_median"] == pytest.approx(0.02, rel=5e-3)
    assert m["outlier_rate"] == pytest.approx(((rel > 0.05).sum() + on_sky) / judged, rel=1e-12)
    assert m["a1"] == pytest.approx((rel < 0.25).sum() / judged, rel=1e-9)
    assert m["gt_on_sky_rate"] == pytest.approx(on_sky / judged, rel=1e-12)
    assert 0.0 < m["outlier_rate"] < 0.2
    assert m["scale"] == pytest.approx(0.5, rel=2e-3)
    assert m["scale_error"] == pytest.approx(abs(m["scale"] - 1.0), abs=1e-12)
    assert m["ate_rmse_m"] == pytest.approx(0.1, rel=0.1)
    assert m["rotation_error_median_deg"] == pytest.approx(2.0, abs=0.1)
    untouched = result["videos"]["320x240/flight_02"]
    assert untouched["abs_rel_mean"] == 0.0 and untouched["ate_rmse_m"] < 1e-9
    overall = result["overall"]
    assert overall["frames_localized"] == 179
    assert 0 < overall["abs_rel_mean"] < m["abs_rel_mean"]
    # the videos' scale errors, 0.5 and 0: their median, their largest
    assert overall["scale_error"] == pytest.approx(m["scale_error"] / 2, abs=1e-9)
    assert overall["scale_error_max"] == m["scale_error"]
    assert untouched["scale_error"] < 1e-9


def test_missing_frames_lower_the_density(tiny_scene: Path, tmp_path: Path) -> None:
    truth_dir = tiny_scene / "truth"
    dataset = write_dataset_from_truth(truth_dir, tmp_path / "dataset", videos=["flight_02"])
    folder = dataset / "320x240" / "flight_02"
    video = load_truth(truth_dir).video("flight_02")
    finite = np.array([np.isfinite(video.depth(f)).sum() for f in video.frames])
    for frame in range(1, 11):
        (folder / f"flight_02_{frame:05d}.npy").unlink()
    result = evaluate(truth_dir, dataset)
    assert result["missing_videos"] == ["flight_01"]
    assert result["videos"]["flight_01"]["density"] == 0.0
    assert result["overall"]["frames_in_truth"] == 180
    m = result["videos"]["320x240/flight_02"]
    assert m["frames_with_depth"] == 80
    assert m["density"] == pytest.approx(finite[10:].sum() / finite.sum(), rel=1e-12)
    assert m["abs_rel_mean"] == 0.0
