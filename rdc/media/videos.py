"""Step 3, `videos_to_colmap`: frames, metadata, optimal sampling, lists and database rows.

For every video under the video folder (the seed's `videos_to_colmap.py`):

1. probe it (PyAV) and read its metadata: `<stem>_metadata.csv` beside it, else
   PDrAW's vmeta-extract when `nw` is given, else none (a *generic* video);
2. centre its positions on the centroid (videos with absolute positions);
3. give its frames COLMAP cameras (one per group of equal model, size and
   parameters; Anafi cameras also by frame rate; one per generic video) and
   reserve their database rows;
4. select the thorough-scan frames (`rdc.media.sampling`), the low-fps frames
   and the localization chunks;
5. write `COLMAP_img_root/Videos/<W>x<H>/<stem>/` with `metadata.csv`,
   `lowfps.txt`, `full_chunk_<n>.txt`, `georef.txt`, `video.json` and the
   frames (with `save_space`, only the sampled and low-fps ones);

then `video_frames_for_thorough_scan.txt` and `georef.txt` at the image root,
the rows in the database and the inspection model at `COLMAP_img_root/Videos`.
Everything is checked before anything is written, and every output is written
through a temporary sibling renamed into place at the end (`atomic_path`).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from rdc.errors import RdcError
from rdc.fsutil import atomic_path
from rdc.layout import VIDEOS, VideoFolder, frame_name, resolution_name
from rdc.media import anafi
from rdc.media.database import CameraSpec, ImageRow, max_ids, remove_images_under, write_rows
from rdc.media.extraction import extract_frames
from rdc.media.gps import check_system
from rdc.media.lists import georef_lines, list_text, read_list
from rdc.media.metadata import (
    POSITION_COLUMNS,
    QUATERNION_COLUMNS,
    generic_metadata,
    metadata_csv_for,
    read_metadata_csv,
    write_metadata,
)
from rdc.media.model import build_model, cam_from_world_poses, write_model_files
from rdc.media.probe import VideoInfo, probe_video
from rdc.media.sampling import (
    chunk_of_frames,
    chunk_ranges,
    lowfps_mask,
    optimal_sample,
    sampling_features,
    separate_groups,
)
from rdc.media.sky import generate_sky_masks

logger = logging.getLogger(__name__)

#: Centred positions further than this from the centroid are probably in the wrong CRS.
FAR_FROM_CENTROID_M = 10_000.0
THOROUGH_LIST = "video_frames_for_thorough_scan.txt"
GEOREF_LIST = "georef.txt"

CentroidProvider = Callable[[np.ndarray | None], np.ndarray | None]
"""Given the first valid GPS position (system CRS) or None, the centroid to use, or None."""


@dataclass(frozen=True, kw_only=True)
class VideoOptions:
    """Options of step 3 (the seed's names; see `rdc.options.PipelineOptions`)."""

    system: str = "epsg:2154"
    total_frames: int = 500
    orientation_weight: float = 1.0
    resolution_weight: float = 1.0
    lowfps: float = 1.0
    max_sequence_length: int = 4000
    num_neighbours: int = 10
    include_lowfps_thorough: bool = False
    generic_model: str = "OPENCV"
    save_space: bool = False
    vid_ext: tuple[str, ...] = (".mp4", ".MP4")
    pic_ext: tuple[str, ...] = (".jpg", ".JPG", ".png", ".PNG")
    nw: Path | None = None
    ffmpeg: Path | None = None
    output_format: str = "bin"
    full_metadata: Path | None = None
    """Where to write every video's metadata in one CSV (None: not written)."""
    mask_root: Path | None = None
    """Write classical sky masks of the extracted frames there (None: no masks)."""
    seed: int = 0


@dataclass(frozen=True)
class VideoSource:
    path: Path
    no_groundtruth: bool = False


@dataclass
class Video:
    """One video through step 3: its file, probe, kind, folder and per-frame table."""

    source: VideoSource
    info: VideoInfo
    kind: str  # "csv", "anafi" or "generic"
    table: pd.DataFrame
    folder: VideoFolder = field(init=False)
    resolution: str = field(init=False)

    def __post_init__(self) -> None:
        self.resolution = resolution_name(self.info.width, self.info.height)

    @property
    def absolute(self) -> bool:
        """Whether its positions are absolute system coordinates (some frame has GPS)."""
        return bool(self.table["location_valid"].any())


@dataclass
class VideosResult:
    videos: list[Video]
    thorough: list[str]
    georef: list[str]
    centroid: np.ndarray | None
    outputs: list[Path]


# --------------------------------------------------------------------------- discovery


def find_videos(
    folder: Path, vid_ext: Sequence[str], no_groundtruth: Path | None = None
) -> list[VideoSource]:
    """Video files under `folder` (recursively, sorted); those under `no_groundtruth`
    are marked so (mapping only)."""
    wanted = set(vid_ext)
    if not folder.is_dir():
        return []
    found = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix in wanted)
    ngt = no_groundtruth.resolve() if no_groundtruth is not None else None
    return [VideoSource(p, ngt is not None and ngt in p.resolve().parents) for p in found]


