"""Checks of the run's folders before any work: clear messages, nothing written."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path

from rdc.errors import RdcError
from rdc.layout import Layout

logger = logging.getLogger(__name__)

LIDAR_EXTENSIONS = (".las", ".laz", ".ply")

# Rough sizes for the free-space estimate (bytes).
_FRAME_BYTES_PER_PIXEL = 0.4  # a high-quality JPEG frame
_RAW_DEPTH_BYTES_PER_PIXEL = 4.0  # float32 depth
_DEFAULT_FPS = 30.0


def _files(folder: Path, extensions: Iterable[str]) -> list[Path]:
    wanted = {e.lower() if e.startswith(".") else f".{e.lower()}" for e in extensions}
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in wanted)


def _is_inside(path: Path, folder: Path) -> bool:
    path, folder = path.resolve(), folder.resolve()
    return path == folder or folder in path.parents


def check_input_folder(
    input_folder: Path,
    *,
    lidar: bool,
    vid_ext: Sequence[str],
    pic_ext: Sequence[str],
    raw_ext: Sequence[str] = (),
) -> None:
    """The input folder exists and has the original's layout (Lidar/, Pictures/, Videos/)."""
    root = Path(input_folder)
    layout_help = (
        "lay it out as Input/Lidar/*.las|*.laz|*.ply, Input/Pictures/<folder>/<subfolder>/*.jpg, "
        "Input/Videos/*.mp4 (see the README, 'Input folder')"
    )
    if not root.exists():
        raise RdcError("the input folder does not exist", path=root, fix="pass --input_folder")
    if not root.is_dir():
        raise RdcError("the input folder is not a folder", path=root, fix="pass --input_folder")
    if lidar:
        lidar_folder = root / "Lidar"
        if not lidar_folder.is_dir():
            raise RdcError(
                "no Lidar folder in the input folder", path=lidar_folder, fix=layout_help
            )
        if not _files(lidar_folder, LIDAR_EXTENSIONS):
            raise RdcError(
                "no .las, .laz or .ply point cloud in the Lidar folder",
                path=lidar_folder,
                fix="put the lidar scan there, or use main_pipeline_no_lidar.py",
            )
    pictures = _files(root / "Pictures", (*pic_ext, *raw_ext))
    videos = _files(root / "Videos", vid_ext)
    if not pictures and not videos:
        raise RdcError(
            "no pictures (Pictures/) and no videos (Videos/) in the input folder, with extensions "
            f"{', '.join((*pic_ext, *raw_ext))} for pictures and {', '.join(vid_ext)} for videos",
            path=root,
            fix=layout_help + "; or set --pic_ext / --vid_ext",
        )


def check_output_folders(layout: Layout) -> None:
    """Workspace and outputs are not inside the input folder (which is never written)."""
    input_root = layout.input.root
    for option, folder in (
        ("--workspace", layout.workspace.root),
        ("--raw_output_folder", layout.raw.root),
        ("--converted_output_folder", layout.converted.root),
    ):
        if _is_inside(folder, input_root):
            raise RdcError(
                f"{option} is inside the input folder {input_root}, which rdc never writes to",
                path=folder,
                fix=f"give {option} a folder outside the input folder",
            )
        if folder.exists() and not folder.is_dir():
            raise RdcError(f"{option} is a file, not a folder", path=folder, fix=f"fix {option}")


def _video_pixels(videos: Sequence[Path]) -> float:
    """Total pixels of all frames of `videos` (decoded headers only)."""
    import av

    total = 0.0
    for video in videos:
        try:
            with av.open(str(video)) as container:
                stream = container.streams.video[0]
                frames = stream.frames
                if not frames and stream.duration and stream.time_base:
                    rate = float(stream.average_rate or _DEFAULT_FPS)
                    frames = int(float(stream.duration * stream.time_base) * rate)
                context = stream.codec_context
                total += float(frames or 0) * context.width * context.height
        except (av.error.FFmpegError, IndexError, OSError) as error:
            raise RdcError(
                f"cannot read this video: {error}",
                path=video,
                fix="check the file plays (e.g. with ffprobe), or remove it from the input folder",
            ) from error
    return total


