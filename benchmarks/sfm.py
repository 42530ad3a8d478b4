"""Benchmark of photogrammetry and video localization (steps 1 to 6) on a synthetic scene,
by pycolmap and, side by side, by the COLMAP executable (`--colmap`).

Generates the scene (once), then runs steps 1 to 6 of `main_pipeline.py` with the
demo's settings (`rdc.demo.demo_options`: the defaults, in the demo's folders) with
each backend, in a workspace of its own: pycolmap (`OUT/pycolmap`), and COLMAP
(`OUT/colmap`, the same options plus `--colmap EXE`) where an executable is found
(`colmap` on the PATH, or `--colmap EXE`; `--colmap none` skips it). Then a matching
benchmark on the scene's pictures: their features extracted by each backend, and
the same features (pycolmap's) matched exhaustively by each backend, without and with
guided matching (`--guided_matching`), each `--repeats` times (medians).

Prints one JSON object; per backend (`pycolmap`, `colmap`):

- `steps`: seconds of each step; `timeline`: every progress message of the
  photogrammetry (`rdc.sfm`) and of the runner with the seconds until the
  next one, which splits steps 4 and 6 into their sub-steps (extraction,
  matching, mapping, bundle adjustment; per video: low-fps mapping, merging,
  each chunk's registration, filtering);
- `georef`: the georegistered thorough model against the truth, no alignment
  (`rdc.synthetic.model_errors`): median / max camera centre error (m),
  median rotation error (deg); targets 0.5 m and 0.5 deg;
- `profiles`: for steps 4 and 6, the time (wall and CPU) in feature extraction,
  matching (with the pairs matched and how many gave a verified geometry), the
  vocabulary tree, mapping, registration, bundle adjustment and triangulation, and the
  share of the pairs matched for nothing (`rdc.sfm.profile`);
- per video: frames in the truth, frames registered in its final model (and
  the share), and the final model's camera errors in the world frame (they
  include the georegistration's error: the lidar registration, step 8,
  removes most of it; `benchmarks/e2e.py` measures the ATE after Sim3);

`ratios`: COLMAP's seconds over pycolmap's, for steps 1 to 6 and each step;
`matching`: per backend the extraction's and each matching's median seconds, the
pairs verified and their inlier matches, and the ratios (COLMAP over pycolmap, guided
over plain).

Usage: `python benchmarks/sfm.py [--preset small|tiny] [--out DIR] [--seed N]
[--colmap EXE|none] [--repeats N] [--no_matching]`.
Give a fresh `--out` to time a run (a second run in the same folder resumes).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import logging
import shutil
import sqlite3
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from _common import add_scene_options, median_s, work_folder

from rdc.demo import DemoFolders, demo_options, step_times
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.pipelines.main import run_pipeline
from rdc.sfm.backend import (
    ExhaustivePairing,
    ExtractionOptions,
    MatchingOptions,
    PhotogrammetryBackend,
)
from rdc.sfm.colmap_backend import ColmapBackend
from rdc.sfm.profile import SfmProfile
from rdc.sfm.pycolmap_backend import PycolmapBackend
from rdc.synthetic.generate import generate
from rdc.synthetic.model_errors import model_errors
from rdc.synthetic.truth import load_truth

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


def run_backend(folders: DemoFolders, root: Path, colmap: str | None) -> dict[str, Any]:
    """Steps 1 to 6 on the scene of `folders`, in `root`'s workspace, by pycolmap or (with
    `colmap`) by that executable; their times and what they registered."""
    options = demo_options(PipelineOptions(), folders)
    options = replace(
        options,
        workspace=root / "workspace",
        raw_output_folder=root / "raw_output",
        converted_output_folder=root / "converted_output",
        skip_step=tuple(range(LAST_STEP + 1, 12)),
        colmap=Path(colmap) if colmap is not None else None,
    )
    timeline = Timeline()
    loggers = [logging.getLogger(name) for name in ("rdc.sfm", "rdc.steps")]
    for logger in loggers:
        logger.addHandler(timeline)
    started = time.perf_counter()
    try:
        with contextlib.redirect_stdout(sys.stderr):  # the run's summary; stdout is the JSON
            reports = run_pipeline(options, lidar=True)
    finally:
        for logger in loggers:
            logger.removeHandler(timeline)
    pipeline_s = time.perf_counter() - started

    truth = load_truth(folders.truth)
    layout = Layout.from_folders(
        folders.input, options.workspace, options.raw_output_folder, options.converted_output_folder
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
        "colmap": colmap,
        "steps_1_to_6_s": round(pipeline_s, 1),
        "steps": step_times(reports),
        "frames_in_truth": in_truth,
        "frames_registered": registered,
        "registered_share": round(registered / in_truth, 4) if in_truth else None,
        "georef": model_errors(folders.truth, layout.workspace.georef),
        "videos": videos,
        "profiles": {key: profile_of(layout, key) for key in PROFILED_STEPS},
        "timeline": timeline.report(pipeline_s),
    }


PROFILED_STEPS = ("thorough_photogrammetry", "video_localization")


def profile_of(layout: Layout, step_key: str) -> dict[str, Any] | None:
    """Where a step's photogrammetry time went (`rdc.sfm.profile`): per phase its wall and
    CPU seconds, the images, the pairs matched and verified; the wasted pairs' share."""
    path = layout.workspace.sfm_profile(step_key)
    return SfmProfile.read(path).to_json() if path.is_file() else None


