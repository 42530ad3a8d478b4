"""`install_dependencies.sh` and the `Dockerfile`.

The script's system and build parts run in CI (`.ci/run`); here: its command line, and that
the Dockerfile copies only files that exist, installs with that script and then the toolkit,
and installs what `.ci/run` installs of the project. The image is never built by a test:
the project's machines have a `docker` client but no Docker daemon, and no registry to pull
the base image from (a build also takes many minutes). `.ci/docker_check`, opt-in, builds it
where Docker works and runs what it installed.
"""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import subprocess
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SCRIPT = PROJECT_ROOT / "install_dependencies.sh"
DOCKERFILE = PROJECT_ROOT / "Dockerfile"
CI_RUN = PROJECT_ROOT / ".ci" / "run"
DOCKER_CHECK = PROJECT_ROOT / ".ci" / "docker_check"
NOT_IN_THE_IMAGE = {"test": "pytest, ruff, mypy and evo check the project: the image has no tests"}
"""Extras `.ci/run` installs that the image leaves out, and why."""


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
    needed = ("pyproject.toml", "README.md", "install_dependencies.sh", "rdc", "pcl_util")
    for name in (*needed, "evaluation_toolkit"):
        assert name in copied, name  # what pip and the script need


def test_the_dockerfile_installs_with_the_script_then_the_toolkit() -> None:
    instructions = _instructions()
    words = [word for word, _ in instructions]
    runs = [args for word, args in instructions if word == "RUN"]
    assert runs == [
        "./install_dependencies.sh --venv /opt/venv --extras cluster,raw",
        "/opt/venv/bin/python -m pip install --quiet ./evaluation_toolkit",
    ]
    assert "--venv" in _script("--help").stdout and "--extras" in _script("--help").stdout
    # a build argument for the base image, defaulting to Debian bookworm's Python
    assert words[0] == "ARG" and instructions[0][1].startswith("BASE_IMAGE=python:3.1")
    assert instructions[0][1].endswith("-bookworm")
    assert ("FROM", "${BASE_IMAGE}") in instructions
    entrypoint = json.loads(next(args for word, args in instructions if word == "ENTRYPOINT"))
    assert Path(entrypoint[-1]).name == "main_pipeline.py"
    assert (PROJECT_ROOT / "main_pipeline.py").is_file()
    volumes = json.loads(next(args for word, args in instructions if word == "VOLUME"))
    assert [Path(v).name for v in volumes] == ["Input", "Workspace", "Output"]


def _project_targets(commands: list[str]) -> dict[str, set[str]]:
    """The project's folders that `commands` install (`.`, `evaluation_toolkit`), each with
    its extras: the targets of `pip install` (`.[test,cluster]`, `./evaluation_toolkit`), and
    `install_dependencies.sh` without `--skip-pip` (it installs `.[--extras]`)."""
    found: dict[str, set[str]] = {}

    def add(target: str) -> None:
        folder, _, extras = target.partition("[")
        key = os.path.normpath(folder)
        found.setdefault(key, set()).update(e for e in extras.rstrip("]").split(",") if e)

    for command in commands:
        words = shlex.split(command, comments=True)
        if "pip" in words and "install" in words[words.index("pip") :]:
            start = words.index("install", words.index("pip")) + 1
            for word in words[start:]:
                if word.startswith("."):  # not an option, a variable, a wheel or `pip` itself
                    add(word)
        script = next((w for w in words if Path(w).name == SCRIPT.name), None)
        if script is not None and "--skip-pip" not in words and "--help" not in words:
            given = words.index("--extras") + 1 if "--extras" in words else None
            add(f".[{words[given]}]" if given is not None else ".")
    return found


def test_the_dockerfile_installs_what_ci_installs_of_the_project() -> None:
    """Every `pip install` target of `.ci/run` that is part of the project (`.` and its
    extras, `./evaluation_toolkit`) is installed by the Dockerfile too, but the extras of
    `NOT_IN_THE_IMAGE`. The image itself is not built here (see the module docstring)."""
    text = re.sub(r"\\\n", " ", CI_RUN.read_text())  # continuation lines joined
    ci_lines = [
        line
        for line in text.splitlines()
        if not line.lstrip().startswith("#") and ("pip install" in line or SCRIPT.name in line)
    ]
    ci = _project_targets(ci_lines)
    assert ci.keys() == {".", "evaluation_toolkit"}, ci  # the parse found both installs
    assert {"test", "cluster"} <= ci["."]
    image = _project_targets([args for word, args in _instructions() if word == "RUN"])
    for folder, extras in ci.items():
        assert folder in image, f"the Dockerfile does not install {folder}, .ci/run does"
        left_out = extras - image[folder] - NOT_IN_THE_IMAGE.keys()
        assert not left_out, f"the Dockerfile leaves out the extras {left_out} of {folder}"


def test_the_dockerfile_check_is_valid_bash() -> None:
    assert subprocess.run(["bash", "-n", str(DOCKER_CHECK)]).returncode == 0
    assert DOCKER_CHECK.stat().st_mode & 0o111, ".ci/docker_check is not executable"
    assert "docker build" in DOCKER_CHECK.read_text()
