"""What `rdc.memory` saves: fresh memory, and step 9 on a finished demo, with and without it.

Each measurement runs in a fresh Python process, one setting after the other, `--repeats`
times: `defaults` (`RDC_MEMORY_DEFAULTS=1`: numpy's huge page advice, malloc's return of
freed blocks) and `configured` (what every script does, `rdc.memory.configure_memory`).

- `fresh_memory`: 500 MB of new numpy array filled, 4 times in a process (the seconds of
  each);
- `step_9` (with `--demo DIR`, a finished `main_pipeline.py --demo DIR` run, e.g.
  `benchmarks/e2e.py --preset small --out DIR`'s): the occlusion mesh and splats made
  again in DIR's workspace (its files rewritten alike), wall and CPU seconds and the
  process's peak resident memory.

    python benchmarks/memory.py [--demo DIR] [--repeats 2]

Prints one JSON object: per setting the runs and their medians.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from _common import PROJECT_ROOT, median

FRESH_MEMORY = """
import json, time
from rdc.memory import configure_memory
configure_memory()
import numpy as np
seconds = []
for _ in range(4):
    started = time.perf_counter()
    block = np.ones(500_000_000 // 8)
    seconds.append(time.perf_counter() - started)
    del block
    time.sleep(3)  # long enough for freed pages to go back to a host that takes them
print(json.dumps({"seconds": seconds}))
"""

STEP_9 = """
import json, resource, sys, time
from pathlib import Path
from rdc.memory import configure_memory
configure_memory()
from rdc.gt.step import run_occlusion_mesh
from rdc.layout import Layout
from rdc.options import full_parser
from rdc.pipelines import step_context
demo = Path(sys.argv[1])
folders = [demo / "scene/Input", demo / "workspace", demo / "raw_output", demo / "converted_output"]
flags = ["--input_folder", "--workspace", "--raw_output_folder", "--converted_output_folder"]
argv = [str(v) for pair in zip(flags, folders) for v in pair]
ctx = step_context("occlusion_mesh", full_parser().parse_args(argv), Layout.from_folders(*folders))
wall, cpu = time.perf_counter(), time.process_time()
run_occlusion_mesh(ctx)
print(json.dumps({
    "wall_s": time.perf_counter() - wall,
    "cpu_s": time.process_time() - cpu,
    "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
}))
"""

SETTINGS = {"defaults": "1", "configured": "0"}


def run(code: str, setting: str, *args: str) -> dict[str, Any]:
    env = {**os.environ, "RDC_MEMORY_DEFAULTS": SETTINGS[setting]}
    env["PYTHONPATH"] = os.pathsep.join([str(PROJECT_ROOT), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", type=Path, help="A finished demo's folder: step 9 too.")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    report: dict[str, Any] = {"fresh_memory": {}, "step_9": {}}
    for _ in range(args.repeats):
        for setting in SETTINGS:
            seconds = run(FRESH_MEMORY, setting)["seconds"]
            report["fresh_memory"].setdefault(setting, []).extend(seconds)
            if args.demo is not None:
                report["step_9"].setdefault(setting, []).append(
                    run(STEP_9, setting, str(args.demo))
                )
    for setting, seconds in report["fresh_memory"].items():
        report["fresh_memory"][setting] = {
            "seconds": [round(s, 3) for s in seconds],
            "median_s": median(seconds, 3),
        }
    for setting, runs in report["step_9"].items():
        report["step_9"][setting] = {
            "runs": [{k: round(v, 2) for k, v in r.items()} for r in runs],
            "median_wall_s": median((r["wall_s"] for r in runs), 1),
            "median_cpu_s": median((r["cpu_s"] for r in runs), 1),
        }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
