"""The toolkit's metric formulas and averagings against values computed by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from evaluation_toolkit.evaluation import EvaluationOptions, evaluate, valid_pixels
from evaluation_toolkit.metrics import METRICS, MetricAccumulator, depth_metrics


def test_metrics_of_three_pixels() -> None:
    gt = np.array([1.0, 2.0, 4.0])
    estimate = np.array([2.0, 2.0, 2.5])
    m = depth_metrics(estimate, gt)
    assert set(m) == set(METRICS)
    ln2, ln16 = math.log(2.0), math.log(1.6)
    assert m["AbsDiff"] == pytest.approx((1 + 0 + 1.5) / 3)
    assert m["StdDiff"] == pytest.approx(math.sqrt((1 + 0 + 2.25) / 3))
    assert m["AbsRel"] == pytest.approx((1 + 0 + 1.5 / 4) / 3)
    assert m["SqRel"] == pytest.approx((1 + 0 + 2.25 / 4) / 3)
    assert m["StdRel"] == pytest.approx(math.sqrt((1 + 0 + (1.5 / 4) ** 2) / 3))
    assert m["AbsLog"] == pytest.approx((ln2 + 0 + ln16) / 3)
    assert m["StdLog"] == pytest.approx(math.sqrt((ln2**2 + ln16**2) / 3))
    mean_d = (ln2 - ln16) / 3  # log e - log g: +ln 2, 0, -ln 1.6
    assert m["SILog"] == pytest.approx(math.sqrt((ln2**2 + ln16**2) / 3 - mean_d**2))
    # ratios 2, 1, 1.6 against 1.25, 1.5625, 1.953125
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((1 / 3, 1 / 3, 2 / 3))


def test_averagings_pooled_per_image_norm_lognorm() -> None:
    accumulator = MetricAccumulator()
    accumulator.add_image(np.array([2.0, 2.0]), np.array([1.0, 3.0]))  # errors 1, 1
    accumulator.add_image(np.array([10.0, 10.0, 10.0, 12.0]), np.full(4, 10.0))  # 0, 0, 0, 2
    results = accumulator.results()
    assert results["pooled"]["AbsDiff"] == pytest.approx(4 / 6)
    assert results["per_image"]["AbsDiff"] == pytest.approx((1 + 0.5) / 2)
    # depth bins 1, 3 and 10 m (log bins 0, 11, 23): bin means 1, 1, 0.5
    assert results["norm"]["AbsDiff"] == pytest.approx(2.5 / 3)
    assert results["lognorm"]["AbsDiff"] == pytest.approx(2.5 / 3)
    assert results["norm"]["StdDiff"] == pytest.approx(1.0)  # bin means of e^2: 1, 1, 1
    assert results["per_image"]["StdDiff"] == pytest.approx((1 + 1) / 2)
    assert results["pooled"]["StdDiff"] == pytest.approx(math.sqrt(6 / 6))


def test_valid_pixels_clip_resize_mask_and_scale() -> None:
    gt = np.array([[1.0, 2.0], [np.inf, 300.0]], dtype=np.float32)
    options = EvaluationOptions(min_depth=0.5, max_depth=250.0)
    valid, g, e = valid_pixels(gt, np.array([[0.1, 3.0], [1.0, 1.0]]), options)
    assert valid.tolist() == [[True, True], [False, False]]
    np.testing.assert_allclose(e, [0.5, 3.0])  # clipped to min_depth
    mask = np.array([[False, True], [True, True]])
    _, g, _ = valid_pixels(gt, np.ones((1, 1)), options, mask)  # resized 1x1 -> 2x2
    np.testing.assert_allclose(g, [2.0])
    scaled = EvaluationOptions(scale_invariant=True)
    _, g, e = valid_pixels(gt, 2 * np.nan_to_num(gt, posinf=1.0), scaled)
    np.testing.assert_allclose(e, g)


def test_evaluate_a_perfect_and_a_doubled_estimate(tmp_path: Path) -> None:
    gt = np.array([[1.0, 2.0], [4.0, np.inf]], dtype=np.float32)
    (tmp_path / "scene").mkdir()
    np.save(tmp_path / "scene" / "f.npy", gt)
    files = ["scene/f.jpg"]
    np.savez(tmp_path / "perfect.npz", **{files[0]: np.nan_to_num(gt, posinf=1.0)})
    np.savez(tmp_path / "double.npz", **{files[0]: 2 * np.nan_to_num(gt, posinf=1.0)})
    estimates = {"perfect": tmp_path / "perfect.npz", "double": tmp_path / "double.npz"}
    result = evaluate(tmp_path, estimates, files)
    rows = {(r["algorithm"], r["averaging"]): r for r in result.rows()}
    assert len(rows) == 8
    assert rows[("perfect", "pooled")]["AbsDiff"] == 0 and rows[("perfect", "norm")]["a1"] == 1
    assert rows[("double", "pooled")]["AbsRel"] == pytest.approx(1.0)
    assert rows[("double", "pooled")]["SILog"] == pytest.approx(0.0, abs=1e-12)
    invariant = evaluate(
        tmp_path, estimates, files, options=EvaluationOptions(scale_invariant=True)
    )
    assert invariant.rows()[4]["AbsDiff"] == pytest.approx(0.0, abs=1e-12)
