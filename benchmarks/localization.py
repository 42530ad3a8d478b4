"""Benchmark of step 6 (issue 18), side by side from the same workspace: its frame pairs,
`--video_matching nearby` (the default) against `sequential` (the original's sequential
matching with loop detection), and its SIFT on frames doubled first (the default below
1280 pixels, as the original) against `own_size` (every frame at its own size).

A demo folder with steps 1 to 5 done (`--demo DIR`: one made by `main_pipeline.py --demo`
or `benchmarks/robustness.py`; without it the scene `--preset` is generated and steps 1 to
5 run once under `--work`) has its workspace copied once per mode, steps 6 and later
forgotten; step 6 runs in a subprocess with the demo's options and the mode's, one mode
after the other on the same machine. Reported per mode: step 6's wall seconds and the CPU
seconds of its process, the profile's phases (`rdc.sfm.profile`: wall and CPU seconds,
pairs matched and verified), the frames localized, the videos' final models' camera
centres against the truth (median, 95th percentile and largest error, metres), and the
ratios of the times to the `sequential` mode's (else the `nearby` mode's). Prints one
JSON object.

Usage: `python benchmarks/localization.py --work DIR [--demo DIR | --preset tiny|small
--seed N] [--modes sequential|nearby|own_size ...]`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import PROJECT_ROOT, children_cpu_s

from rdc.synthetic.model_errors import _key, camera_centre, true_poses

DEMO_FLAGS: tuple[str, ...] = ()
"""`rdc.demo`'s options, which the prepared steps ran with: the defaults."""
LATER_STEPS = ("7", "8", "9", "10", "11")
MODES = {
    "sequential": ("--video_matching", "sequential"),
    "nearby": ("--video_matching", "nearby"),
    "own_size": ("--video_matching", "nearby", "--video_sift_doubling_below", "0"),
}
"""Step 6's options per mode: `own_size` is `nearby` with SIFT on every frame at its own
size, where the default doubles frames below 1280 pixels first (COLMAP's first octave
-1, the original's)."""


def pipeline(workspace_root: Path, demo: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    folders = [
        "--input_folder", str(demo / "scene" / "Input"),
        "--workspace", str(workspace_root / "workspace"),
        "--raw_output_folder", str(workspace_root / "raw_output"),
        "--converted_output_folder", str(workspace_root / "converted_output"),
    ]  # fmt: skip
    command = [sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *folders, *DEMO_FLAGS]
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run([*command, *extra], env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"the pipeline failed in {workspace_root}:\n{result.stderr[-3000:]}")
    return result


def prepare(preset: str, seed: int, work: Path) -> Path:
    """A demo folder with the scene `preset` and steps 1 to 5 done, made once under `work`."""
    demo = work / f"{preset}-seed{seed}"
    if (demo / "workspace" / ".rdc" / "steps").is_dir() and (demo / "done_1_5").is_file():
        return demo
    from rdc.synthetic.generate import generate

    shutil.rmtree(demo, ignore_errors=True)
    generate(demo / "scene", preset, seed)
    pipeline(demo, demo, "--skip_step", "6", *LATER_STEPS, "--log", str(demo / "steps_1_5.log"))
    (demo / "done_1_5").write_text("")
    return demo


def fresh_copy(demo: Path, destination: Path) -> Path:
    """`demo`'s workspace copied, with step 6's and the later steps' markers and outputs
    removed."""
    shutil.rmtree(destination, ignore_errors=True)
    shutil.copytree(demo / "workspace", destination / "workspace", symlinks=True)
    steps = destination / "workspace" / ".rdc" / "steps"
    for path in steps.iterdir():
        if path.name[:2].isdigit() and int(path.name[:2]) >= 6:
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    for later in ("Video_reconstructions", "videos_not_localized.json"):
        path = destination / "workspace" / later
        shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    georef_full = destination / "workspace" / "Thorough" / "georef_full"
    shutil.rmtree(georef_full, ignore_errors=True)
    return destination


def frame_errors(truth: Path, models: Path) -> dict[str, Any]:
    """Per video and overall: frames in the final models and their centres' errors (m)."""
    import pycolmap

    poses = true_poses(truth)
    videos: dict[str, Any] = {}
    every: list[float] = []
    for final in sorted(models.glob("*/*/final")):
        errors = []
        for image in pycolmap.Reconstruction(str(final)).images.values():
            key = _key(image.name)
            if image.has_pose and key in poses:
                centre = camera_centre(*poses[key])
                errors.append(float(np.linalg.norm(np.asarray(image.projection_center()) - centre)))
        videos[final.parent.name] = _summary(errors)
        every += errors
    return {"overall": _summary(every), "videos": videos}


def _summary(errors: list[float]) -> dict[str, Any]:
    if not errors:
        return {"frames": 0}
    values = np.asarray(errors)
    return {
        "frames": len(values),
        "centre_error_median_m": round(float(np.median(values)), 4),
        "centre_error_p95_m": round(float(np.percentile(values, 95)), 4),
        "centre_error_max_m": round(float(values.max()), 4),
    }


def run_mode(demo: Path, root: Path, mode: str) -> dict[str, Any]:
    cpu_before, started = children_cpu_s(), time.perf_counter()
    pipeline(
        root, demo, "--resume_work", "--begin_step", "6", "--skip_step", *LATER_STEPS,
        *MODES[mode], "--log", str(root / "step6.log"),
    )  # fmt: skip
    wall_s, cpu_s = time.perf_counter() - started, children_cpu_s() - cpu_before
    profile_path = root / "workspace" / ".rdc" / "profiles" / "video_localization.json"
    profile = json.loads(profile_path.read_text()) if profile_path.is_file() else None
    return {
        "wall_s": round(wall_s, 1),
        "cpu_s": round(cpu_s, 1),
        "profile": profile,
        "frames": frame_errors(demo / "scene" / "truth", root / "raw_output" / "models"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, help="a demo folder with steps 1 to 5 done")
    parser.add_argument("--preset", default="tiny", help="scene to prepare without --demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, required=True, help="scratch folder")
    parser.add_argument("--modes", nargs="+", default=["sequential", "nearby"], choices=MODES)
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    demo = args.demo or prepare(args.preset, args.seed, args.work)
    results: dict[str, Any] = {"demo": str(demo), "load_before": os.getloadavg()[0]}
    for mode in args.modes:
        results[mode] = run_mode(demo, fresh_copy(demo, args.work / mode), mode)
    reference = next((m for m in ("sequential", "nearby") if m in results), None)
    if reference is not None:
        for mode in args.modes:
            for key in ("wall_s", "cpu_s"):
                results[mode][f"{key}_ratio_to_{reference}"] = round(
                    results[mode][key] / results[reference][key], 3
                )
    results["load_after"] = os.getloadavg()[0]
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
