"""Ray casting and rendering spread over worker processes, each with its own Embree scene.

The workers are forked from the parent once the mesh and the textures exist, so
they share them without copying; the parent itself never builds an Embree
scene when there are workers. With one worker everything runs in-process.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from rdc.synthetic.cameras import SyntheticCamera
from rdc.synthetic.capture import FrameExposure, render_exposed
from rdc.synthetic.mesh import Mesh
from rdc.synthetic.render import Renderer
from rdc.synthetic.texture import TextureBank

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

# What the forked workers inherit, and the renderer each of them builds.
_SHARED: dict[str, Any] = {}
_STATE: dict[str, Renderer] = {}


@dataclass(frozen=True)
class RenderJob:
    """Render one view; optionally save its depth (`.npy`) and its image (JPEG with EXIF)."""

    camera: SyntheticCamera
    cam_from_world: F64
    """(3, 3) rotation, scene frame."""
    centre: F64
    """(3,) camera centre, scene frame, metres."""
    depth_path: str | None = None
    jpeg_path: str | None = None
    jpeg_quality: int = 93
    exif: bytes = b""
    return_rgb: bool = True
    exposure: FrameExposure | None = None
    """A real capture's frame (`rdc.synthetic.capture`): rendered by `WorkerPool.exposed`."""


def _init_worker() -> None:
    # No cv2.setNumThreads here: in a forked child it waits for the parent's threads forever.
    _STATE["renderer"] = Renderer(_SHARED["mesh"], _SHARED["textures"], _SHARED["shadow_region"])


def _renderer() -> Renderer:
    return _STATE["renderer"]


def _run_frame(job: RenderJob) -> NDArray[np.uint8] | None:
    view = _renderer().render(job.camera, job.cam_from_world, job.centre)
    if job.depth_path is not None:
        np.save(job.depth_path, view.depth_m)
    if job.jpeg_path is not None:
        Image.fromarray(view.rgb).save(
            job.jpeg_path, format="JPEG", quality=job.jpeg_quality, exif=job.exif
        )
    return view.rgb if job.return_rgb else None


def _run_exposed(job: RenderJob) -> tuple[NDArray[np.uint8], int]:
    assert job.exposure is not None
    rgb, depth, samples = render_exposed(_renderer(), job.camera, job.exposure)
    if job.depth_path is not None:
        np.save(job.depth_path, depth)
    return rgb, samples


def _run_cast(args: tuple[F64, F32]) -> tuple[NDArray[np.int32], F32]:
    origins, directions = args
    return _renderer().caster.cast(origins, directions)


def _run_returns(args: tuple[F64, F32, float]) -> tuple[NDArray[np.int32], F32, F32]:
    """First hits of unit rays and the shaded colour there (for lidar returns)."""
    origins, directions, footprint_m = args
    renderer = _renderer()
    prim, t = renderer.caster.cast(origins, directions)
    colour = np.zeros((len(prim), 3), dtype=np.float32)
    hit = np.flatnonzero(prim >= 0)
    o = origins if origins.ndim == 1 else origins[hit]
    points = o + t[hit, None].astype(np.float64) * directions[hit]
    footprint = np.full(len(hit), footprint_m)
    colour[hit] = renderer.surface_colour(prim[hit], points, directions[hit], footprint)
    return prim, t, colour


class WorkerPool:
    """`workers` processes (default: the CPU count) that render and cast rays.

    Each builds its own `Renderer` (Embree scene and shadow map over `shadow_region`).
    """

    def __init__(
        self,
        mesh: Mesh,
        textures: TextureBank,
        workers: int | None = None,
        shadow_region: tuple[float, float, float, float, float, float] | None = None,
    ):
        self.workers = max(1, workers or os.cpu_count() or 1)
        _SHARED.update(mesh=mesh, textures=textures, shadow_region=shadow_region)
        self._pool: Any = None
        # The workers run one thread each; OpenCV's own thread pool must not exist when
        # forking (a child would wait for its threads forever), so it is turned off here.
        self._cv2_threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        if self.workers > 1:
            context = multiprocessing.get_context("fork")
            self._pool = context.Pool(self.workers, initializer=_init_worker)
        else:
            _init_worker()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(terminate=exc is not None)

    def close(self, terminate: bool = False) -> None:
        """Stop the workers."""
        if self._pool is not None:
            if terminate:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
        _STATE.clear()
        _SHARED.clear()
        cv2.setNumThreads(self._cv2_threads)

    def frames(self, jobs: Iterable[RenderJob]) -> Iterator[NDArray[np.uint8] | None]:
        """Run the jobs; yield their images (or None) in the jobs' order."""
        if self._pool is None:
            yield from map(_run_frame, jobs)
        else:
            yield from self._pool.imap(_run_frame, jobs, chunksize=2)

    def exposed(self, jobs: Iterable[RenderJob]) -> Iterator[tuple[NDArray[np.uint8], int]]:
        """Run jobs of real-capture frames (`RenderJob.exposure`); yield their images and
        blur sub-sample counts in the jobs' order."""
        if self._pool is None:
            yield from map(_run_exposed, jobs)
        else:
            yield from self._pool.imap(_run_exposed, jobs, chunksize=2)

    def cast(self, origins: F64, directions: F64) -> F32:
        """Hit distances (inf when missed) of rays from `origins` ((3,) or (N, 3))."""
        if self._pool is None:
            return _run_cast((origins, directions.astype(np.float32)))[1]
        return self._pool.apply(_run_cast, ((origins, directions.astype(np.float32)),))[1]

    def returns(
        self, origins: F64, directions: F64, footprint_m: float, chunk: int = 250_000
    ) -> tuple[NDArray[np.int32], F32, F32]:
        """First hit (face index, distance along the unit `directions`) and its colour.

        `origins` (N, 3) and `directions` (N, 3); the rays are split in chunks over the workers.
        """
        d = directions.astype(np.float32)
        pieces = [
            (origins[i : i + chunk], d[i : i + chunk], footprint_m) for i in range(0, len(d), chunk)
        ]
        results = (
            map(_run_returns, pieces)
            if self._pool is None
            else self._pool.imap(_run_returns, pieces)
        )
        prims, ts, colours = zip(*results, strict=True)
        return np.concatenate(prims), np.concatenate(ts), np.concatenate(colours)