def _verified(database: Path) -> dict[str, int]:
    with contextlib.closing(sqlite3.connect(database)) as db:
        pairs, inliers = db.execute(
            "SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM two_view_geometries WHERE rows > 0"
        ).fetchone()
    return {"verified_pairs": int(pairs), "inlier_matches": int(inliers)}


def _extract(
    backend: PhotogrammetryBackend,
    image_root: Path,
    names: list[str],
    work: Path,
    features: Path,
    run: int,
) -> None:
    """Extract into a fresh database (pycolmap's first one is kept as `features`)."""
    database = work / f"extract_{backend.name}_{run}.db"
    backend.extract_features(database, image_root, names, ExtractionOptions())
    if backend.name == "pycolmap" and not features.exists():
        shutil.copyfile(database, features)
    database.unlink()


def _match(
    backend: PhotogrammetryBackend, features: Path, copy: Path, guided: bool, run: int
) -> None:
    """Exhaustive matching of a fresh copy of `features`."""
    shutil.copyfile(features, copy)
    backend.match(copy, ExhaustivePairing(), MatchingOptions(guided=guided))


def matching_benchmark(
    folders: DemoFolders, work: Path, colmap: str | None, repeats: int
) -> dict[str, Any]:
    """The scene's pictures: extraction by each backend, then exhaustive matching of the
    same features (pycolmap's) by each backend, plain and guided, at the defaults of
    `ExtractionOptions` and `MatchingOptions` (the pipeline's)."""
    image_root = folders.input / "Pictures"
    names = sorted(p.relative_to(image_root).as_posix() for p in image_root.rglob("*.jpg"))
    backends: list[PhotogrammetryBackend] = [PycolmapBackend()]
    if colmap is not None:
        backends.append(ColmapBackend(colmap))
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    features = work / "features.db"
    report: dict[str, Any] = {"pictures": len(names), "repeats": repeats}
    for backend in backends:
        extract = functools.partial(_extract, backend, image_root, names, work, features)
        report[backend.name] = {"extraction": median_s(extract, repeats)}
    for backend in backends:
        for guided in (False, True):
            copy = work / f"match_{backend.name}_{guided}.db"
            match = functools.partial(_match, backend, features, copy, guided)
            key = "exhaustive_guided" if guided else "exhaustive"
            report[backend.name][key] = {**median_s(match, repeats), **_verified(copy)}
            copy.unlink()
    ratios: dict[str, float] = {}
    for name, timed in ((b.name, report[b.name]) for b in backends):
        ratios[f"{name}_guided_to_plain"] = round(
            timed["exhaustive_guided"]["s"] / timed["exhaustive"]["s"], 2
        )
    if colmap is not None:
        for key in ("extraction", "exhaustive", "exhaustive_guided"):
            ratios[f"colmap_to_pycolmap_{key}"] = round(
                report["colmap"][key]["s"] / report["pycolmap"][key]["s"], 2
            )
    report["ratios"] = ratios
    return report


def _ratios(pycolmap_run: dict[str, Any], colmap_run: dict[str, Any]) -> dict[str, float | None]:
    """COLMAP's seconds over pycolmap's: steps 1 to 6, and each step both ran."""
    ratios: dict[str, float | None] = {
        "steps_1_to_6": round(colmap_run["steps_1_to_6_s"] / pycolmap_run["steps_1_to_6_s"], 2)
    }
    for number, step in pycolmap_run["steps"].items():
        other = colmap_run["steps"].get(number)
        if other is not None and step["s"] > 0 and step["status"] == other["status"] == "done":
            ratios[f"step_{number}"] = round(other["s"] / step["s"], 2)
    return ratios


def benchmark(
    out: Path, preset: str, seed: int, colmap: str | None, repeats: int, matching: bool
) -> dict[str, Any]:
    folders = DemoFolders(out.resolve())
    started = time.perf_counter()
    generate(folders.scene, preset, seed)
    report: dict[str, Any] = {
        "preset": preset,
        "seed": seed,
        "generation_s": round(time.perf_counter() - started, 1),
    }
    report["pycolmap"] = run_backend(folders, folders.root / "pycolmap", None)
    if colmap is not None:
        report["colmap"] = run_backend(folders, folders.root / "colmap", colmap)
        report["ratios"] = _ratios(report["pycolmap"], report["colmap"])
    else:
        report["colmap"] = "skipped: no colmap executable (apt-get install colmap, or --colmap EXE)"
    if matching:
        report["matching"] = matching_benchmark(folders, folders.root / "matching", colmap, repeats)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_scene_options(parser, "small", "keep everything in this folder")
    parser.add_argument(
        "--colmap",
        default=shutil.which("colmap"),
        help="COLMAP 3 executable run side by side (default: colmap on the PATH; 'none': skip)",
    )
    parser.add_argument("--repeats", type=int, default=1, help="runs of each matching (median)")
    parser.add_argument(
        "--no_matching", action="store_true", help="skip the extraction and matching benchmark"
    )
    args = parser.parse_args()
    colmap = None if args.colmap in (None, "none") else args.colmap
    run = (args.preset, args.seed, colmap, args.repeats, not args.no_matching)
    with work_folder(args.out, "rdc_sfm_") as out:
        report = benchmark(out, *run)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
