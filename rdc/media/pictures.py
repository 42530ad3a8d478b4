"""Step 2's pictures: `Input/Pictures` into `COLMAP_img_root/Individual_pictures`.

The tree is kept: `Pictures/a/b/01.jpg` becomes `Individual_pictures/a/b/01.jpg`.
JPEG and PNG files are copied as they are; RAW files (`--raw_ext`, e.g. `.ARW`,
`.NEF`, `.DNG`) are developed with rawpy (camera white balance, 8 bits) to
`<stem>.jpg` at JPEG quality `JPEG_QUALITY`, keeping the EXIF Pillow can read.
A RAW file beside a JPEG of the same stem is skipped (the camera's own JPEG is
used). Each leaf folder is one camera (`--generic_model`), whose initial focal
length comes from EXIF (35 mm equivalent, else focal length and focal-plane
resolution; the folder's median) when present, else COLMAP's guess.

Each picture is decoded in full once, here, before it is copied: one that cannot be (a
truncated or corrupt file, a RAW file LibRaw cannot develop) is skipped, as COLMAP skips
an image it cannot read, with a warning naming the input file; the caller decides whether
enough remain (`SkippedPicture`, `write_skipped_list`).

`prepare_pictures` is the whole of step 2 (its adapter: `rdc.media.step.run_pictures`).
"""

from __future__ import annotations

import logging
import shutil
import warnings
from collections.abc import Container, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd
from PIL import Image
from tqdm import tqdm

from rdc.errors import RdcError
from rdc.formats.database import CameraRow, ImageRow, write_rows
from rdc.formats.lists import georef_lines, list_text
from rdc.fsutil import atomic_path, write_text_atomic
from rdc.layout import INDIVIDUAL_PICTURES, Workspace
from rdc.media.cameras import default_camera
from rdc.media.centroid import first_valid, workspace_centroid
from rdc.media.exif import ExifInfo, read_exif
from rdc.media.gps import check_system, gps_to_system, outside_system
from rdc.media.sky import generate_sky_masks
from rdc.step_options import PicturesStepOptions

logger = logging.getLogger(__name__)

JPEG_QUALITY = 95
_LIST_AT_MOST = 20


@dataclass(frozen=True)
class SkippedPicture:
    """A picture of the input that cannot be read, and why."""

    source: Path
    reason: str


class UnreadablePicture(RdcError):
    """A picture file that cannot be decoded (truncated, corrupt, not what its name says)."""


