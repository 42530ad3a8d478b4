"""The one way rdc runs an external program (COLMAP, ffmpeg, ETH3D, PDrAW, pcl_util).

Arguments are a list (never a shell string). The command line, then the program's
stdout and stderr line by line, go to the `rdc.external` logger at debug level: into the
`--log FILE`, and on the terminal with `-v`. A non-zero exit raises
`ExternalProgramError` carrying the last lines the program wrote on stderr.
"""

from __future__ import annotations

import collections
import logging
import os
import shlex
import subprocess
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from rdc.errors import RdcError

logger = logging.getLogger("rdc.external")

TAIL_LINES = 20


class ExternalProgramError(RdcError):
    """An external program failed (non-zero exit) or could not be started."""


@dataclass(frozen=True)
class Completed:
    args: tuple[str, ...]
    returncode: int
    stdout_tail: tuple[str, ...]
    stderr_tail: tuple[str, ...]


def _pump(stream: IO[str], name: str, level: int, tail: collections.deque[str]) -> None:
    for line in stream:
        line = line.rstrip("\n")
        tail.append(line)
        logger.log(level, "[%s] %s", name, line)
    stream.close()


def run_program(
    args: Sequence[str | os.PathLike[str]],
    *,
    cwd: Path | None = None,
    env: Mapping[str, str] | None = None,
    fix: str | None = None,
) -> Completed:
    """Run `args`, streaming its output to the log; raise `ExternalProgramError` on failure.

    `fix` is the advice given when the program is missing or fails (e.g. which
    option points to it).
    """
    argv = tuple(os.fspath(a) for a in args)
    if not argv:
        raise ValueError("run_program needs a program to run")
    name = Path(argv[0]).name
    logger.debug("running: %s", shlex.join(argv))
    full_env = {**os.environ, **env} if env is not None else None
    try:
        process = subprocess.Popen(
            argv,
            cwd=cwd,
            env=full_env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
        )
    except (FileNotFoundError, PermissionError) as error:
        raise ExternalProgramError(
            f"cannot run {argv[0]!r}: {error.strerror}",
            path=argv[0],
            fix=fix
            or "give the right path to the executable, or leave its option out to "
            "use the embedded library",
        ) from error
    out_tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
    err_tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
    assert process.stdout is not None and process.stderr is not None
    pumps = [
        threading.Thread(target=_pump, args=(process.stdout, name, logging.DEBUG, out_tail)),
        threading.Thread(target=_pump, args=(process.stderr, name, logging.DEBUG, err_tail)),
    ]
    for pump in pumps:
        pump.start()
    returncode = process.wait()
    for pump in pumps:
        pump.join()
    if returncode != 0:
        last = "\n".join(f"    {line}" for line in err_tail) or "    (nothing on stderr)"
        raise ExternalProgramError(
            f"{name} failed with exit status {returncode}: {shlex.join(argv)}\n"
            f"  last lines of its stderr:\n{last}",
            fix=fix or "see the full output in the --log file",
        )
    return Completed(argv, returncode, tuple(out_tail), tuple(err_tail))


BUILD_SUBFOLDERS = (".", "bin")
"""Where a build folder (`--eth3d`, `--pcl_util`) holds its programs, in order."""


def find_built_program(
    build: os.PathLike[str] | str,
    name: str,
    *,
    owner: str,
    option: str,
    folder_fix: str,
    build_fix: str,
) -> Path:
    """The executable `name` in the build folder `build` given to `option` (top level, else
    `bin/`); an `RdcError` naming the folder or the program, and how to mend it, when it is
    not there or cannot run. `owner` names the project in messages ("ETH3D's")."""
    folder = Path(build)
    if not folder.is_dir():
        raise RdcError(f"{option}: no such folder", path=folder, fix=folder_fix)
    for sub in BUILD_SUBFOLDERS:
        candidate = folder / sub / name
        if candidate.is_file():
            if not os.access(candidate, os.X_OK):
                raise RdcError(
                    f"{owner} {name} is not executable",
                    path=candidate,
                    fix=f"chmod +x {candidate}, or {build_fix}",
                )
            return candidate
    raise RdcError(
        f"{owner} {name} is not in the {option} folder (looked for {name} and bin/{name})",
        path=folder,
        fix=build_fix,
    )
