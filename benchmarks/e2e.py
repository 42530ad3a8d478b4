"""Accuracy benchmark of the whole pipeline on a synthetic scene (issue 9's targets).

Runs the demo (`rdc.demo`: the scene generated once, `main_pipeline.py` at its
defaults, the converted dataset scored against the truth) and prints one
JSON object: the time of each step (wall), of the pipeline (`pipeline_s`, and its CPU
seconds, `pipeline_cpu_s`: this process's and its children's) and of the whole run, the
scene's generation included (`total_s`, `total_cpu_s`), and against the truth the share of frames
localized, the ground-truth pixel density, the median absolute relative error,
the outlier rate (GT pixels more than 5 % off the true depth), a1, the ATE after
a Sim3 alignment, and whether each target is met.

Targets on `small`: >= 95 % of frames localized, outliers <= 1 %, median
absolute relative error <= 1 %, ATE <= 10 cm, the whole run <= 20 minutes.

Usage: `python benchmarks/e2e.py [--preset small|tiny] [--out DIR] [--seed N] [--log FILE]`.
Without `--out` a temporary folder is used and removed; with it, a second run
resumes (steps already done are skipped: their times are then those of the
skip), so give a fresh folder to time a run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from _common import add_scene_options, total_cpu_s, work_folder

from rdc.demo import run_demo, step_times
from rdc.memory import configure_memory
from rdc.options import PipelineOptions

TARGETS = {
    "localized_share": (">=", 0.95),
    "outlier_rate": ("<=", 0.01),
    "abs_rel_median": ("<=", 0.01),
    "ate_rmse_m": ("<=", 0.10),
    "pipeline_s": ("<=", 20 * 60),
}


def _met(value: float | None, rule: tuple[str, float]) -> bool | None:
    if value is None:
        return None
    op, bound = rule
    return value >= bound if op == ">=" else value <= bound


def benchmark(out: Path, preset: str, seed: int, log: Path | None = None) -> dict[str, Any]:
    memory = configure_memory()  # as the scripts do (rdc.cli.entry_point)
    cpu_before = total_cpu_s()
    started = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
        result = run_demo(out, PipelineOptions(log=log), preset=preset, seed=seed)
    overall = result.scores["overall"]
    figures = {
        "localized_share": overall["frames_localized"] / overall["frames_in_truth"],
        "density": overall["density"],
        "abs_rel_median": overall["abs_rel_median"],
        "abs_rel_mean": overall["abs_rel_mean"],
        "outlier_rate": overall["outlier_rate"],
        "a1": overall["a1"],
        "ate_rmse_m": overall["ate_rmse_m"],
        "rotation_error_median_deg": overall["rotation_error_median_deg"],
        "scale": overall["scale"],
        "pipeline_s": round(result.pipeline_s, 1),
    }
    pipeline_cpu_s = round(result.pipeline_cpu_s, 1)
    return {
        "preset": preset,
        "seed": seed,
        "generation_s": round(result.generation_s, 1),
        **figures,
        "pipeline_cpu_s": pipeline_cpu_s,
        "total_cpu_s": round(total_cpu_s() - cpu_before, 1),
        "total_s": round(time.perf_counter() - started, 1),
        "memory_configured": memory,
        "frames_in_truth": overall["frames_in_truth"],
        "frames_localized": overall["frames_localized"],
        "frames_with_depth": overall["frames_with_depth"],
        "steps": step_times(result.reports),
        "videos": {
            name: {
                key: m[key]
                for key in (
                    "frames_localized",
                    "frames_in_truth",
                    "density",
                    "abs_rel_median",
                    "outlier_rate",
                    "ate_rmse_m",
                )
            }
            for name, m in result.scores["videos"].items()
        },
        "targets": {name: f"{op} {bound}" for name, (op, bound) in TARGETS.items()},
        "met": {name: _met(figures[name], rule) for name, rule in TARGETS.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_scene_options(parser, "small", "keep everything in this folder")
    parser.add_argument("--log", type=Path, default=None, help="the pipeline's full log")
    args = parser.parse_args()
    with work_folder(args.out, "rdc_e2e_") as out:
        report = benchmark(out, args.preset, args.seed, args.log)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
