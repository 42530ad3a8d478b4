"""Benchmark of pipeline steps run alone on a finished demo, each in a fresh process (issue 18).

A step inside the whole pipeline runs in a process that has been working for minutes; on
this project's virtual machines steps 9 and 10 took 10 to 20 % longer there than alone
(`docs/sfm_profile.md`). This runs each step of `--steps` (numbers, default 9 and 10)
`--runs` times, one run after the other, as `main_pipeline.py --begin_step N --skip_step`
(every later step) at the defaults, as the demo runs them, on the demo's own folders
(`--demo DIR`: made by `main_pipeline.py --demo` or `benchmarks/e2e.py`, every step done).
The steps rewrite their outputs as they were; the later steps' markers then ask for them to
be redone on the next resume. Reported per step: each run's wall seconds (the new process's
start, its imports and the pipeline's checks included: 4 to 5 s on the tiny demo), the CPU
seconds of its process and of the processes it started, and the median wall time. Prints one
JSON object.

Usage: `python benchmarks/steps_alone.py --demo DIR [--steps 9 10] [--runs 2]`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import PROJECT_ROOT, children_cpu_s, median

LAST_STEP = 11


def run_step(demo: Path, step: int) -> dict[str, Any]:
    """Step `step` alone on the demo's folders, in a new process."""
    later = [str(n) for n in range(step + 1, LAST_STEP + 1)]
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"),
        "--input_folder", str(demo / "scene" / "Input"),
        "--workspace", str(demo / "workspace"),
        "--raw_output_folder", str(demo / "raw_output"),
        "--converted_output_folder", str(demo / "converted_output"),
        "--begin_step", str(step),
        *(["--skip_step", *later] if later else []),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    cpu_before, started = children_cpu_s(), time.perf_counter()
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    wall_s, cpu_s = time.perf_counter() - started, children_cpu_s() - cpu_before
    if result.returncode != 0:
        sys.exit(f"step {step} failed on {demo}:\n{result.stderr[-3000:]}")
    return {"wall_s": round(wall_s, 1), "cpu_s": round(cpu_s, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, required=True, help="a finished demo folder")
    parser.add_argument(
        "--steps", type=int, nargs="+", default=[9, 10], choices=range(1, LAST_STEP + 1)
    )
    parser.add_argument("--runs", type=int, default=2, help="runs of each step, one or more")
    args = parser.parse_args()
    if args.runs < 1:
        parser.error(f"--runs must be 1 or more, got {args.runs}")
    if not (args.demo / "workspace" / ".rdc" / "steps").is_dir():
        sys.exit(f"{args.demo}: not a finished demo (run main_pipeline.py --demo {args.demo})")
    report: dict[str, Any] = {"demo": str(args.demo), "steps": {}}
    for step in args.steps:
        runs = [run_step(args.demo, step) for _ in range(args.runs)]
        report["steps"][str(step)] = {
            "runs": runs,
            "median_wall_s": median((r["wall_s"] for r in runs), 1),
        }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