def picture_problem(path: Path) -> str | None:
    """Why the JPEG or PNG `path` cannot be decoded in full (None: it can).

    The whole image is decoded, so that a truncated file is found here and not by the
    feature extraction of step 4.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # odd EXIF, large images: not a reason to skip
            with Image.open(path) as image:
                image.load()
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as error:
        return f"cannot decode it ({type(error).__name__}: {error})"
    return None


@dataclass(frozen=True)
class Picture:
    """One picture of the input.

    Attributes:
        source: the input file.
        name: its image name, relative to the image root (`Individual_pictures/a/b/01.jpg`).
        folder: its leaf folder relative to `Input/Pictures` (`a/b`; `""` at the top).
        raw: developed from a RAW file.
        exif: what its EXIF says (size of the picture as written to the image root).
    """

    source: Path
    name: str
    folder: str
    raw: bool
    exif: ExifInfo


def _wanted(extensions: Sequence[str]) -> set[str]:
    return {e.lower() if e.startswith(".") else f".{e.lower()}" for e in extensions}


def find_pictures(root: Path, pic_ext: Sequence[str], raw_ext: Sequence[str]) -> list[Path]:
    """Picture files under `root` (recursively, sorted) with one of the extensions."""
    if not root.is_dir():
        return []
    wanted = _wanted(pic_ext) | _wanted(raw_ext)
    return sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in wanted)


def develop_raw(source: Path, destination: Path) -> tuple[int, int]:
    """Develop a RAW file to a JPEG (quality `JPEG_QUALITY`); returns (width, height).

    Raises `RdcError` when rawpy (the `raw` extra) is missing, `UnreadablePicture` when
    it cannot read the file.
    """
    try:
        import rawpy
    except ImportError as error:
        raise RdcError(
            "RAW pictures need rawpy", path=source, fix="pip install rawpy (the 'raw' extra)"
        ) from error
    try:
        with rawpy.imread(str(source)) as raw:
            rgb = raw.postprocess(use_camera_wb=True, output_bps=8)
    except Exception as error:  # rawpy raises LibRaw* errors, not one base class
        raise UnreadablePicture(
            f"cannot develop this RAW picture: {type(error).__name__}: {error}",
            path=source,
            fix="check the file, convert it to JPEG yourself, or remove it from the input folder",
        ) from error
    image = Image.fromarray(np.ascontiguousarray(rgb))
    exif_bytes = b""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(source) as original:
                exif_bytes = original.getexif().tobytes()
    except Exception:  # many RAW files are not TIFF enough for Pillow: no EXIF then
        logger.debug("%s: no EXIF readable by Pillow", source)
    image.save(destination, quality=JPEG_QUALITY, exif=exif_bytes)
    return image.size


def _planned(
    root: Path, pic_ext: Sequence[str], raw_ext: Sequence[str]
) -> list[tuple[Path, PurePosixPath, bool]]:
    """(source, path relative to the copy's root, RAW?) of every picture `copy_pictures` takes.

    A RAW file becomes `<stem>.jpg`; one beside a JPEG of the same stem is left out (the
    camera's own JPEG is used).
    """
    sources = find_pictures(root, pic_ext, raw_ext)
    raws = _wanted(raw_ext)
    taken = {
        p.relative_to(root).as_posix().lower() for p in sources if p.suffix.lower() not in raws
    }
    planned = []
    for source in sources:
        relative = PurePosixPath(source.relative_to(root).as_posix())
        is_raw = source.suffix.lower() in raws
        if is_raw:
            relative = relative.with_suffix(".jpg")
            if relative.as_posix().lower() in taken:
                logger.info("%s: skipped, the JPEG %s beside it is used", source, relative.name)
                continue
            taken.add(relative.as_posix().lower())
        planned.append((source, relative, is_raw))
    return planned


def picture_names(
    root: Path,
    *,
    pic_ext: Sequence[str],
    raw_ext: Sequence[str],
    image_root_name: str = INDIVIDUAL_PICTURES,
) -> list[str]:
    """The image names (`Individual_pictures/a/b/01.jpg`) `copy_pictures` would give the
    pictures under `root`, without copying anything."""
    return [f"{image_root_name}/{relative}" for _, relative, _ in _planned(root, pic_ext, raw_ext)]


def copy_pictures(
    root: Path,
    destination: Path,
    *,
    pic_ext: Sequence[str],
    raw_ext: Sequence[str],
    image_root_name: str = INDIVIDUAL_PICTURES,
    exclude: Container[str] = frozenset(),
) -> tuple[list[Picture], list[SkippedPicture]]:
    """Copy (or develop) the pictures under `root` into `destination`, keeping the tree.

    `destination` stands for `COLMAP_img_root/<image_root_name>` (the caller may pass a
    temporary folder renamed there later). Pictures whose image name is in `exclude`
    (e.g. those a workspace already has) are left out. Returns the pictures copied and
    those skipped because they cannot be decoded (a warning names each input file).
    """
    planned = [
        (source, relative, is_raw)
        for source, relative, is_raw in _planned(root, pic_ext, raw_ext)
        if f"{image_root_name}/{relative}" not in exclude
    ]
    pictures: list[Picture] = []
    skipped: list[SkippedPicture] = []
    for source, relative, is_raw in tqdm(planned, desc="pictures", unit="picture", disable=None):
        picture = _copy_picture(source, relative, is_raw, destination, image_root_name)
        if isinstance(picture, SkippedPicture):
            skipped.append(picture)
        else:
            pictures.append(picture)
    _warn_skipped(skipped, len(planned))
    _warn_exif_problems(pictures)
    return pictures, skipped


def _copy_picture(
    source: Path, relative: PurePosixPath, is_raw: bool, destination: Path, image_root_name: str
) -> Picture | SkippedPicture:
    """One picture of `copy_pictures`, or why it is skipped (nothing is written then)."""
    target = destination / relative
    size = None
    if is_raw:
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            size = develop_raw(source, target)
        except UnreadablePicture as error:
            target.unlink(missing_ok=True)
            return SkippedPicture(source, error.what)
    else:
        problem = picture_problem(source)
        if problem is not None:
            return SkippedPicture(source, problem)
    try:
        exif = read_exif(target if is_raw else source)
    except OSError as error:
        target.unlink(missing_ok=True)
        return SkippedPicture(source, f"cannot open it: {error}")
    if not is_raw:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
    if size is not None and (exif.width, exif.height) != size:
        exif = replace(exif, width=size[0], height=size[1])
    folder = relative.parent.as_posix()
    return Picture(
        source=source,
        name=f"{image_root_name}/{relative.as_posix()}",
        folder="" if folder == "." else folder,
        raw=is_raw,
        exif=exif,
    )


def _listing(skipped: Sequence[SkippedPicture]) -> str:
    listed = "\n".join(f"  {p.source}: {p.reason}" for p in skipped[:_LIST_AT_MOST])
    more = (
        f"\n  ... and {len(skipped) - _LIST_AT_MOST} more" if len(skipped) > _LIST_AT_MOST else ""
    )
    return listed + more


def _warn_skipped(skipped: Sequence[SkippedPicture], total: int) -> None:
    if skipped:
        logger.warning(
            "%d of %d pictures cannot be read and are skipped (fix or remove them to use "
            "them):\n%s",
            len(skipped),
            total,
            _listing(skipped),
        )


def check_enough_pictures(
    pictures: Sequence[Picture], skipped: Sequence[SkippedPicture], *, other_images: bool
) -> None:
    """Raise `RdcError` when unreadable pictures leave fewer than 2 images for the
    photogrammetry (`other_images`: video frames will join them)."""
    if skipped and len(pictures) < 2 and not other_images:
        raise RdcError(
            f"{len(skipped)} of {len(pictures) + len(skipped)} pictures cannot be read, which "
            f"leaves {len(pictures)} and no video: the photogrammetry needs at least 2 "
            f"images\n{_listing(skipped)}",
            path=skipped[0].source.parent,
            fix="replace the unreadable pictures by good copies, or add pictures or videos",
        )


def write_skipped_list(path: Path, skipped: Sequence[SkippedPicture]) -> Path | None:
    """List the skipped pictures in `path` (`<input file>\t<why>` a line; the run's
    summary counts them); remove an earlier list when none was skipped."""
    if not skipped:
        path.unlink(missing_ok=True)
        return None
    write_text_atomic(path, "".join(f"{p.source}\t{p.reason}\n" for p in skipped))
    return path


def _warn_exif_problems(pictures: Sequence[Picture]) -> None:
    bad = [p for p in pictures if p.exif.problem]
    if bad:
        listed = "\n".join(f"  {p.source}: {p.exif.problem}" for p in bad[:_LIST_AT_MOST])
        more = f"\n  ... and {len(bad) - _LIST_AT_MOST} more" if len(bad) > _LIST_AT_MOST else ""
        logger.warning(
            "%d picture(s) with unreadable EXIF, used without GPS:\n%s%s", len(bad), listed, more
        )
    without = sum(1 for p in pictures if not p.exif.has_gps)
    if without:
        logger.info("%d of %d pictures have no GPS position", without, len(pictures))


def folder_cameras(
    pictures: Sequence[Picture], generic_model: str
) -> tuple[dict[str, CameraRow], list[str]]:
    """One camera per leaf folder: `({folder: camera}, folder of each picture)`.

    Raises `RdcError` when the pictures of one folder differ in size (they must share
    one calibration).
    """
    folders = [p.folder for p in pictures]
    cameras: dict[str, CameraRow] = {}
    for folder in sorted(set(folders)):
        members = [p for p in pictures if p.folder == folder]
        sizes = sorted({(p.exif.width, p.exif.height) for p in members})
        if len(sizes) > 1:
            raise RdcError(
                f"the pictures of folder {folder or '.'!r} have different sizes "
                f"({', '.join(f'{w}x{h}' for w, h in sizes)}); a folder is one camera calibration",
                path=members[0].source.parent,
                fix="put pictures of each camera, lens and zoom level in a folder of their own",
            )
        width, height = sizes[0]
        focals = [f for f in (p.exif.focal_px() for p in members) if f is not None]
        focal = float(np.median(focals)) if focals else None
        camera = default_camera(generic_model, width, height, focal)
        cameras[folder] = CameraRow(
            generic_model, width, height, tuple(float(v) for v in camera.params), bool(focals)
        )
        logger.info(
            "camera of %s: %s %dx%d, focal %.1f px (%s)",
            folder or ".",
            generic_model,
            width,
            height,
            float(camera.mean_focal_length()),
            "EXIF" if focals else "guessed",
        )
    return cameras, folders


def gps_positions(pictures: Sequence[Picture], system: str) -> np.ndarray:
    """`(N, 3)` system coordinates (not centred) of the pictures; NaN rows without GPS
    (or without GPS altitude)."""
    lat = np.array([p.exif.latitude if p.exif.latitude is not None else np.nan for p in pictures])
    lon = np.array([p.exif.longitude if p.exif.longitude is not None else np.nan for p in pictures])
    alt = np.array([p.exif.altitude if p.exif.altitude is not None else np.nan for p in pictures])
    if not pictures:
        return np.zeros((0, 3))
    missing_altitude = np.isfinite(lat) & ~np.isfinite(alt)
    if missing_altitude.any():
        logger.warning(
            "%d picture(s) have a GPS position without altitude: not georeferenced",
            int(missing_altitude.sum()),
        )
    far = outside_system(lat, lon, system)
    if far is not None:
        logger.warning("pictures: %s", far)
    xyz = gps_to_system(lat, lon, alt, system)
    xyz[~np.isfinite(xyz).all(axis=1)] = np.nan
    return xyz


def pictures_table(
    pictures: Sequence[Picture],
    cameras: dict[str, CameraRow],
    xyz_system: np.ndarray,
    centroid: np.ndarray | None,
    camera_ids: dict[str, int],
    first_image_id: int = 1,
) -> pd.DataFrame:
    """One row per picture: `image_path`, `folder`, size, camera, EXIF GPS, centred
    `x y z` (world frame; NaN without GPS), `location_valid`, `camera_id`, `db_id`."""
    valid = np.isfinite(xyz_system).all(axis=1) & (centroid is not None)
    xyz = xyz_system - (centroid if centroid is not None else 0.0)
    xyz[~valid] = np.nan
    table = pd.DataFrame(
        {
            "image_path": [p.name for p in pictures],
            "folder": [p.folder for p in pictures],
            "source": [str(p.source) for p in pictures],
            "width": [p.exif.width for p in pictures],
            "height": [p.exif.height for p in pictures],
            "camera_model": [cameras[p.folder].model for p in pictures],
            "latitude": [p.exif.latitude for p in pictures],
            "longitude": [p.exif.longitude for p in pictures],
            "altitude": [p.exif.altitude for p in pictures],
            "x": xyz[:, 0] if len(xyz) else [],
            "y": xyz[:, 1] if len(xyz) else [],
            "z": xyz[:, 2] if len(xyz) else [],
            "location_valid": valid.astype(int),
            "camera_id": [camera_ids[p.folder] for p in pictures],
            "db_id": np.arange(first_image_id, first_image_id + len(pictures)),
        }
    )
    return table


# --------------------------------------------------------------------------- step 2


def prepare_pictures(
    pictures_folder: Path, videos_folder: Path, workspace: Workspace, options: PicturesStepOptions
) -> list[Path]:
    """Step 2: the pictures of `pictures_folder` (`Input/Pictures`) into the image root,
    their cameras and rows in a new `scan_thorough.db`, their GPS in `georef.txt` and
    `pictures_metadata.csv`, sky masks; the paths written.

    Pictures that cannot be decoded are skipped with a warning and listed in
    `unreadable_pictures.txt` (the summary counts them); the step stops only when they
    leave fewer than 2 images and no video (in `videos_folder`, `Input/Videos`)."""
    check_system(options.system)
    with ExitStack() as stack:
        folder = stack.enter_context(atomic_path(workspace.individual_pictures))
        folder.mkdir()
        pictures, skipped = copy_pictures(
            pictures_folder, folder, pic_ext=options.pic_ext, raw_ext=options.raw_ext
        )
        check_enough_pictures(
            pictures, skipped, other_images=_has_videos(videos_folder, options.vid_ext)
        )
        cameras, _ = folder_cameras(pictures, options.generic_model)
        xyz = gps_positions(pictures, options.system)
        centroid = workspace_centroid(workspace, first_valid(xyz))
        camera_ids = {name: i + 1 for i, name in enumerate(sorted(cameras))}
        table = pictures_table(pictures, cameras, xyz, centroid, camera_ids)

        database = stack.enter_context(atomic_path(workspace.thorough_db))
        positions = table[["x", "y", "z"]].to_numpy(dtype=np.float64)
        rows = [
            ImageRow(int(i), str(name), int(c), tuple(p) if np.isfinite(p).all() else None)
            for i, name, c, p in zip(
                table["db_id"], table["image_path"], table["camera_id"], positions, strict=True
            )
        ]
        write_rows(database, {camera_ids[k]: v for k, v in cameras.items()}, rows)

        georef = stack.enter_context(atomic_path(workspace.georef_txt))
        georef.write_text(list_text(georef_lines(table["image_path"].tolist(), positions)))
        listing = stack.enter_context(atomic_path(workspace.pictures_metadata))
        table.to_csv(listing, index=False, float_format="%.10g")
    logger.info(
        "%d pictures in %d cameras, %d georeferenced",
        len(pictures),
        len(cameras),
        int(table["location_valid"].sum()),
    )
    images = [workspace.colmap_img_root / name for name in table["image_path"]]
    generate_sky_masks(images, workspace.colmap_img_root, workspace.masks, overwrite=True)
    listed = write_skipped_list(workspace.unreadable_pictures, skipped)
    return [
        workspace.individual_pictures,
        workspace.thorough_db,
        workspace.georef_txt,
        workspace.pictures_metadata,
        *([listed] if listed is not None else []),
    ]


def _has_videos(folder: Path, vid_ext: Sequence[str]) -> bool:
    """Whether `folder` holds a video (whose frames join the pictures in step 4)."""
    wanted = {e.lower() for e in vid_ext}
    return folder.is_dir() and any(
        p.suffix.lower() in wanted and p.is_file() for p in folder.rglob("*")
    )
