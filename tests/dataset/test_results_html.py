"""The toolkit's `results.html`: its tables are `results.csv`'s, with the per-image spread."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
from evaluation_toolkit.evaluation import evaluate, write_results
from evaluation_toolkit.metrics import METRICS, MetricAccumulator


def _evaluation(tmp_path: Path) -> Path:
    """Two frames, a perfect and a 10 % high estimate; results in `tmp_path/out`."""
    (tmp_path / "scene").mkdir()
    files = []
    for k in (1, 2):
        gt = np.full((6, 8), float(k), dtype=np.float32)
        gt[0] = np.inf
        np.save(tmp_path / "scene" / f"f{k}.npy", gt)
        files.append(f"scene/f{k}.jpg")
    np.savez(
        tmp_path / "perfect.npz", **{f: np.full((6, 8), float(i + 1)) for i, f in enumerate(files)}
    )
    np.savez(
        tmp_path / "high.npz", **{f: np.full((6, 8), 1.1 * (i + 1)) for i, f in enumerate(files)}
    )
    estimates = {"perfect": tmp_path / "perfect.npz", "high <10%>": tmp_path / "high.npz"}
    result = evaluate(tmp_path, estimates, files)
    write_results(result, tmp_path / "out")
    return tmp_path / "out"


def test_per_image_metrics_are_kept_in_order() -> None:
    accumulator = MetricAccumulator()
    accumulator.add_image(np.array([2.0]), np.array([1.0]))
    accumulator.add_image(np.array([1.0]), np.array([1.0]))
    assert [m["AbsRel"] for m in accumulator.per_image] == [1.0, 0.0]


def test_results_html_holds_the_csv_tables_and_the_plots(tmp_path: Path) -> None:
    out = _evaluation(tmp_path)
    page = (out / "results.html").read_text()
    assert "<script" not in page and "http" not in page
    assert "<h2>perfect</h2>" in page and "<h2>high &lt;10%&gt;</h2>" in page  # escaped
    with open(out / "results.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    high = next(r for r in rows if r["algorithm"] == "high <10%>" and r["averaging"] == "pooled")
    assert float(high["AbsRel"]) == np.float64(0.1).round(6)
    assert f"<td>{float(high['AbsRel']):.4g}</td>" in page
    assert page.count("<th>averaging</th>") == 2  # one table per algorithm
    assert page.count("<th>median</th>") == 2  # and its per-image quantiles
    for metric in METRICS:
        assert f"<th>{metric}</th>" in page
    images = re.findall(r'<img src="([^"]+)"', page)
    assert "per_image_distributions.png" in images and "depth_distributions.png" in images
    assert all((out / src).is_file() for src in images)


def test_results_html_without_plots(tmp_path: Path) -> None:
    (tmp_path / "s").mkdir()
    np.save(tmp_path / "s" / "f.npy", np.ones((2, 2), np.float32))
    np.savez(tmp_path / "e.npz", **{"s/f.jpg": np.ones((2, 2))})
    result = evaluate(tmp_path, {"e": tmp_path / "e.npz"}, ["s/f.jpg"])
    written = write_results(result, tmp_path / "out", plots=False)
    assert [p.name for p in written] == ["results.csv", "results.md", "results.html"]
    page = written[-1].read_text()
    assert "<img" not in page and "<h2>e</h2>" in page


def test_difference_distributions_global_and_per_ground_truth_depth(tmp_path: Path) -> None:
    """The original's global and GT-wise histograms of estimate - ground truth."""
    out = _evaluation(tmp_path)
    images = re.findall(r'<img src="([^"]+)"', (out / "results.html").read_text())
    assert "difference_distributions.png" in images
    per_depth = sorted(p.name for p in out.glob("difference_per_gt_depth_*.png"))
    assert per_depth == [
        "difference_per_gt_depth_high_10_.png",
        "difference_per_gt_depth_perfect.png",
    ]


def test_output_samples_color_the_ground_truth_and_each_estimate_alike(tmp_path: Path) -> None:
    from evaluation_toolkit.evaluation import main
    from evaluation_toolkit.samples import colorize
    from PIL import Image

    out = _evaluation(tmp_path)
    (tmp_path / "scene" / "f1.jpg").write_bytes(b"an image")
    args = [
        "--dataset_root", str(tmp_path), "--est_depth", str(tmp_path / "perfect.npz"),
        str(tmp_path / "high.npz"), "--algorithm_names", "perfect", "high",
        "--eval", str(tmp_path / "list.txt"), "--output_dir", str(out), "--output_samples", "5",
    ]  # fmt: skip
    (tmp_path / "list.txt").write_text("scene/f1.jpg\nscene/f2.jpg\n")
    assert main(args) == 0
    samples = out / "samples"
    names = sorted(p.name for p in samples.iterdir())
    assert names == [
        "f1.jpg",
        "f1_GT.png",
        "f1_high.png",
        "f1_perfect.png",
        "f2_GT.png",
        "f2_high.png",
        "f2_perfect.png",
    ]  # fmt: skip  (5 asked, 2 frames; f2 has no image)
    gt = np.asarray(Image.open(samples / "f1_GT.png"))
    perfect = np.asarray(Image.open(samples / "f1_perfect.png"))
    assert (gt[0] == 0).all()  # no ground truth (inf): black
    np.testing.assert_array_equal(gt[1:], perfect[1:])  # the same depth, the same color
    high = np.asarray(Image.open(samples / "f1_high.png"))
    np.testing.assert_array_equal(high[1:], perfect[1:])  # past the farthest truth: saturated
    near, middle, far, unknown = colorize(np.array([[0.0, 5.0, 10.0, np.nan]]), 10.0)[0]
    assert near[0] == 255 and near[2] == 0  # near is red
    assert far[2] > far[1] and len({tuple(near), tuple(middle), tuple(far)}) == 3
    assert (unknown == 0).all()
    assert main([*args[:-1], "-1"]) == 2  # a negative count is refused