def load_video(source: VideoSource, options: VideoOptions) -> Video:
    """Probe a video and read its metadata (CSV, vmeta-extract, or generic)."""
    info = probe_video(source.path)
    csv = metadata_csv_for(source.path)
    if csv.is_file():
        return Video(source, info, "csv", read_metadata_csv(csv, info))
    if options.nw is not None:
        try:
            table = anafi.read_anafi_metadata(options.nw, info, options.system)
            return Video(source, info, "anafi", table)
        except RdcError as error:
            logger.warning(
                "%s: no Anafi metadata (%s); treated as a generic video",
                source.path,
                str(error).splitlines()[0],
            )
    logger.info("%s: no metadata, a generic video (%s)", source.path, options.generic_model)
    return Video(source, info, "generic", generic_metadata(info, options.generic_model))


def _check_nw(nw: Path | None) -> None:
    if nw is not None and not (Path(nw).is_file() and os.access(nw, os.X_OK)):
        raise RdcError(
            "--nw is not an executable file",
            path=nw,
            fix="give the native-wrapper.sh of a PDrAW build, or leave --nw out",
        )


# --------------------------------------------------------------------------- planning


def _centre(videos: Sequence[Video], provider: CentroidProvider) -> np.ndarray | None:
    first = None
    for video in videos:
        valid = video.table["location_valid"].to_numpy()
        if valid.any():
            row = video.table.loc[int(np.argmax(valid)), list(POSITION_COLUMNS)]
            first = row.to_numpy(dtype=np.float64)
            break
    centroid = provider(first)
    for video in videos:
        if not video.absolute:
            continue
        if centroid is None:
            raise RdcError(
                "videos with GPS positions but no centroid",
                path=video.source.path,
                fix="give --centroid_path",
            )
        xyz = video.table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64) - centroid
        video.table.loc[:, list(POSITION_COLUMNS)] = xyz
        reach = np.nanmax(np.abs(xyz)) if np.isfinite(xyz).any() else 0.0
        if reach > FAR_FROM_CENTROID_M:
            logger.warning(
                "%s: positions up to %.0f km from the centroid: is --system the lidar's CRS?",
                video.source.path,
                reach / 1000,
            )
    return centroid


def _assign_cameras(videos: Sequence[Video], first_id: int) -> dict[int, CameraSpec]:
    """Fill each table's `camera_id`; return the cameras by id."""
    keys: dict[tuple[object, ...], int] = {}
    cameras: dict[int, CameraSpec] = {}
    for index, video in enumerate(videos):
        group: tuple[object, ...]
        if video.kind == "generic":
            group = ("generic", index)
        elif video.kind == "anafi":
            group = ("anafi", round(video.info.fps, 3))
        else:
            group = ("csv",)
        pairs = pd.Series(
            list(zip(video.table["camera_model"], video.table["camera_params"], strict=True))
        )
        codes, distinct = pd.factorize(pairs)
        camera_of_code = np.zeros(len(distinct), dtype=np.int64)
        for code, (model, values) in enumerate(distinct):
            key = (*group, str(model), video.info.width, video.info.height, tuple(values))
            if key not in keys:
                keys[key] = first_id + len(keys)
                cameras[keys[key]] = CameraSpec(
                    str(model),
                    video.info.width,
                    video.info.height,
                    tuple(float(v) for v in values),
                    prior_focal_length=video.kind != "generic",
                )
            camera_of_code[code] = keys[key]
        video.table["camera_id"] = camera_of_code[codes]
    logger.info("%d video cameras", len(cameras))
    return cameras


