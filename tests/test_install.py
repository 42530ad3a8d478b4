"""`install_dependencies.sh` and the `Dockerfile` (which cannot be built here: no registry).

The script's system and build parts run in CI (`.ci/run`); here: its command line, and that
the Dockerfile copies only files that exist and installs with that script alone.
"""

from __future__ import annotations

import glob
import json
import re
import shlex
import subprocess
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SCRIPT = PROJECT_ROOT / "install_dependencies.sh"
DOCKERFILE = PROJECT_ROOT / "Dockerfile"


def _script(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_the_script_answers_help_and_names_what_it_does_not_install() -> None:
    result = _script("--help")
    assert result.returncode == 0, result.stderr
    for option in ("--skip-system", "--skip-build", "--skip-pip", "--venv", "--python"):
        assert option in result.stdout, option
    for package in ("colmap", "ffmpeg", "libpcl-dev", "cmake", "g++"):
        assert package in result.stdout, package
    assert "ETH3D" in result.stdout and "--eth3d" in result.stdout
    assert "PDrAW" in result.stdout and "--nw" in result.stdout
    assert "Debian 12" in result.stdout and "Ubuntu 22.04" in result.stdout


def test_the_script_refuses_an_unknown_option() -> None:
    result = _script("--no_such_option")
    assert result.returncode == 2
    assert "unknown option --no_such_option" in result.stderr


def test_the_script_says_what_it_skips() -> None:
    result = _script("--skip-system", "--skip-build", "--skip-pip")
    assert result.returncode == 0, result.stderr
    for part in ("system packages: skipped", "pcl_util: skipped", "rdc: skipped"):
        assert part in result.stdout, part
    assert "build them yourself" in result.stdout


def test_the_script_is_valid_bash() -> None:
    assert subprocess.run(["bash", "-n", str(SCRIPT)]).returncode == 0
    assert SCRIPT.stat().st_mode & 0o111, "install_dependencies.sh is not executable"


def _instructions() -> list[tuple[str, str]]:
    """The Dockerfile's (INSTRUCTION, arguments), continuation lines joined, comments out."""
    lines = [
        line for line in DOCKERFILE.read_text().splitlines() if not line.lstrip().startswith("#")
    ]
    joined = re.sub(r"\\\n", " ", "\n".join(lines))
    found = []
    for line in joined.splitlines():
        if line.strip():
            word, _, rest = line.strip().partition(" ")
            found.append((word.upper(), rest.strip()))
    return found


def test_the_dockerfile_copies_files_that_exist() -> None:
    copies = [args for word, args in _instructions() if word == "COPY"]
    assert copies
    for args in copies:
        *sources, _destination = shlex.split(args)
        for source in sources:
            assert not source.startswith("--"), f"COPY {args}: no flags expected"
            matches = glob.glob(str(PROJECT_ROOT / source))
            assert matches, f"COPY {args}: {source} does not exist"
    copied = " ".join(copies)
    for needed in ("pyproject.toml", "README.md", "install_dependencies.sh", "rdc", "pcl_util"):
        assert needed in copied, needed  # what pip and the script need


def test_the_dockerfile_installs_with_the_script_alone() -> None:
    instructions = _instructions()
    words = [word for word, _ in instructions]
    runs = [args for word, args in instructions if word == "RUN"]
    assert runs == ["./install_dependencies.sh --venv /opt/venv"]
    assert "--venv" in _script("--help").stdout
    # a build argument for the base image, defaulting to Debian bookworm's Python
    assert words[0] == "ARG" and instructions[0][1].startswith("BASE_IMAGE=python:3.1")
    assert instructions[0][1].endswith("-bookworm")
    assert ("FROM", "${BASE_IMAGE}") in instructions
    entrypoint = json.loads(next(args for word, args in instructions if word == "ENTRYPOINT"))
    assert Path(entrypoint[-1]).name == "main_pipeline.py"
    assert (PROJECT_ROOT / "main_pipeline.py").is_file()
    volumes = json.loads(next(args for word, args in instructions if word == "VOLUME"))
    assert [Path(v).name for v in volumes] == ["Input", "Workspace", "Output"]
