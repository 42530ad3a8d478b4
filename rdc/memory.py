"""Memory that is cheap to get: small pages for numpy, freed memory kept for the next use.

Two defaults make fresh memory dear on Linux:

- numpy asks for transparent huge pages on its large arrays (`madvise(MADV_HUGEPAGE)`).
  Where the kernel's THP defrag setting is `madvise` (Debian's default), each huge page
  fault may compact memory first, synchronously. On this project's 2-core virtual
  machines 500 MB of new numpy array took 8 to 37 times as long to fill as in small pages,
  one after the other in one process (docs/sfm_profile.md).
- glibc's malloc hands a large block (32 MiB or more: point arrays, depth buffers,
  image pyramids) straight back to the kernel when it is freed, so the next one is
  faulted in and zeroed again, page by page.

`configure_memory` turns numpy's huge page advice off and tells malloc to serve every
block from its heap and to give the heap back only past `TRIM_THRESHOLD` free bytes at
its top. A process then holds the memory of its peak until it exits, a few percent above
the peak itself. Step 9 on the small scene (medians of 2, one setting after the other)
took about 40 % less time with both changes than with both defaults, each change alone
saving part of it (2.4 GB resident at most, against 2.1; the figures: docs/sfm_profile.md,
"Fresh memory on this machine", and BENCHMARKS.md, "fresh memory"). Every script calls it
(`rdc.cli.entry_point`), and so does a cluster worker before its first unit; forked
processes inherit it. `RDC_MEMORY_DEFAULTS=1` keeps numpy's and malloc's defaults.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

import numpy as np

logger = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1
"""Free bytes at the top of the heap past which malloc gives them back (mallopt's
largest: an int)."""
ENVIRONMENT = "RDC_MEMORY_DEFAULTS"

_configured = False


def _numpy_small_pages() -> bool:
    """numpy's huge page advice off (what `NUMPY_MADVISE_HUGEPAGE=0` does at its import)."""
    core = getattr(np, "_core", None) or getattr(np, "core", None)
    set_advice = getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)
    if set_advice is None:
        return False
    set_advice(False)
    return True


def _malloc_keeps_freed_memory() -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1)


def configure_memory() -> bool:
    """Small pages for numpy, freed memory kept by malloc (module docstring); True when
    both are set. Idempotent; does nothing (False) off Linux or with
    `RDC_MEMORY_DEFAULTS=1`."""
    global _configured
    if _configured:
        return True
    if os.environ.get(ENVIRONMENT, "") not in ("", "0") or not sys.platform.startswith("linux"):
        return False
    small_pages = _numpy_small_pages()
    kept = _malloc_keeps_freed_memory()
    if not (small_pages and kept):
        logger.debug(
            "memory: numpy small pages %s, malloc keeps freed memory %s", small_pages, kept
        )
    _configured = small_pages and kept
    return _configured