def _sample(videos: Sequence[Video], options: VideoOptions, n_pictures: int) -> None:
    """Fill `lowfps` and `sampled` of every table."""
    for video in videos:
        video.table["lowfps"] = lowfps_mask(video.table["time"].to_numpy(), options.lowfps)
        video.table["sampled"] = False
    preselected = 0
    if options.include_lowfps_thorough:
        for video in videos:
            if not video.absolute:
                video.table["sampled"] = video.table["lowfps"].to_numpy()
                preselected += int(video.table["sampled"].sum())
    budget = options.total_frames - n_pictures - preselected
    xyz_parts, q_parts, weight_parts, group_parts, owners = [], [], [], [], []
    relative_group = 0
    for index, video in enumerate(videos):
        xyz = video.table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
        usable = np.isfinite(xyz).all(axis=1) & ~video.table["sampled"].to_numpy()
        if not usable.any():
            continue
        if not video.absolute:
            relative_group += 1
        rows = np.flatnonzero(usable)
        xyz_parts.append(xyz[rows])
        q_parts.append(video.table.loc[rows, list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64))
        quality = video.table.loc[rows, "video_quality"].to_numpy(dtype=np.float64)
        weight_parts.append(quality**options.resolution_weight)
        group_parts.append(np.full(len(rows), 0 if video.absolute else relative_group))
        owners.append(np.stack([np.full(len(rows), index), rows], axis=1))
    if not xyz_parts:
        if budget > 0:
            logger.warning(
                "no video has positions: no frame sampled for the thorough scan%s",
                "" if options.include_lowfps_thorough else " (see --include_lowfps_thorough)",
            )
        return
    if budget <= 0:
        logger.warning(
            "--total_frames %d leaves no video frame for the thorough scan (%d pictures, %d "
            "low-fps frames)",
            options.total_frames,
            n_pictures,
            preselected,
        )
        return
    xyz_all = separate_groups(np.concatenate(xyz_parts), np.concatenate(group_parts))
    features = sampling_features(xyz_all, np.concatenate(q_parts), options.orientation_weight)
    weights = None if options.resolution_weight == 0 else np.concatenate(weight_parts)
    chosen = optimal_sample(features, budget, weights, seed=options.seed)
    owner = np.concatenate(owners)[chosen]
    for index, video in enumerate(videos):
        rows = owner[owner[:, 0] == index, 1]
        video.table.loc[rows, "sampled"] = True


def _chunks(video: Video, options: VideoOptions) -> list[tuple[int, int]]:
    ranges = chunk_ranges(len(video.table), options.max_sequence_length, options.num_neighbours)
    video.table["chunk"] = chunk_of_frames(ranges, len(video.table))
    return ranges


def _georef_fallback(videos: Sequence[Video]) -> Video | None:
    """Without any GPS, the relative video covering the largest extent stands in for GPS
    in `georef.txt` (the seed's rule: a model rescaled right, if not placed right)."""
    best, best_extent = None, 0.0
    for video in videos:
        xyz = video.table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
        xyz = xyz[np.isfinite(xyz).all(axis=1)]
        if video.absolute or len(xyz) < 2:
            continue
        extent = float(np.linalg.norm(xyz.max(axis=0) - xyz.min(axis=0)))
        if extent > best_extent:
            best, best_extent = video, extent
    return best


# --------------------------------------------------------------------------- writing


def _picture_names(colmap_img_root: Path, pic_ext: Sequence[str]) -> list[str]:
    wanted = set(pic_ext)
    videos = colmap_img_root / VIDEOS
    if not colmap_img_root.is_dir():
        return []
    return sorted(
        p.relative_to(colmap_img_root).as_posix()
        for p in colmap_img_root.rglob("*")
        if p.is_file() and p.suffix in wanted and videos not in p.parents
    )


def _video_info_json(video: Video) -> str:
    info = {
        "source": str(video.source.path.resolve()),
        "stem": video.info.stem,
        "resolution": video.resolution,
        "width": video.info.width,
        "height": video.info.height,
        "fps": video.info.fps,
        "frames": video.info.n_frames,
        "codec": video.info.codec,
        "kind": video.kind,
        "absolute_positions": video.absolute,
        "no_groundtruth": video.source.no_groundtruth,
    }
    return json.dumps(info, indent=2) + "\n"


