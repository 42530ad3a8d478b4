"""Defaults by measurement (issue 35): the demo at `main_pipeline.py`'s defaults and with
each measured option at another value, one variant after the other on the same scene.

The scene (preset, seed) is generated once in `OUT/scene`; each variant runs the demo
(`rdc.demo`: `main_pipeline.py` at its defaults, but for the demo's folders) on a copy of
it (hard links) in `OUT/<variant>`, with the variant's options changed. Printed as one JSON
object: per variant, the options it changed, the scores against the truth (frames with
depth, median absolute relative error, outliers, ATE, density), the pipeline's time and
its steps' times. A variant whose options are the defaults is not run again: it says so
(`"same_as": "defaults"`).

Usage: `python benchmarks/defaults.py [--preset tiny|small] [--seed N] [--out DIR]
[--variants defaults,vocab_tree,...]`. With `--out`, a second run resumes each variant's
steps (their times are then the skips'): give a fresh folder to time them.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from _common import add_names_option, add_scene_options, names_of, work_folder

from rdc.demo import run_demo, step_times
from rdc.memory import configure_memory
from rdc.options import MatchMethod, PipelineOptions, default_of
from rdc.synthetic.generate import generate

VARIANTS: dict[str, dict[str, Any]] = {
    "defaults": {},
    "vocab_tree": {"match_method": MatchMethod.VOCAB_TREE},
    "spatial": {"match_method": MatchMethod.SPATIAL},
    "auto": {"match_method": MatchMethod.AUTO},
    "filter": {"filter_models": True},
    "no_filter": {"filter_models": False},
    "splats": {"splats": True},
    "no_splats": {"splats": False},
    "frames_100": {"total_frames": 100},
    "frames_200": {"total_frames": 200},
    "frames_500": {"total_frames": 500},
}
"""The variants by name: the options they set."""

STEPS_SHOWN = ("4", "6", "7", "9", "10")


def changed(settings: dict[str, Any]) -> dict[str, Any]:
    """The settings of a variant that differ from the defaults."""
    return {name: value for name, value in settings.items() if value != default_of(name)}


def run_variant(out: Path, name: str, preset: str, seed: int) -> dict[str, Any]:
    root = out / name
    if not (root / "scene").exists():
        root.mkdir(parents=True, exist_ok=True)
        shutil.copytree(out / "scene", root / "scene", copy_function=os.link)
    settings = changed(VARIANTS[name])
    with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
        result = run_demo(root, dataclasses.replace(PipelineOptions(), **settings), preset, seed)
    overall = result.scores["overall"]
    steps = step_times(result.reports)
    return {
        "changed": {key: str(value) for key, value in settings.items()},
        "frames_in_truth": overall["frames_in_truth"],
        "frames_localized": overall["frames_localized"],
        "frames_with_depth": overall["frames_with_depth"],
        "abs_rel_median": overall["abs_rel_median"],
        "outlier_rate": overall["outlier_rate"],
        "ate_rmse_m": overall["ate_rmse_m"],
        "density": overall["density"],
        "pipeline_s": round(result.pipeline_s, 1),
        "pipeline_cpu_s": round(result.pipeline_cpu_s, 1),
        "steps_s": {n: steps[n]["s"] for n in STEPS_SHOWN if n in steps},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_scene_options(parser, "tiny", "keep every variant's demo here")
    add_names_option(parser, "--variants", list(VARIANTS))
    args = parser.parse_args()
    names = names_of(parser, args.variants, list(VARIANTS), "variant")
    configure_memory()
    with work_folder(args.out, "rdc_d_") as out:
        with contextlib.redirect_stdout(sys.stderr):
            generate(out / "scene", args.preset, args.seed)
        variants: dict[str, Any] = {}
        for name in names:
            if name != "defaults" and not changed(VARIANTS[name]):
                variants[name] = {"same_as": "defaults"}
                continue
            variants[name] = run_variant(out, name, args.preset, args.seed)
    print(json.dumps({"preset": args.preset, "seed": args.seed, "variants": variants}, indent=2))


if __name__ == "__main__":
    main()