def check_video_metadata(input_folder: Path, vid_ext: Sequence[str], source: str = "auto") -> int:
    """Read every video's telemetry, before any work: with `source` "auto" (the order of
    `rdc.media.telemetry`) its `<stem>_metadata.csv` against the video, else its Parrot
    metadata track, else its GoPro GPMF track, else its DJI SRT sidecar; with "csv",
    "parrot", "gopro" or "srt" (the `--metadata_source` forced) that one only; with "pdraw"
    or "none", nothing.

    A wrong row count, a missing column or a bad value, a track or SRT file mostly bad,
    stops the run here, naming the file and the line, record or cue, instead of in step 3
    after the lidar preparation. Returns the number of telemetry files checked.
    """
    from rdc.media.metadata import metadata_csv_for, read_metadata_csv
    from rdc.media.probe import probe_video
    from rdc.media.telemetry.dji_srt import read_srt, srt_for
    from rdc.media.telemetry.mp4 import Mp4Error, read_movie
    from rdc.media.telemetry.sources import (
        gopro_track,
        parrot_track,
        read_gopro_track,
        read_parrot_track,
    )

    checked = 0
    for video in _files(Path(input_folder) / "Videos", vid_ext):
        csv = metadata_csv_for(video)
        if source in ("auto", "csv") and csv.is_file():
            read_metadata_csv(csv, probe_video(video))
            checked += 1
            continue
        if source in ("auto", "parrot", "gopro"):
            try:
                movie = read_movie(video)
            except Mp4Error:
                movie = None  # not for us to judge: probing the video says what is wrong
            if movie is not None and source != "gopro" and parrot_track(movie) is not None:
                read_parrot_track(video, movie)
                checked += 1
                continue
            if movie is not None and source != "parrot" and gopro_track(movie) is not None:
                if read_gopro_track(video, movie) is not None:
                    checked += 1
                    continue
        srt = srt_for(video) if source in ("auto", "srt") else None
        if srt is not None:
            read_srt(srt)
            checked += 1
    return checked


def estimate_space(input_folder: Path, vid_ext: Sequence[str]) -> dict[str, float]:
    """Rough bytes needed by workspace, raw output and converted output."""
    videos = _files(Path(input_folder) / "Videos", vid_ext)
    pixels = _video_pixels(videos)
    picture_folder = Path(input_folder) / "Pictures"
    pictures_bytes = (
        sum(p.stat().st_size for p in picture_folder.rglob("*") if p.is_file())
        if picture_folder.is_dir()
        else 0
    )
    frames = pixels * _FRAME_BYTES_PER_PIXEL
    return {
        "workspace": 0.3 * frames + 2 * pictures_bytes,
        "raw_output": frames + pixels * _RAW_DEPTH_BYTES_PER_PIXEL / 4,  # depth is sparse, gz
        "converted_output": (frames + pixels * _RAW_DEPTH_BYTES_PER_PIXEL) / 4,
    }


def warn_free_space(layout: Layout, estimate: dict[str, float]) -> list[str]:
    """Warn (never fail) when a destination's disk has less room than the rough estimate."""
    warnings = []
    for key, folder in (
        ("workspace", layout.workspace.root),
        ("raw_output", layout.raw.root),
        ("converted_output", layout.converted.root),
    ):
        existing = folder
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        free = shutil.disk_usage(existing).free
        if estimate[key] > free:
            message = (
                f"{folder}: about {estimate[key] / 1e9:.1f} GB may be needed for the "
                f"{key.replace('_', ' ')} but only {free / 1e9:.1f} GB are free there"
            )
            logger.warning(message)
            warnings.append(message)
    return warnings