def _write_video_folder(
    video: Video,
    folder: Path,
    ranges: Sequence[tuple[int, int]],
    thorough_georef: Sequence[str],
    georef_rows: np.ndarray,
    options: VideoOptions,
) -> None:
    """Fill `folder` (a temporary stand-in for the video folder) with frames and files."""
    folder.mkdir(parents=True)
    table = video.table
    names = table["image_path"].tolist()
    write_metadata(table, folder / "metadata.csv")
    lowfps = table["lowfps"].to_numpy()
    (folder / "lowfps.txt").write_text(list_text(np.asarray(names)[lowfps]))
    for n, (start, stop) in enumerate(ranges):
        (folder / f"full_chunk_{n}.txt").write_text(list_text(names[start:stop]))
    xyz = table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
    own = lowfps & georef_rows
    own_lines = georef_lines(np.asarray(names)[own].tolist(), xyz[own])
    (folder / "georef.txt").write_text(list_text([*thorough_georef, *own_lines]))
    (folder / "video.json").write_text(_video_info_json(video))
    wanted = None
    if options.save_space:
        keep = table["sampled"].to_numpy() | lowfps
        wanted = table["frame"].to_numpy()[keep].tolist()
    if wanted is None or wanted:
        extract_frames(video.source.path, folder, video.info.stem, wanted, ffmpeg=options.ffmpeg)


