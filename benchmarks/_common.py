"""What the benchmarks share: rdc importable from a checkout, the CPU seconds and resident
memory of this process and its children, medians, and the demo benchmarks' options.

A benchmark runs as a script (`python benchmarks/NAME.py`): this folder is then first on
`sys.path`, so `import _common` finds this module, and importing it puts the project's
root there too, for a checkout without rdc installed. Import it before rdc.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

PROJECT_ROOT = Path(__file__).resolve().parents[1]
if str(PROJECT_ROOT) not in sys.path:  # run from a checkout without installing rdc
    sys.path.insert(0, str(PROJECT_ROOT))

PRESETS = ("tiny", "small")
"""The scenes the demo benchmarks run on (`--preset`)."""


# --------------------------------------------------------------------------- CPU, memory


def cpu_s() -> float:
    """User + system CPU seconds of this process so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def children_cpu_s() -> float:
    """User + system CPU seconds of the (waited-for) child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def total_cpu_s() -> float:
    """This process's CPU seconds and its children's."""
    return cpu_s() + children_cpu_s()


def max_rss_mb(who: int = resource.RUSAGE_SELF) -> float:
    """`ru_maxrss` in MB (`resource.RUSAGE_SELF` or `RUSAGE_CHILDREN`: the largest child's).
    It survives `exec`: a process started by `exec` reports its parent's peak if larger."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def peak_rss_mb() -> float:
    """Peak resident memory of this process (MB).

    `VmHWM` from /proc, since `ru_maxrss` survives `exec` and would report the
    parent's peak; `ru_maxrss` elsewhere.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return max_rss_mb()


class MemorySampler:
    """Peak of the summed VmRSS of this process and its children, sampled in a thread."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self.peak_kb = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _rss_kb(pid: int) -> int:
        try:
            with open(f"/proc/{pid}/status") as status:
                for line in status:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1])
        except OSError:
            pass
        return 0

    def _tree(self) -> list[int]:
        pids = [os.getpid()]
        try:
            children = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").read_text()
            pids += [int(p) for p in children.split()]
        except OSError:
            pass
        return pids

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak_kb = max(self.peak_kb, sum(self._rss_kb(p) for p in self._tree()))
            time.sleep(self.period_s)

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


# --------------------------------------------------------------------------- medians


def median(values: Iterable[float], digits: int) -> float:
    """The median of `values`, rounded to `digits`."""
    return round(statistics.median(values), digits)


def median_s(action: Callable[[int], None], repeats: int) -> dict[str, Any]:
    """Median seconds of `repeats` calls of `action(run_index)`, and every run's."""
    runs = []
    for run in range(repeats):
        started = time.perf_counter()
        action(run)
        runs.append(round(time.perf_counter() - started, 2))
    return {"s": median(runs, 2), "runs_s": runs}


# --------------------------------------------------------------------------- options


def add_scene_options(parser: argparse.ArgumentParser, default: str, out_help: str) -> None:
    """`--preset` (one of `PRESETS`), `--seed`, `--out` (a folder to keep; default: a
    temporary one, `work_folder`)."""
    parser.add_argument("--preset", choices=PRESETS, default=default)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help=out_help)


def add_names_option(parser: argparse.ArgumentParser, option: str, known: Sequence[str]) -> None:
    """An option naming some of `known`, comma-separated (default: all); see `names_of`."""
    parser.add_argument(
        option, default=",".join(known), help="comma-separated, of " + ", ".join(known)
    )


def names_of(
    parser: argparse.ArgumentParser, value: str, known: Sequence[str], what: str
) -> list[str]:
    """The names of a comma-separated `value`; an unknown one is a parser error
    (`unknown {what}(s) ...: use ...`)."""
    names = [n for n in value.split(",") if n]
    unknown = [n for n in names if n not in known]
    if unknown:
        parser.error(f"unknown {what}(s) {', '.join(unknown)}: use {', '.join(known)}")
    return names


@contextlib.contextmanager
def work_folder(out: Path | None, prefix: str) -> Iterator[Path]:
    """`out` when given (kept), else a temporary folder removed at the end."""
    if out is not None:
        yield out
        return
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        yield Path(tmp)
