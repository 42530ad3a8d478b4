"""Independent, reproducible random streams: one per named part of the scene."""

from __future__ import annotations

import zlib

import numpy as np


def rng_for(seed: int, *names: str | int) -> np.random.Generator:
    """A generator determined by `seed` and the names of what it draws (e.g. `"lidar", 1`).

    Each part of the scene draws from its own stream, so changing how many numbers
    one part draws leaves the others unchanged.
    """
    words = [int(seed) & 0xFFFFFFFF]
    for name in names:
        words.append(zlib.crc32(str(name).encode()) & 0xFFFFFFFF)
    return np.random.default_rng(np.random.SeedSequence(words))