def videos_to_colmap(
    video_folder: Path,
    colmap_img_root: Path,
    thorough_db: Path,
    options: VideoOptions,
    centroid: CentroidProvider,
    *,
    no_groundtruth: Path | None = None,
) -> VideosResult:
    """Run step 3 (module docstring). `centroid` gives the centroid (see `CentroidProvider`).

    Raises `RdcError` for unreadable videos or metadata before writing anything.
    """
    check_system(options.system)
    _check_nw(options.nw)
    if options.lowfps <= 0:
        raise RdcError(f"--lowfps {options.lowfps} must be positive", fix="e.g. --lowfps 1")
    sources = find_videos(Path(video_folder), options.vid_ext, no_groundtruth)
    logger.info("%d videos under %s", len(sources), video_folder)
    videos = [load_video(s, options) for s in tqdm(sources, desc="probing", disable=None)]
    by_folder: dict[tuple[str, str], Path] = {}
    videos_root = Path(colmap_img_root) / VIDEOS
    for video in videos:
        key = (video.resolution, video.info.stem)
        if key in by_folder:
            raise RdcError(
                f"two videos of the same size share the stem {video.info.stem!r}: "
                f"{by_folder[key]} and {video.source.path}",
                path=video.source.path,
                fix="rename one of them (frames are named <stem>_<frame>.jpg)",
            )
        by_folder[key] = video.source.path
        video.folder = VideoFolder(
            videos_root / video.resolution / video.info.stem, video.info.stem
        )
        video.table["image_path"] = [
            f"{VIDEOS}/{video.resolution}/{video.info.stem}/{frame_name(video.info.stem, int(f))}"
            for f in video.table["frame"]
        ]
        video.table["width"] = video.info.width
        video.table["height"] = video.info.height
        video.table["framerate"] = video.info.fps
    used_centroid = _centre(videos, centroid)

    pictures = _picture_names(Path(colmap_img_root), options.pic_ext)
    _sample(videos, options, len(pictures))
    ranges = {video.info.stem + video.resolution: _chunks(video, options) for video in videos}

    # Georeference rows: frames with an absolute position, or the fallback video's.
    root_georef = Path(colmap_img_root) / GEOREF_LIST
    picture_georef = [line for line in read_list(root_georef) if not line.startswith(f"{VIDEOS}/")]
    fallback = None
    if not picture_georef and not any(v.absolute for v in videos):
        fallback = _georef_fallback(videos)
        if fallback is not None:
            logger.warning(
                "no GPS at all: the relative positions of %s stand in for it in georef.txt "
                "(scale only)",
                fallback.source.path,
            )
    georef_rows = {}
    thorough: list[str] = []
    thorough_georef: list[str] = []
    for video in videos:
        xyz = video.table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
        rows = video.table["location_valid"].to_numpy().copy()
        if video is fallback:
            rows = np.isfinite(xyz).all(axis=1)
        georef_rows[id(video)] = rows
        sampled = video.table["sampled"].to_numpy()
        names = video.table["image_path"].to_numpy()
        thorough.extend(names[sampled].tolist())
        thorough_georef.extend(georef_lines(names[sampled & rows].tolist(), xyz[sampled & rows]))
    logger.info(
        "thorough scan: %d pictures and %d video frames (--total_frames %d)",
        len(pictures),
        len(thorough),
        options.total_frames,
    )

    outputs: list[Path] = []
    with ExitStack() as stack:
        # The database: a copy of the current one, earlier video rows removed, ours added.
        db_tmp = stack.enter_context(atomic_path(thorough_db))
        if Path(thorough_db).is_file():
            shutil.copy2(thorough_db, db_tmp)
        remove_images_under(db_tmp, f"{VIDEOS}/")
        if db_tmp.exists():
            ids = max_ids(db_tmp)
        else:
            ids = {"camera": 0, "image": 0, "rig": 0, "frame": 0}
        cameras = _assign_cameras(videos, ids["camera"] + 1)
        next_image = ids["image"] + 1
        image_rows: list[ImageRow] = []
        for video in videos:
            n = len(video.table)
            video.table["db_id"] = np.arange(next_image, next_image + n)
            next_image += n
            xyz = video.table[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
            prior = video.table["location_valid"].to_numpy()
            for name, image_id, camera_id, position, has in zip(
                video.table["image_path"],
                video.table["db_id"],
                video.table["camera_id"],
                xyz,
                prior,
                strict=True,
            ):
                image_rows.append(
                    ImageRow(
                        int(image_id), str(name), int(camera_id), tuple(position) if has else None
                    )
                )
        write_rows(db_tmp, cameras, image_rows)
        outputs.append(Path(thorough_db))

        for video in tqdm(videos, desc="videos", unit="video", disable=None):
            tmp = stack.enter_context(atomic_path(video.folder.root))
            _write_video_folder(
                video,
                tmp,
                ranges[video.info.stem + video.resolution],
                thorough_georef,
                georef_rows[id(video)],
                options,
            )
            outputs.append(video.folder.metadata)

        thorough_path = Path(colmap_img_root) / THOROUGH_LIST
        tmp = stack.enter_context(atomic_path(thorough_path))
        tmp.write_text(list_text(thorough))
        tmp = stack.enter_context(atomic_path(root_georef))
        tmp.write_text(list_text([*picture_georef, *thorough_georef]))
        outputs += [thorough_path, root_georef]

        if options.full_metadata is not None and videos:
            tmp = stack.enter_context(atomic_path(options.full_metadata))
            full = pd.concat(
                [v.table.assign(video=str(v.folder.root.relative_to(videos_root))) for v in videos],
                ignore_index=True,
            )
            write_metadata(full, tmp)
            outputs.append(Path(options.full_metadata))

    if videos:
        outputs += _write_inspection_model(videos, cameras, videos_root, options.output_format)
    if options.mask_root is not None:
        frames = [
            video.folder.root / frame_name(video.info.stem, int(f))
            for video in videos
            for f in video.table["frame"]
            if (video.folder.root / frame_name(video.info.stem, int(f))).is_file()
        ]
        generate_sky_masks(frames, Path(colmap_img_root), options.mask_root, overwrite=True)
    return VideosResult(
        videos, thorough, [*picture_georef, *thorough_georef], used_centroid, outputs
    )


def _write_inspection_model(
    videos: Sequence[Video], cameras: dict[int, CameraSpec], folder: Path, output_format: str
) -> list[Path]:
    tables = pd.concat([v.table for v in videos], ignore_index=True)
    xyz = tables[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)
    quaternion = tables[list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64)
    posed = np.isfinite(xyz).all(axis=1) & np.isfinite(quaternion).all(axis=1)
    q, t = cam_from_world_poses(quaternion[posed], xyz[posed])
    model = build_model(
        cameras,
        tables["db_id"].to_numpy()[posed],
        tables["image_path"].to_numpy()[posed].tolist(),
        tables["camera_id"].to_numpy()[posed],
        q,
        t,
    )
    return write_model_files(model, folder, output_format)
