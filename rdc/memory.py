"""Freed memory kept in the process for the next allocation (glibc's `mallopt`).

glibc's malloc hands a large block (32 MiB or more, numpy's point arrays and depth
buffers, pycolmap's image pyramids) straight back to the kernel when it is freed, and
trims the top of its heap; the next block of that size is fresh memory again, each of
its pages faulted in and zeroed on first touch. On a virtual machine that reports free
pages to its host (virtio-balloon free page reporting, as on this project's 2-core
machines), a fresh page can cost 50 microseconds: 500 MB allocated and touched took 2 to
6 s there, against 0.1 s for memory the process already held. Step 9 on the small scene
took 66 s instead of 92 with freed memory kept (`docs/sfm_profile.md`).

`keep_freed_memory` tells malloc to serve every block from its heap (no block of its own
mapping) and to give the heap back only past `TRIM_THRESHOLD` bytes free at its top. A
process then holds the memory of its peak until it exits, a few percent above the peak
itself (step 9: 2.4 GB against 2.2). Every script calls it (`rdc.cli.entry_point`), and
so does a cluster worker before its first unit; forked processes inherit it. Set
`RDC_RETURN_FREED_MEMORY=1` to keep malloc's defaults.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

logger = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1
"""Free bytes at the top of the heap past which malloc gives them back (mallopt's
largest: an int)."""
ENVIRONMENT = "RDC_RETURN_FREED_MEMORY"

_kept = False


def keep_freed_memory() -> bool:
    """Make this process's malloc keep freed memory (module docstring); True when it does.

    Idempotent; does nothing (False) off glibc or with `RDC_RETURN_FREED_MEMORY=1`."""
    global _kept
    if _kept:
        return True
    if os.environ.get(ENVIRONMENT, "") not in ("", "0") or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    if mallopt(M_MMAP_MAX, 0) != 1 or mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) != 1:
        logger.debug("mallopt refused: freed memory goes back to the system")
        return False
    _kept = True
    return True
