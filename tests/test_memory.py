"""`rdc.memory`: numpy's huge page advice off, freed memory kept, seen from the process."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rdc.memory import ENVIRONMENT

# Allocates and frees 200 MB in a fresh process, then reports what malloc did and the
# resident memory (MB) before, with the block, and after its release.
PROBE = """
import json, numpy as np
from numpy._core import multiarray
from rdc.memory import configure_memory
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e6
kept = configure_memory()
before = rss()
block = np.ones(25_000_000)
held = rss()
del block
huge = multiarray._get_madvise_hugepage()
print(json.dumps({"kept": kept, "huge": huge, "before": before, "held": held, "after": rss()}))
"""


def probe(**environment: str) -> dict[str, float]:
    env = {**os.environ, **environment}
    run = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(run.stdout)


pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="glibc's malloc, /proc"
)


def test_freed_memory_stays_in_the_process() -> None:
    figures = probe(**{ENVIRONMENT: "0"})
    assert figures["kept"] is True
    assert figures["huge"] is False
    assert figures["held"] - figures["before"] > 150
    assert figures["after"] > figures["held"] - 20  # not given back


def test_the_environment_keeps_mallocs_defaults() -> None:
    figures = probe(**{ENVIRONMENT: "1"})
    assert figures["kept"] is False
    assert figures["huge"] is True  # numpy's default on Linux 4.6 and later
    assert figures["held"] - figures["before"] > 150
    assert figures["after"] < figures["before"] + 20  # given back at once
