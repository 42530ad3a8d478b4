"""Robustness benchmark: the demo with default options on many synthetic scenes.

For each scene (by default the tiny preset for seeds 0 to 9 and the small one for
seeds 0 to 2), runs `main_pipeline.py --demo DIR --demo_preset P --demo_seed N` in
its own process (a crash of one scene is reported, not fatal) with the demo's
default options, then reports per scene:

- the thorough model: its registered share and, after georegistration, the median
  centre and rotation errors of its images against the truth;
- the frames localized and those with depth (shares of the truth's), the median
  absolute relative depth error, the outlier rate, the density, the ATE and the
  trajectory's scale (and its error) of the converted dataset;
- the exit status, the wall time and, when it failed, the last line of its error;
- whether the scene passes: at least 95 % of frames localized, 98 % with depth (issue
  35: the trajectory filter keeps right frames), median abs rel at most 1 %, ATE at
  most 5 cm.

Prints one JSON object: the scenes, and how many passed.

Usage: `python benchmarks/robustness.py [--out DIR] [--tiny_seeds 0-9] [--small_seeds 0-2]`
(`--small_seeds none` for the tiny ones only). Give a fresh `--out` to time a run: a
second run in the same folder resumes each scene.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import PROJECT_ROOT

from rdc.formats.colmap_model import read_model
from rdc.sfm.thorough import biggest_model
from rdc.synthetic.model_errors import model_errors

TARGETS = {
    "localized_share": 0.95,
    "depth_share": 0.98,
    "abs_rel_median": 0.01,
    "ate_rmse_m": 0.05,
}


def seeds(text: str) -> list[int]:
    """`0-9`, `0,3,5`, or `none`."""
    if text == "none":
        return []
    found: list[int] = []
    for part in text.split(","):
        first, _, last = part.partition("-")
        found += list(range(int(first), int(last or first) + 1))
    return found


def thorough_figures(root: Path) -> dict[str, Any]:
    """The thorough model's registered share and its georeferenced images' errors."""
    workspace = root / "workspace"
    scan = workspace / "COLMAP_img_root" / "video_frames_for_thorough_scan.txt"
    pictures = list((workspace / "COLMAP_img_root" / "Individual_pictures").rglob("*.jpg"))
    images = len(pictures) + (len(scan.read_text().split()) if scan.is_file() else 0)
    figures: dict[str, Any] = {"thorough_images": images}
    try:
        figures["thorough_registered"] = read_model(
            biggest_model(workspace / "Thorough")
        ).num_reg_images()
        errors = model_errors(root / "scene" / "truth", workspace / "Thorough" / "georef")
        figures["georef_centre_error_median_m"] = errors["centre_error_median_m"]
        figures["georef_rotation_error_median_deg"] = errors["rotation_error_median_deg"]
    except Exception as error:  # the scene failed before: say what is there
        figures["thorough_error"] = str(error)[:200]
    return figures


def run_scene(out: Path, preset: str, seed: int) -> dict[str, Any]:
    root = out / f"{preset}-seed{seed}"
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), "--demo", str(root),
        "--demo_preset", preset, "--demo_seed", str(seed), "--log", str(out / f"{root.name}.log"),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    started = time.perf_counter()
    result = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    scene: dict[str, Any] = {
        "preset": preset,
        "seed": seed,
        "status": result.returncode,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    if result.returncode != 0:
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        scene["error"] = lines[-1][:400] if lines else ""
    scene.update(thorough_figures(root))
    scores = root / "scores.json"
    if result.returncode == 0 and scores.is_file():
        overall = json.loads(scores.read_text())["overall"]
        scene.update(
            localized_share=overall["frames_localized"] / overall["frames_in_truth"],
            depth_share=overall["frames_with_depth"] / overall["frames_in_truth"],
            abs_rel_median=overall["abs_rel_median"],
            outlier_rate=overall["outlier_rate"],
            density=overall["density"],
            ate_rmse_m=overall["ate_rmse_m"],
            scale=overall.get("scale"),
            scale_error=overall.get("scale_error"),
        )
    scene["passed"] = bool(
        result.returncode == 0
        and scene.get("localized_share", 0) >= TARGETS["localized_share"]
        and scene.get("depth_share", 0) >= TARGETS["depth_share"]
        and (scene.get("abs_rel_median") or 1) <= TARGETS["abs_rel_median"]
        and (scene.get("ate_rmse_m") or 1) <= TARGETS["ate_rmse_m"]
    )
    print(json.dumps(scene), file=sys.stderr, flush=True)
    return scene


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="Folder of the scenes (default: temporary).")
    parser.add_argument("--tiny_seeds", type=seeds, default=seeds("0-9"))
    parser.add_argument("--small_seeds", type=seeds, default=seeds("0-2"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rdc_robustness_") as scratch:
        out = args.out or Path(scratch)
        out.mkdir(parents=True, exist_ok=True)
        scenes = [run_scene(out, "tiny", seed) for seed in args.tiny_seeds]
        scenes += [run_scene(out, "small", seed) for seed in args.small_seeds]
    report = {
        "targets": TARGETS,
        "scenes": scenes,
        "passed": sum(s["passed"] for s in scenes),
        "of": len(scenes),
    }
    print(json.dumps(report, indent=2))
    return 0 if report["passed"] == report["of"] else 1


if __name__ == "__main__":
    sys.exit(main())
