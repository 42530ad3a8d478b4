"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = PROJECT_ROOT.parent / "shared" / "data" / "real"


@pytest.fixture(scope="session")
def real_data_dir() -> Path:
    """`../shared/data/real` (small real files made by others); skip when absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real sample data not found at {REAL_DATA}")
    return REAL_DATA


# --- Synthetic scenes (rdc.synthetic) -------------------------------------------------------

SYNTHETIC_SEED = 0


def synthetic_source_hash() -> str:
    """A hash of the generator's source: a cached scene is reused only while it is unchanged."""
    import hashlib

    digest = hashlib.sha256()
    sources = sorted((PROJECT_ROOT / "rdc" / "synthetic").glob("*.py"))
    for path in [*sources, PROJECT_ROOT / "rdc" / "frames.py"]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _run_module(module: str, *args: str | Path | int) -> tuple[int, str, str]:
    """Run `python -m module args...` from the project root: (exit status, stdout, stderr)."""
    import os
    import subprocess
    import sys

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


@pytest.fixture(scope="session")
def tiny_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny synthetic scene (seed 0), `DIR` holding `Input/` and `truth/`; read-only.

    Generated once per session with `python -m rdc.synthetic --preset tiny`. With
    the environment variable RDC_SYNTHETIC_CACHE set to a folder, the scene is
    kept there across runs, keyed by preset, seed and a hash of the generator's
    source.
    """
    import os

    key = f"tiny-seed{SYNTHETIC_SEED}-{synthetic_source_hash()}"
    cache = os.environ.get("RDC_SYNTHETIC_CACHE")
    out = Path(cache) / key if cache else tmp_path_factory.mktemp("synthetic") / key
    if not (out / "truth" / "scene.json").is_file():
        args = ("--preset", "tiny", "--seed", SYNTHETIC_SEED, "--out", out)
        status, _, stderr = _run_module("rdc.synthetic", *args)
        if status != 0:
            pytest.fail(f"generating the tiny scene failed:\n{stderr[-4000:]}")
    return out


@pytest.fixture(scope="session")
def small_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small synthetic scene (seed 0): two lidar scans, the sky in view; minutes to make.

    Generated once per session (kept in RDC_SYNTHETIC_CACHE when set, as `tiny_scene`).
    """
    import os

    from rdc.synthetic.generate import generate

    key = f"small-seed{SYNTHETIC_SEED}-{synthetic_source_hash()}"
    cache = os.environ.get("RDC_SYNTHETIC_CACHE")
    out = Path(cache) / key if cache else tmp_path_factory.mktemp("synthetic") / key
    if not (out / "truth" / "scene.json").is_file():
        generate(out, "small", SYNTHETIC_SEED)
    return out
