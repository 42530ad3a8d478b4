"""Helpers of the synthetic-scene tests."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from rdc.synthetic.presets import FlightStyle, Preset, VideoSpec, get_preset

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def run_module(module: str, *args: str | Path | int) -> tuple[int, str, str]:
    """Run `python -m module args...` from the project root: (exit status, stdout, stderr)."""
    pythonpath = os.pathsep.join(p for p in (str(PROJECT_ROOT), os.environ.get("PYTHONPATH")) if p)
    result = subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        cwd=PROJECT_ROOT,
        env={**os.environ, "PYTHONPATH": pythonpath},
        capture_output=True,
        text=True,
        check=False,
    )
    return result.returncode, result.stdout, result.stderr


def micro_preset(name: str, **changes: Any) -> Preset:
    """A scene of a few seconds' work: the tiny preset at 96 x 72, two half-second videos (an
    orbit and a flyover), one picture a folder, 5000 lidar points; `changes` on top."""
    return replace(
        get_preset("tiny"),
        name=name,
        texture_size=512,
        video_size=(96, 72),
        videos=(
            VideoSpec(stem="flight_01", duration_s=0.5, style=FlightStyle.ORBIT),
            VideoSpec(stem="flight_02", duration_s=0.5, style=FlightStyle.FLYOVER),
        ),
        picture_size=(64, 48),
        grid_shape=(1, 1),
        orbit_pictures=1,
        lidar_points=5000,
        **changes,
    )
