"""Benchmark of the units of work on Dask (issue 17): steps 6 and 10 in this process, with
`--workers 1` and with `--workers 2`, in one run, from the same finished workspace.

A finished run of the pipeline (`--prepared DIR`, holding `in/`, `ws/`, `raw/`, `conv/` as
the tests' `tiny_partial_workspace`; without it one is made: the scene `--preset` generated
with `rdc.synthetic` and the whole pipeline run once in this process) is copied once per
mode; steps 6 and 10 run again (`--resume_work --begin_step 6 --skip_step 7 8 9 11`, their
markers and outputs removed first), each mode's after the other's, on the same machine.

Reported per mode: the wall seconds of steps 6 and 10 (from the run's summary), their
ratios to the in-process run, and per kind of unit (a video in step 6; in step 10 a video
in this process, 25 frames on a cluster) the mean seconds and the peak resident memory of
the process that ran it (from the `rdc.cluster` log lines). A local cluster's start (a few
seconds) counts in its step 6. Prints one JSON object.

Usage: `python benchmarks/cluster.py [--prepared DIR | --preset small] --work DIR
[--flags "..."]`: `--flags` are the pipeline options the prepared run was made with (by
default the tests' `--total_frames 40`; a demo's run, e.g. one of `benchmarks/robustness.py`,
was made at the defaults (`--flags ""`), and its folders linked as `in`, `ws`, `raw`, `conv`).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import PROJECT_ROOT

FLAGS = ("--total_frames", "40")
MODES: dict[str, tuple[str, ...]] = {
    "in_process": (),
    "workers_1": ("--workers", "1"),
    "workers_2": ("--workers", "2"),
}
UNIT_LINE = re.compile(
    r"rdc\.cluster: (?P<key>.+) done on (?P<worker>.+) in (?P<s>[\d.]+) s "
    r"\(process peak (?P<mb>\d+) MiB\)"
)
STEP_LINE = re.compile(r"^\s+step\s+(?P<n>\d+) .*: done, (?P<s>[\d.]+) s$", re.MULTILINE)


def folder_args(root: Path) -> list[str]:
    return [
        "--input_folder", str(root / "in"), "--workspace", str(root / "ws"),
        "--raw_output_folder", str(root / "raw"), "--converted_output_folder", str(root / "conv"),
    ]  # fmt: skip


def pipeline(
    root: Path, *extra: str, flags: tuple[str, ...] = FLAGS
) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    command = [sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *folder_args(root), *flags]
    result = subprocess.run([*command, *extra], env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"the pipeline failed in {root}:\n{result.stderr[-3000:]}")
    return result


def prepare(preset: str, work: Path) -> Path:
    """A finished run of the pipeline on the scene `preset`, made once under `work`."""
    prepared = work / f"prepared_{preset}"
    if (prepared / "conv" / "dataset").is_dir():
        return prepared
    scene = work / f"scene_{preset}"
    if not (scene / "truth" / "scene.json").is_file():
        from rdc.synthetic.generate import generate

        generate(scene, preset, 0)
    shutil.rmtree(prepared, ignore_errors=True)
    prepared.mkdir(parents=True)
    shutil.copytree(scene / "Input", prepared / "in")
    pipeline(prepared, "--log", str(prepared / "main.log"))
    return prepared


def fresh_copy(prepared: Path, destination: Path) -> Path:
    """`prepared` copied, with steps 6 to 11's markers and outputs removed."""
    shutil.rmtree(destination, ignore_errors=True)
    for name in ("in", "ws"):
        shutil.copytree(prepared / name, destination / name, symlinks=True)
    for video_json in (destination / "ws").rglob("video.json"):  # its input, not the prepared's
        text = video_json.read_text().replace(str(prepared / "in"), str(destination / "in"))
        video_json.write_text(text)
    steps = destination / "ws" / ".rdc" / "steps"
    for path in steps.iterdir():
        if path.name[:2].isdigit() and int(path.name[:2]) >= 6:
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    shutil.rmtree(destination / "ws" / "Video_reconstructions", ignore_errors=True)
    return destination


def unit_costs(log: str) -> dict[str, dict[str, float]]:
    """Mean seconds and largest process peak (MiB) per kind of unit, from the log."""
    kinds: dict[str, list[tuple[float, float]]] = {}
    for match in UNIT_LINE.finditer(log):
        key = match["key"]
        frames = re.search(r" frames .* \((\d+)\)$", key)
        kind = f"step 10, {frames[1]} frames" if frames else "step 6, a video"
        kinds.setdefault(kind, []).append((float(match["s"]), float(match["mb"])))
    return {
        kind: {
            "units": len(values),
            "mean_s": statistics.fmean(s for s, _ in values),
            "peak_mib": max(mb for _, mb in values),
        }
        for kind, values in kinds.items()
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prepared", type=Path, help="a finished run (in/, ws/, raw/, conv/)")
    parser.add_argument("--preset", default="small", help="scene to prepare without --prepared")
    parser.add_argument("--work", type=Path, required=True, help="scratch folder")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    parser.add_argument(
        "--flags", default=" ".join(FLAGS), help="the options the prepared run was made with"
    )
    args = parser.parse_args(argv)
    flags = tuple(shlex.split(args.flags))
    args.work.mkdir(parents=True, exist_ok=True)
    prepared = args.prepared or prepare(args.preset, args.work)
    results: dict[str, Any] = {"prepared": str(prepared), "flags": flags, "cpus": os.cpu_count()}
    results["load_before"] = os.getloadavg()[0]
    for mode in args.modes:
        root = fresh_copy(prepared, args.work / mode)
        log = root / "run.log"
        started = time.monotonic()
        run = pipeline(
            root, "--resume_work", "--begin_step", "6", "--skip_step", "7", "8", "9", "11",
            "--log", str(log), *MODES[mode], flags=flags,
        )  # fmt: skip
        steps = {int(m["n"]): float(m["s"]) for m in STEP_LINE.finditer(run.stdout)}
        results[mode] = {
            "step_6_s": steps.get(6),
            "step_10_s": steps.get(10),
            "run_s": time.monotonic() - started,
            "units": unit_costs(log.read_text()),
        }
    base = results.get("in_process")
    if base:
        for mode in args.modes:
            for step in ("step_6_s", "step_10_s"):
                if results[mode][step] and base[step]:
                    results[mode][f"{step}_ratio_to_in_process"] = results[mode][step] / base[step]
    results["load_after"] = os.getloadavg()[0]
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
