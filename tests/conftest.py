"""Shared fixtures."""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = PROJECT_ROOT / "tests" / "data" / "real"


@pytest.fixture(autouse=True)
def _no_logging_handler_left() -> Iterator[None]:
    """A script run in the test's process (its `main()`) installs terminal handlers on the
    test's captured stderr: removed after the test, so that no later test writes there."""
    yield
    from rdc.logs import reset_logging

    reset_logging()


@pytest.fixture(scope="session")
def real_data_dir() -> Path:
    """`tests/data/real`: small real files made by others, with their licenses (its README)."""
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

    Generated once per session with `python -m rdc.cli.synthetic --preset tiny`. With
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
        status, _, stderr = _run_module("rdc.cli.synthetic", *args)
        if status != 0:
            pytest.fail(f"generating the tiny scene failed:\n{stderr[-4000:]}")
    return out


@pytest.fixture(scope="session")
def small_lidar_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small preset's site and its two overlapping lidar scans, with one picture and no
    video: what the lidar tests need of `small`, in a fraction of its time."""
    import os
    from dataclasses import replace

    from rdc.synthetic.generate import generate
    from rdc.synthetic.presets import get_preset

    preset = replace(get_preset("small"), name="small-lidar", videos=(), grid_shape=(1, 1))
    preset = replace(preset, orbit_pictures=1)
    key = f"small-lidar-seed{SYNTHETIC_SEED}-{synthetic_source_hash()}"
    cache = os.environ.get("RDC_SYNTHETIC_CACHE")
    out = Path(cache) / key if cache else tmp_path_factory.mktemp("synthetic") / key
    if not (out / "truth" / "scene.json").is_file():
        generate(out, preset, SYNTHETIC_SEED)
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


# --- A finished workspace on the tiny scene, with a video and pictures held back --------------

TINY_HELD_BACK_VIDEO = ("flight_02.mp4", "flight_02_metadata.csv")
TINY_HELD_BACK_PICTURES = {
    "survey/grid": ("grid_0004.jpg", "grid_0013.jpg"),
    "survey/orbit": ("orbit_0002.jpg", "orbit_0006.jpg"),
}
# The pipeline's defaults but for a thorough scan of 40 images (not the default 100), which
# keeps the shared tiny runs to a few minutes; the demo's test runs the defaults.
TINY_FLAGS = ("--total_frames", "40")
# The finished workspace's runs also keep step 7's sparse cloud: the tests of that workspace
# are about other steps, and each of its runs would spend about 2 minutes in the CPU
# multi-view stereo and in steps 8 and 9 on its millions of points. What users get by
# default, the dense cloud, is tested by the demo (`test_end_to_end.py`), the no-lidar
# pipeline's test (`TINY_FLAGS`) and `tests/sfm/test_cpu_mvs.py`.
TINY_PIPELINE_FLAGS = (*TINY_FLAGS, "--dense_method", "sparse")


@dataclass(frozen=True)
class PartialWorkspace:
    """`main_pipeline.py` run on the tiny scene's input without a video and some pictures:
    `root/in` (the input it ran on), `root/held` (what was held back, in the input's
    layout: `Videos/...`, `Pictures/survey/...`), `root/ws`, `root/raw`, `root/conv`."""

    root: Path
    seconds: float
    """How long the pipeline took."""

    @property
    def input(self) -> Path:
        return self.root / "in"

    @property
    def held(self) -> Path:
        return self.root / "held"

    @property
    def workspace(self) -> Path:
        return self.root / "ws"

    @property
    def raw(self) -> Path:
        return self.root / "raw"

    @property
    def converted(self) -> Path:
        return self.root / "conv"

    def folder_args(self) -> list[str]:
        """The folder options of `main_pipeline.py` (and `picture_localization.py`)."""
        return [
            "--input_folder", str(self.input), "--workspace", str(self.workspace),
            "--raw_output_folder", str(self.raw), "--converted_output_folder", str(self.converted),
        ]  # fmt: skip

    def copy(self, destination: Path) -> PartialWorkspace:
        """A copy under `destination` (same folder names, file times kept) to change freely.

        The markers and `video.json` of the copy still name files of the original (kept
        for the session): they are only read."""
        for name in ("in", "held", "ws", "raw", "conv"):
            shutil.copytree(self.root / name, destination / name)
        return PartialWorkspace(destination, self.seconds)


@pytest.fixture(scope="session")
def tiny_partial_workspace(
    tiny_scene: Path, tmp_path_factory: pytest.TempPathFactory
) -> PartialWorkspace:
    """The tiny scene's pipeline (`TINY_PIPELINE_FLAGS`) run once per session without the
    video flight_02 and the pictures `TINY_HELD_BACK_PICTURES`; read-only (`copy()` it)."""
    import os
    import subprocess
    import sys
    import time

    root = tmp_path_factory.mktemp("tiny_partial")
    given, held = root / "in", root / "held"
    shutil.copytree(tiny_scene / "Input", given)
    (held / "Videos").mkdir(parents=True)
    for name in TINY_HELD_BACK_VIDEO:
        (given / "Videos" / name).rename(held / "Videos" / name)
    for folder, names in TINY_HELD_BACK_PICTURES.items():
        (held / "Pictures" / folder).mkdir(parents=True)
        for name in names:
            (given / "Pictures" / folder / name).rename(held / "Pictures" / folder / name)
    partial = PartialWorkspace(root, 0.0)
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *partial.folder_args(),
        *TINY_PIPELINE_FLAGS, "--log", str(root / "main.log"),
    ]  # fmt: skip
    started = time.monotonic()
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    if result.returncode != 0:
        pytest.fail(f"the tiny scene's pipeline failed:\n{result.stderr[-3000:]}")
    return PartialWorkspace(root, time.monotonic() - started)


# --- pcl_util's programs (CloudSOR, CloudRegistrator, CreateVisFile and the rest) -------------

PCL_UTIL_SOURCE = PROJECT_ROOT / "pcl_util"
PCL_UTIL_PROGRAMS = (
    "CloudSOR",
    "CloudRegistrator",
    "CreateVisFile",
    "PointCloudSubsampler",
    "MeshTriangulator",
    "NormalsTransfer",
)


def _pcl_util_is_current(build: Path) -> bool:
    """Whether `build` holds every pcl_util program, each newer than the files it is built
    from: CMakeLists.txt, the shared `common.*` and its own source (`CloudSOR` from
    `src/cloud_sor.cpp`, as CMakeLists.txt names them), as an incremental build leaves them."""
    shared = [
        PCL_UTIL_SOURCE / "CMakeLists.txt",
        *sorted((PCL_UTIL_SOURCE / "src").glob("common.*")),
    ]
    for name in PCL_UTIL_PROGRAMS:
        program = build / name
        own = PCL_UTIL_SOURCE / "src" / (re.sub(r"([a-z])([A-Z])", r"\1_\2", name).lower() + ".cpp")
        sources = [*shared, own]
        if not program.is_file() or not all(path.is_file() for path in sources):
            return False
        if program.stat().st_mtime < max(path.stat().st_mtime for path in sources):
            return False
    return True


@pytest.fixture(scope="session")
def pcl_util_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """pcl_util's build folder: `pcl_util/build` when it is current (as
    `install_dependencies.sh` leaves it), else a build made for the session. Skipped when
    there is no cmake or no PCL (`apt-get install cmake libpcl-dev`); a build that fails
    with PCL there is a test failure."""
    import subprocess

    installed = PCL_UTIL_SOURCE / "build"
    if _pcl_util_is_current(installed):
        return installed
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.skip("missing pcl: no cmake to build pcl_util (apt-get install cmake libpcl-dev)")
    build = tmp_path_factory.mktemp("pcl_util_build")
    configure = subprocess.run(
        [cmake, "-S", str(PCL_UTIL_SOURCE), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
        capture_output=True,
        text=True,
    )
    if configure.returncode != 0:
        output = configure.stdout + configure.stderr
        if "PCL" in output and ("Could not find" in output or "PCLConfig" in output):
            pytest.skip("missing pcl: pcl_util cannot be built (apt-get install libpcl-dev)")
        pytest.fail(f"cmake could not configure pcl_util:\n{output[-3000:]}")
    compiled = subprocess.run(
        [cmake, "--build", str(build), "-j", "2"], capture_output=True, text=True
    )
    if compiled.returncode != 0:
        pytest.fail(f"pcl_util does not build:\n{(compiled.stdout + compiled.stderr)[-3000:]}")
    return build
