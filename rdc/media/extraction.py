"""Video frames to `<stem>_<frame:05d>.jpg` (frame 1-based, decoder order; docs/formats.md).

By default PyAV decodes (the codec's own threads) and converts to BGR, and
OpenCV's libjpeg-turbo encodes in a small thread pool at JPEG quality `JPEG_QUALITY`; each file is
written beside its final name and renamed, so an interrupted extraction never
leaves a truncated frame. With `ffmpeg` (`--ffmpeg`), the executable does the
work (`-q:v 2`, every decoded frame kept with `-fps_mode passthrough`).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import av
import cv2
import numpy as np
from tqdm import tqdm

from rdc.errors import RdcError
from rdc.external import run_program
from rdc.layout import frame_name

logger = logging.getLogger(__name__)

JPEG_QUALITY = 95
#: Most frames selected with ffmpeg's `select` filter; above, all are decoded to a
#: temporary folder and the wanted ones kept.
FFMPEG_SELECT_LIMIT = 400
_QUEUE_PER_WORKER = 4


def _write_jpeg(image_bgr: np.ndarray, path: Path, quality: int) -> None:
    ok, buffer = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OSError(f"JPEG encoding failed for {path}")
    partial = path.with_name(f".{path.name}.part")
    partial.write_bytes(buffer.tobytes())
    os.replace(partial, path)


def extract_frames(
    video: Path,
    folder: Path,
    stem: str | None = None,
    frames: Sequence[int] | None = None,
    *,
    quality: int = JPEG_QUALITY,
    ffmpeg: Path | None = None,
    skip_existing: bool = False,
    workers: int | None = None,
) -> list[Path]:
    """Write frames of `video` to `folder/<stem>_<frame:05d>.jpg`; return their paths.

    Args:
        video: the video file.
        folder: where the frames go (created).
        stem: name prefix, default the video's stem.
        frames: 1-based frame numbers to write; None for all.
        quality: JPEG quality (PyAV path; ffmpeg uses `-q:v 2`).
        ffmpeg: the ffmpeg executable; None decodes with PyAV.
        skip_existing: keep frames already in `folder` instead of writing them again.
        workers: JPEG encoding threads (default: the CPU count).

    Raises `RdcError` naming the video when it cannot be decoded or ends before a
    wanted frame.
    """
    video, folder = Path(video), Path(folder)
    stem = stem or video.stem
    folder.mkdir(parents=True, exist_ok=True)
    wanted = None if frames is None else sorted({int(f) for f in frames})
    if wanted is not None and wanted and wanted[0] < 1:
        raise ValueError(f"frame {wanted[0]} but frames are numbered from 1")
    if skip_existing and wanted is not None:
        wanted = [f for f in wanted if not (folder / frame_name(stem, f)).is_file()]
    if wanted is not None and not wanted:
        return []
    if ffmpeg is not None:
        return _extract_with_ffmpeg(ffmpeg, video, folder, stem, wanted, skip_existing)
    return _extract_with_pyav(video, folder, stem, wanted, quality, skip_existing, workers)


def _extract_with_pyav(
    video: Path,
    folder: Path,
    stem: str,
    wanted: list[int] | None,
    quality: int,
    skip_existing: bool,
    workers: int | None,
) -> list[Path]:
    n_workers = workers or max(1, os.cpu_count() or 1)
    wanted_set = None if wanted is None else set(wanted)
    last = None if wanted is None else wanted[-1]
    written: list[Path] = []
    pending: deque[Future[None]] = deque()
    decoded = 0
    try:
        with (
            av.open(str(video)) as container,
            ThreadPoolExecutor(n_workers, thread_name_prefix="jpeg") as pool,
        ):
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            total = stream.frames or None if wanted is None else len(wanted)
            progress = tqdm(total=total, desc=stem, unit="frame", disable=None, leave=False)

            def encode(image_bgr: np.ndarray, path: Path) -> None:
                _write_jpeg(image_bgr, path, quality)

            for decoded, frame in enumerate(container.decode(stream), start=1):
                if wanted_set is not None and decoded not in wanted_set:
                    continue
                path = folder / frame_name(stem, decoded)
                written.append(path)
                progress.update()
                if skip_existing and path.is_file():
                    continue
                # The colour conversion (swscale) is fastest here; encoding goes to the pool.
                image = frame.to_ndarray(format="bgr24")
                pending.append(pool.submit(encode, image, path))
                while len(pending) > _QUEUE_PER_WORKER * n_workers:
                    pending.popleft().result()
                if last is not None and decoded >= last:
                    break
            while pending:
                pending.popleft().result()
            progress.close()
    except av.error.FFmpegError as error:
        raise RdcError(
            f"cannot decode this video (after frame {decoded}): {error}",
            path=video,
            fix="check that the file plays (e.g. `ffprobe FILE`), or remove it from the input "
            "folder",
        ) from error
    if last is not None and decoded < last:
        raise RdcError(
            f"the video ends at frame {decoded}, frame {last} was asked for",
            path=video,
            fix="the video changed since its metadata was written: run the video step again",
        )
    logger.debug("%s: %d frames written to %s", video, len(written), folder)
    return written


def _extract_with_ffmpeg(
    ffmpeg: Path,
    video: Path,
    folder: Path,
    stem: str,
    wanted: list[int] | None,
    skip_existing: bool,
) -> list[Path]:
    base = [os.fspath(ffmpeg), "-nostdin", "-hide_banner", "-loglevel", "error", "-y"]
    fix = "give --ffmpeg the path to an ffmpeg executable (5.1 or newer), or leave it out"
    with tempfile.TemporaryDirectory(prefix=".rdc_ffmpeg_", dir=folder) as scratch:
        pattern = os.path.join(scratch, "%08d.jpg")
        args = [*base, "-i", os.fspath(video), "-map", "0:v:0"]
        select = wanted is not None and len(wanted) <= FFMPEG_SELECT_LIMIT
        if select:
            assert wanted is not None
            expression = "+".join(f"eq(n\\,{f - 1})" for f in wanted)
            args += ["-vf", f"select='{expression}'"]
        args += ["-fps_mode", "passthrough", "-q:v", "2", "-start_number", "1", pattern]
        run_program(args, fix=fix)
        produced = sorted(Path(scratch).glob("*.jpg"))
        numbers = wanted if select else list(range(1, len(produced) + 1))
        assert numbers is not None
        if len(produced) < len(numbers):
            raise RdcError(
                f"ffmpeg wrote {len(produced)} frames, {len(numbers)} were asked for",
                path=video,
                fix="check that the file plays to its end (e.g. `ffprobe FILE`)",
            )
        keep = set(wanted) if wanted is not None else None
        written = []
        for path, number in zip(produced, numbers, strict=False):
            if keep is not None and number not in keep:
                continue
            target = folder / frame_name(stem, number)
            if not (skip_existing and target.is_file()):
                shutil.move(path, target)
            written.append(target)
    if wanted is not None and len(written) < len(wanted):
        raise RdcError(
            f"the video ends at frame {len(produced)}, frame {wanted[-1]} was asked for",
            path=video,
            fix="the video changed since its metadata was written: run the video step again",
        )
    return written
