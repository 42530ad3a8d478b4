"""EuRoC input scored end to end: a synthetic scene written as EuRoC MAV sequences,
converted by `convert_euroc.py`, run through `main_pipeline.py` and scored against its truth.

The scene (`--preset`, `--seed`) is generated once in `OUT/scene`; each of its videos
becomes a sequence `V1_<NN>_synthetic` of `OUT/euroc` (`rdc.synthetic.euroc`: grayscale
PNG frames, the true poses as the ground truth of a sensor that is not the camera, the
first lidar scan in a scanner frame placed by `T_WR`); `convert_euroc.py`'s work
(`rdc.media.euroc.convert_euroc`) makes `OUT/converted/V1`, the pipeline's input as EuRoC
gives it: no pictures, no GPS (the positions are the Vicon room's, exact, with
`location_valid` 1 and `indoor` 1), gray videos, the cloud as a PLY in that frame. The
pipeline runs at its defaults on it (`OUT/workspace`, `OUT/raw_output`,
`OUT/converted_output`), and `rdc.synthetic.evaluate` scores the dataset against the
truth renamed to the converted videos (`OUT/truth`, `write_converted_truth`).

Prints one JSON object: the seconds of the scene, of the EuRoC writing, of the
conversion, of the pipeline (and each step) and its CPU seconds, and against the truth
the shares of frames localized and with depth, the density, the median and mean absolute
relative error, the outlier rate, a1, the ATE, the median rotation error, the scale and
its error, overall and per video. A pipeline that stops says where (`error`).

By default only the scene's orbit (`flight_01`) is filmed: the tiny scene's two videos
barely overlap, so that without its pictures step 4 maps one of them only (61 of its 100
images, below the 80 % the thorough model must hold), and stops.

Usage: `python benchmarks/euroc.py [--preset tiny|small] [--seed N] [--out DIR] [--log FILE]
[--videos flight_01,...|all]` (the videos filmed, each a sequence; a temporary folder
without `--out`; with it a second run resumes the pipeline).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from _common import add_scene_options, total_cpu_s, work_folder

from rdc.demo import step_times
from rdc.memory import configure_memory
from rdc.options import PipelineOptions

SCORES = (
    "density", "abs_rel_median", "abs_rel_mean", "outlier_rate", "a1", "ate_rmse_m",
    "rotation_error_median_deg", "scale", "scale_error",
)  # fmt: skip


def _figures(metrics: dict[str, Any]) -> dict[str, Any]:
    truth = metrics["frames_in_truth"]
    return {
        "frames_in_truth": truth,
        "localized_share": metrics["frames_localized"] / truth if truth else None,
        "depth_share": metrics["frames_with_depth"] / truth if truth else None,
        **{key: metrics.get(key) for key in SCORES},
    }


def benchmark(
    out: Path, preset: str, seed: int, log: Path | None, videos: list[str] | None = None
) -> dict[str, Any]:
    from rdc.media.euroc import convert_euroc
    from rdc.pipelines.main import run_pipeline
    from rdc.sfm.profile import cpu_seconds
    from rdc.synthetic.euroc import write_converted_truth, write_euroc
    from rdc.synthetic.evaluate import evaluate
    from rdc.synthetic.generate import generate

    memory = configure_memory()
    cpu_before, started = total_cpu_s(), time.perf_counter()
    report: dict[str, Any] = {"preset": preset, "seed": seed, "videos_filmed": videos or "all"}
    report["memory_configured"] = memory

    def timed(name: str, action: Any) -> Any:
        began = time.perf_counter()
        value = action()
        report[f"{name}_s"] = round(time.perf_counter() - began, 1)
        return value

    scene = timed("generation", lambda: generate(out / "scene", preset, seed))
    euroc, truth = out / "euroc", out / "truth"
    if not (euroc / "done").is_file():
        sequences = timed("euroc_writing", lambda: write_euroc(scene, euroc, videos=videos))
        write_converted_truth(scene, sequences, truth)
        (euroc / "done").write_text("\n".join(s.converted_stem for s in sequences) + "\n")
    if not (out / "converted" / "V1" / "colmap_from_GT").is_dir():
        timed("conversion", lambda: convert_euroc(euroc, out / "converted"))
    options = replace(
        PipelineOptions(log=log),
        input_folder=out / "converted" / "V1",
        workspace=out / "workspace",
        raw_output_folder=out / "raw_output",
        converted_output_folder=out / "converted_output",
        resume_work=True,
    )
    began, cpu = time.perf_counter(), cpu_seconds()
    reports = []
    try:
        with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
            reports = run_pipeline(options, lidar=True)
    except Exception as error:  # say where the pipeline stopped, and still report
        report["error"] = f"{type(error).__name__}: {error}"[:1000]
    report["pipeline_s"] = round(time.perf_counter() - began, 1)
    report["pipeline_cpu_s"] = round(cpu_seconds() - cpu, 1)
    report["steps"] = step_times(reports)
    dataset = out / "converted_output" / "dataset"
    if "error" not in report and dataset.is_dir():
        scores = evaluate(truth, dataset)
        (out / "scores.json").write_text(json.dumps(scores, indent=2) + "\n")
        report.update(_figures(scores["overall"]))
        report["videos"] = {name: _figures(m) for name, m in scores["videos"].items()}
    report["total_s"] = round(time.perf_counter() - started, 1)
    report["total_cpu_s"] = round(total_cpu_s() - cpu_before, 1)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_scene_options(parser, "tiny", "keep everything in this folder")
    parser.add_argument("--log", type=Path, default=None, help="the pipeline's full log")
    parser.add_argument(
        "--videos",
        default="flight_01",
        help="the scene's videos filmed, comma-separated, or 'all' (default: the orbit)",
    )
    args = parser.parse_args()
    videos = None if args.videos == "all" else [v for v in args.videos.split(",") if v]
    with work_folder(args.out, "rdc_euroc_") as out:
        report = benchmark(out, args.preset, args.seed, args.log, videos)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
