"""Benchmark of photogrammetry and video localization (steps 1 to 6) on a synthetic scene.

Generates the scene (once), runs steps 1 to 6 of `main_pipeline.py` with the
demo's settings (`rdc.demo.DEMO_SETTINGS`), and prints one JSON object:

- `steps`: seconds of each step; `timeline`: every progress message of the
  photogrammetry (`rdc.sfm`) and of the runner with the seconds until the
  next one, which splits steps 4 and 6 into their sub-steps (extraction,
  matching, mapping, bundle adjustment; per video: low-fps mapping, merging,
  each chunk's registration, filtering);
- `georef`: the georegistered thorough model against the truth, no alignment
  (`rdc.synthetic.model_errors`): median / max camera centre error (m),
  median rotation error (deg); targets 0.5 m and 0.5 deg;
- per video: frames in the truth, frames registered in its final model (and
  the share), and the final model's camera errors in the world frame (they
  include the georegistration's error: the lidar registration, step 8,
  removes most of it; `benchmarks/e2e.py` measures the ATE after Sim3).

Usage: `python benchmarks/sfm.py [--preset small|tiny] [--out DIR] [--seed N]`.
Give a fresh `--out` to time a run (a second run in the same folder resumes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

PROJECT_ROOT = Path(__file__).resolve().parents[1]
if str(PROJECT_ROOT) not in sys.path:  # run from a checkout without installing rdc
    sys.path.insert(0, str(PROJECT_ROOT))

from rdc.demo import DemoFolders, demo_options, step_times  # noqa: E402
from rdc.layout import Layout  # noqa: E402
from rdc.options import PipelineOptions  # noqa: E402
from rdc.pipeline import run_pipeline  # noqa: E402
from rdc.synthetic.generate import generate  # noqa: E402
from rdc.synthetic.model_errors import model_errors  # noqa: E402
from rdc.synthetic.truth import load_truth  # noqa: E402

LAST_STEP = 6


class Timeline(logging.Handler):
    """Records (seconds since start, logger, message) of the loggers it is attached to."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.started = time.perf_counter()
        self.events: list[tuple[float, str, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.events.append((time.perf_counter() - self.started, record.name, record.getMessage()))

    def report(self, end_s: float) -> list[dict[str, Any]]:
        out = []
        for i, (t, name, message) in enumerate(self.events):
            following = self.events[i + 1][0] if i + 1 < len(self.events) else end_s
            seconds = round(following - t, 1)
            out.append({"t": round(t, 1), "s": seconds, "who": name, "what": message})
        return out


def benchmark(out: Path, preset: str, seed: int) -> dict[str, Any]:
    folders = DemoFolders(out.resolve())
    started = time.perf_counter()
    generate(folders.scene, preset, seed)
    generation_s = time.perf_counter() - started
    options = demo_options(PipelineOptions(), folders)
    options = replace(options, skip_step=tuple(range(LAST_STEP + 1, 12)))
    timeline = Timeline()
    for name in ("rdc.sfm", "rdc.steps"):
        logging.getLogger(name).addHandler(timeline)
    started = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
        reports = run_pipeline(options, lidar=True)
    pipeline_s = time.perf_counter() - started

    truth = load_truth(folders.truth)
    layout = Layout.from_folders(
        folders.input, folders.workspace, folders.raw_output, folders.converted_output
    )
    videos: dict[str, Any] = {}
    for stem in truth.video_stems:
        video = truth.video(stem)
        width, height = video.camera.width, video.camera.height
        final = layout.raw.video_models(f"{width}x{height}", stem).final_model
        errors = model_errors(folders.truth, final) if final.exists() else {"images": 0}
        videos[stem] = {
            "mapping_only": not video.has_depth,
            "frames_in_truth": len(video.frames),
            "frames_registered": errors["images"],
            "registered_share": round(errors["images"] / len(video.frames), 4),
            **{k: v for k, v in errors.items() if k != "images"},
        }
    # videos under Videos/no_groundtruth are for mapping only: not localized, not counted
    localized = [v for v in videos.values() if not v["mapping_only"]]
    registered = sum(v["frames_registered"] for v in localized)
    in_truth = sum(v["frames_in_truth"] for v in localized)
    return {
        "preset": preset,
        "seed": seed,
        "generation_s": round(generation_s, 1),
        "steps_1_to_6_s": round(pipeline_s, 1),
        "steps": step_times(reports),
        "frames_in_truth": in_truth,
        "frames_registered": registered,
        "registered_share": round(registered / in_truth, 4) if in_truth else None,
        "georef": model_errors(folders.truth, layout.workspace.georef),
        "videos": videos,
        "timeline": timeline.report(pipeline_s),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=("tiny", "small"), default="small")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="keep everything in this folder")
    args = parser.parse_args()
    if args.out is not None:
        report = benchmark(args.out, args.preset, args.seed)
    else:
        with tempfile.TemporaryDirectory(prefix="rdc_sfm_") as tmp:
            report = benchmark(Path(tmp), args.preset, args.seed)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
