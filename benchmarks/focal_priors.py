"""A telemetry focal length as a prior: the demo on scenes whose DJI SRT `focal_len` is
exact, off by a share, or meant against the frame's width, side by side (issue 37, item 0).

For each case the same scene (preset, seed, every video's telemetry a per-frame DJI SRT:
positions and a 35 mm equivalent focal length, no orientation) is generated with its
`focal_len` written as the case says (`rdc.synthetic.telemetry.SrtFocal`), the demo runs on
it (`rdc.demo`, its own settings) and the dataset is scored against the truth. Printed as
one JSON object: per case, per video camera the true focal length (the scene's), the prior
step 3 read and the one step 4 refined (`Thorough/video_cameras.json`) with the refined
one's error, then the scores (frames with depth, median absolute relative error, outliers,
ATE, scale) and the pipeline's time. The first case, exact, is the reference: a prior off
should end with the same focal length and the same depth error.

Usage: `python benchmarks/focal_priors.py [--preset tiny|small] [--seed N] [--out DIR]
[--cases exact,long5,short10,width]`. With `--out`, each case's demo stays in
`DIR/<case>` (and a second run resumes it); without, a temporary folder is used.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from _common import add_names_option, add_scene_options, names_of, work_folder

from rdc.demo import run_demo
from rdc.memory import configure_memory
from rdc.options import PipelineOptions
from rdc.pipelines.driver import layout_of
from rdc.sfm.video_cameras import read_changes
from rdc.synthetic.telemetry import SrtFocal

CASES = {
    "exact": SrtFocal("diagonal", 0.0),
    "long5": SrtFocal("diagonal", 0.05),
    "short10": SrtFocal("diagonal", -0.10),
    "width": SrtFocal("width", 0.0),
}
"""The cases by name: how the SRT files write `focal_len`."""


def _true_focals(truth: Path) -> dict[str, float]:
    """The true focal length of each video (`fx`, pixels), by stem."""
    scene = json.loads((truth / "scene.json").read_text())
    return {stem: float(video["camera_params"][0]) for stem, video in scene["videos"].items()}


def run_case(root: Path, name: str, preset: str, seed: int) -> dict[str, Any]:
    with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
        result = run_demo(
            root, PipelineOptions(), preset=preset, seed=seed, telemetry="srt",
            srt_focal=CASES[name],
        )  # fmt: skip
    layout = layout_of(result.options)
    truth = _true_focals(root / "scene" / "truth")
    cameras = []
    for change in read_changes(layout.workspace.video_cameras):
        stems = [key.split("/")[-1] for key in change.camera.videos]
        true = truth[stems[0]]
        cameras.append(
            {
                "videos": stems,
                "true_focal_px": true,
                "prior_focal_px": round(change.prior_focal, 2),
                "refined_focal_px": round(change.refined_focal, 2),
                "prior_error": round(change.prior_focal / true - 1, 5),
                "refined_error": round(change.refined_focal / true - 1, 5),
            }
        )
    overall = result.scores["overall"]
    return {
        "srt_focal": CASES[name].to_json(),
        "cameras": cameras,
        "frames_in_truth": overall["frames_in_truth"],
        "frames_with_depth": overall["frames_with_depth"],
        "abs_rel_median": overall["abs_rel_median"],
        "outlier_rate": overall["outlier_rate"],
        "ate_rmse_m": overall["ate_rmse_m"],
        "scale": overall["scale"],
        "pipeline_s": round(result.pipeline_s, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_scene_options(parser, "tiny", "keep every case's demo here")
    add_names_option(parser, "--cases", list(CASES))
    args = parser.parse_args()
    names = names_of(parser, args.cases, list(CASES), "case")
    configure_memory()
    with work_folder(args.out, "rdc_f_") as out:
        report = {
            "preset": args.preset,
            "seed": args.seed,
            "cases": {name: run_case(out / name, name, args.preset, args.seed) for name in names},
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
