"""One video's raw ground truth -> its folder of the KITTI-like dataset (`convert_dataset.py`).

Inputs (see `rdc.dataset.io` for their exact formats):

- `final_model`: the COLMAP model of the video's localized frames (reconstruction
  frame and units); image names relative to `images_root`.
- `depth_dir` (and optionally `occlusion_dir`): raw depth maps
  `<frame file name>.gz` (or uncompressed), float32 H x W at the camera's
  resolution in the final model, metres, `inf`/0 where no ground truth.
- `metadata_path`: the video's `metadata.csv` (`image_path`, `frame`, `time` us),
  one row per video frame. Frames absent from the model are *not registered*.
  Without metadata (individual pictures), the frames are the model's images,
  sorted by name.
- `interpolated_frames_list`: image paths (one a line) whose pose was interpolated:
  they get a pose, but no `.npy` (their depth is not trusted) and an orange border
  in the visualization.
- `registration_matrix`: `matrix_thorough.txt`, a similarity reconstruction -> lidar;
  its scale `s = cbrt(det(M[:3, :3]))` makes the poses metric (the raw depth maps
  already are). None means `s = 1`.

Outputs (`docs/formats.md`, "Converted dataset"), in `dataset_folder`:

- `<stem>_<frame:05d>.jpg` for every frame whose image exists, cropped to a multiple
  of `downscale` and shrunk by it; `<stem>_<frame:05d>.npy`, float32 z-depth in metres
  with `inf` where no ground truth, each pixel the minimum of the finite depths of
  its block, for every registered, non-interpolated frame with a depth map; with
  occlusion maps, emptied where the occluders show a surface in the block nearer
  than that minimum (a foreground edge or a thin object that left no lidar point
  in the block: `rdc.dataset.video_frames.checked_block_min`).
  (Frame files are named after the source image's file name, without extension;
  for individual pictures in subfolders, the subfolders are joined with `_`.)
- `poses.txt`: KITTI odometry, one line of 12 floats (3x4 row-major) per metadata
  row, `first_cam_from_cam_i` (maps points from frame i's camera to the first
  localized frame's camera, COLMAP camera axes), the first localized frame being
  identity, `nan` x 12 for frames not localized; translations in metres.
- `intrinsics.txt` (3x3 K) and `camera.yaml` (COLMAP model name, all params with
  distortion, width, height), rescaled by `downscale`, when every localized frame
  has the same camera; otherwise `<frame>_intrinsics.txt`, `<frame>_camera.yaml`
  for each localized frame.
- `interpolated.txt`, `not_registered.txt`: image paths as in the metadata
  (relative to the image root), one a line.
- `metadata.csv`: one row per frame: `image_path` (as in the input metadata),
  `frame`, `time` (microseconds, as in the input metadata; empty without one),
  `registered`, `interpolated`, `camera_id` (the final model's), `camera_model`, `width`,
  `height`, `fx`, `fy`, `cx`, `cy` (the dataset's downscaled images, pixels; empty for a
  frame not localized when the video has several cameras), `pose00` ... `pose23` (the
  poses.txt line). The original's columns `time`, `width`, `height`, `camera_model` and
  `camera_id` mean the same.

Visualization (`rdc.dataset.visualization`): one 4-panel picture per frame, encoded
as one H.264 mp4 (`options.video`) or written as `<frame>.png` files in a folder.

Everything is written through `rdc.fsutil.atomic_path`: on any error, no output
(folder or video) is left half-written.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

import numpy as np
import yaml
from numpy.typing import NDArray
from tqdm import tqdm

from rdc.dataset.io import (
    CameraInfo,
    FloatArray,
    ModelImage,
    depth_file,
    frames_per_second,
    read_final_model,
    read_frame_list,
    read_frame_table,
)
from rdc.dataset.video_frames import ConversionJob, convert_frames
from rdc.dataset.visualization import VideoWriter
from rdc.errors import RdcError
from rdc.formats.registration_matrix import registration_scale
from rdc.fsutil import atomic_path
from rdc.layout import INDIVIDUAL_PICTURES, VIDEOS

logger = logging.getLogger(__name__)

POSE_COLUMNS = [f"pose{r}{c}" for r in range(3) for c in range(4)]
"""`pose00` ... `pose23`: the 3x4 `first_cam_from_cam_i`, row-major."""
METADATA_COLUMNS = [
    "image_path",
    "frame",
    "time",
    "registered",
    "interpolated",
    "camera_id",
    "camera_model",
    "width",
    "height",
    "fx",
    "fy",
    "cx",
    "cy",
    *POSE_COLUMNS,
]


@dataclass(frozen=True, kw_only=True)
class VideoSources:
    """Where one video's (or picture folder's) raw ground truth is."""

    final_model: Path
    depth_dir: Path
    images_root: Path
    metadata_path: Path | None = None
    occlusion_dir: Path | None = None
    interpolated_frames_list: Path | None = None
    registration_matrix: Path | None = None


@dataclass(frozen=True, kw_only=True)
class ConversionOptions:
    downscale: int = 1
    """Integer factor: images and depth maps are shrunk by it (block minimum for depth)."""
    threads: int = 1
    """Frames converted in parallel (worker processes); 1 converts in this process."""
    video: bool = True
    """Encode the visualization as one mp4; False writes one PNG per frame in a folder."""
    jpeg_quality: int = 95
    compressed: bool = False
    """Only gzip-compressed raw maps (`<frame file name>.gz`, GroundTruthCreator's
    `--compress_depth_maps`): an uncompressed one is refused (the original's `--compressed`);
    otherwise either form is read."""
    occlusion_check: bool = True
    """With occlusion maps: empty the depth pixels whose block the occluders show nearer than
    the block's lidar points (`rdc.dataset.video_frames.checked_block_min`)."""


@dataclass(frozen=True)
class ConversionResult:
    dataset_folder: Path
    visualization: Path | None
    frames: int
    registered: int
    interpolated: int
    depth_maps: int
    images: int


@dataclass(frozen=True)
class _Frame:
    image_path: str
    frame: int
    time_us: float
    """The input metadata's `time`; nan without one."""
    output_name: str
    model_image: ModelImage | None
    interpolated: bool


def relative_dataset_folder(image_paths: Sequence[str]) -> PurePosixPath:
    """The dataset folder (relative to the dataset root) of frames at `image_paths`.

    Image paths are relative to the image root: `Videos/<WxH>/<stem>/<frame>` gives
    `<WxH>/<stem>` and `Individual_pictures/<folder>/...` gives
    `individual_pictures/<folder>`, the tree of `rdc.layout.ConvertedOutput`;
    any other common folder is kept as it is.
    """
    parents = [PurePosixPath(p).parent.parts for p in image_paths]
    if not parents:
        raise ValueError("no image paths")
    common: list[str] = []
    for parts in zip(*parents, strict=False):
        if len(set(parts)) != 1:
            break
        common.append(parts[0])
    if common and common[0] == VIDEOS and len(common) >= 3:
        return PurePosixPath(*common[1:3])
    if common and common[0] == INDIVIDUAL_PICTURES and len(common) >= 2:
        return PurePosixPath(INDIVIDUAL_PICTURES.lower(), common[1])
    if not common:
        raise ValueError(f"{image_paths[0]!r} and others share no folder")
    return PurePosixPath(*common)


def frame_names(image_paths: Sequence[str]) -> list[str]:
    """File name stems of the frames at `image_paths` in their dataset folder.

    The image file name without extension (`vid1_00001`); for pictures in subfolders of
    the frames' common folder, the subfolders and the stem joined with `_`. Raises
    `RdcError` when two frames would get the same name.
    """
    paths = [PurePosixPath(p) for p in image_paths]
    depth = min(len(p.parent.parts) for p in paths)
    common = 0
    while common < depth and len({p.parts[common] for p in paths}) == 1:
        common += 1
    names = ["_".join((*p.parent.parts[common:], p.stem)) for p in paths]
    if len(set(names)) != len(names):
        duplicates = sorted({n for n in names if names.count(n) > 1})
        raise RdcError(
            f"several frames would be written as {duplicates[0]}.jpg",
            fix="give the frames distinct file names",
        )
    return names


def relative_poses(cam_from_world: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
    """`first_cam_from_cam_i` (N x 3 x 4) from `cam_i_from_world` (N x 3 x 4), the first
    being the reference; translations multiplied by `scale` (e.g. to metres)."""
    rotations, translations = cam_from_world[:, :, :3], cam_from_world[:, :, 3]
    r0, t0 = rotations[0], translations[0]
    r_rel = r0 @ np.transpose(rotations, (0, 2, 1))
    t_rel = t0 - np.einsum("nij,nj->ni", r_rel, translations)
    return np.concatenate([r_rel, scale * t_rel[:, :, None]], axis=2)


def _frames(
    sources: VideoSources, model: dict[str, ModelImage], interpolated: set[str]
) -> tuple[list[_Frame], float]:
    """The frames, in frame order, and the video's framerate (30 when unknown)."""
    fps = 30.0
    if sources.metadata_path is not None:
        metadata = read_frame_table(sources.metadata_path)
        paths = metadata["image_path"].tolist()
        numbers = [int(f) for f in metadata["frame"]]
        times = [float(t) for t in metadata["time"]]
        fps = frames_per_second(metadata["time"].to_numpy())
        unknown = [name for name in model if name not in set(paths)]
        if len(unknown) == len(model):
            raise RdcError(
                f"none of the final model's {len(model)} images (e.g. {next(iter(model))}) is "
                "an image_path of the metadata",
                path=sources.metadata_path,
                fix="give the metadata.csv of the video whose --final_model this is; image "
                "paths must be relative to the image root in both",
            )
        if unknown:
            logger.warning(
                "%d images of the final model are not in %s and are ignored (e.g. %s)",
                len(unknown),
                sources.metadata_path,
                unknown[0],
            )
    else:
        paths = sorted(model)
        numbers = list(range(1, len(paths) + 1))
        times = [float("nan")] * len(paths)
    names = frame_names(paths)
    by_file_name = {PurePosixPath(p).name for p in interpolated if "/" not in p}
    frames = [
        _Frame(
            image_path=path,
            frame=number,
            time_us=time,
            output_name=name,
            model_image=model.get(path),
            interpolated=path in interpolated or PurePosixPath(path).name in by_file_name,
        )
        for path, number, time, name in zip(paths, numbers, times, names, strict=True)
    ]
    return frames, fps


def _check_sources(sources: VideoSources) -> None:
    if not sources.depth_dir.is_dir():
        raise RdcError(
            "the depth folder does not exist",
            path=sources.depth_dir,
            fix="give --depth_dir the video's raw ground truth (Raw_output/ground_truth_depth/"
            "<video>), written by the ground-truth step (step 10)",
        )
    if sources.occlusion_dir is not None and not sources.occlusion_dir.is_dir():
        raise RdcError(
            "the occlusion depth folder does not exist",
            path=sources.occlusion_dir,
            fix="give --occ_dir the video's occlusion depth (Raw_output/occlusion_depth/<video>)"
            " or leave the option out",
        )
    if not sources.images_root.is_dir():
        raise RdcError(
            "the image root folder does not exist",
            path=sources.images_root,
            fix="give --images_root_folder the folder the frames' image paths are relative to "
            "(Raw_output/COLMAP_img_root)",
        )


def _intrinsics_text(camera: CameraInfo) -> str:
    return "\n".join(" ".join(f"{v:.10g}" for v in row) for row in camera.intrinsics()) + "\n"


def _yaml_text(camera: CameraInfo) -> str:
    return yaml.safe_dump(camera.yaml_dict(), sort_keys=False)


def convert_video(
    sources: VideoSources,
    dataset_folder: Path,
    visualization: Path | None = None,
    options: ConversionOptions | None = None,
) -> ConversionResult:
    """Convert one video's raw ground truth into `dataset_folder` (see the module docstring).

    `visualization` is the mp4 to write (`options.video`) or the folder of PNGs
    (otherwise); None writes no visualization. Existing outputs are replaced once the
    new ones are complete. Raises `RdcError` on bad input, before or during the work;
    nothing is then left behind.
    """
    options = options or ConversionOptions()
    if options.downscale < 1:
        raise RdcError(f"--downscale {options.downscale}", fix="give a positive integer")
    _check_sources(sources)
    scale = registration_scale(sources.registration_matrix)
    model = read_final_model(sources.final_model)
    if not model:
        raise RdcError(
            "the final model has no localized image",
            path=sources.final_model,
            fix="localize the video first (video localization step)",
        )
    interpolated_list = set(read_frame_list(sources.interpolated_frames_list))
    frames, fps = _frames(sources, model, interpolated_list)
    registered_idx = [i for i, f in enumerate(frames) if f.model_image is not None]
    registered = [m for m in (f.model_image for f in frames) if m is not None]

    # Poses, relative to the first localized frame, metric.
    poses = np.full((len(frames), 3, 4), np.nan)
    cam_from_world: FloatArray = np.stack([m.cam_from_world for m in registered])
    poses[registered_idx] = relative_poses(cam_from_world, scale)

    # Cameras, downscaled.
    cameras = {m.camera for m in registered}
    single_camera = next(iter(cameras)) if len(cameras) == 1 else None
    small_cameras = {c: c.downscaled(options.downscale) for c in cameras}

    jobs: list[ConversionJob] = []
    missing_depth: list[str] = []
    intrinsics = np.full((len(frames), 4), np.nan)
    for i, frame in enumerate(frames):
        camera = frame.model_image.camera if frame.model_image is not None else single_camera
        if camera is not None:
            small = small_cameras[camera]
            intrinsics[i] = (small.fx, small.fy, small.cx, small.cy)
        image_path = sources.images_root / frame.image_path
        if not image_path.is_file():
            if frame.model_image is not None:
                raise RdcError(
                    "the image of a localized frame does not exist",
                    path=image_path,
                    fix="give --images_root_folder the image root holding every frame of the "
                    "video (Raw_output/COLMAP_img_root)",
                )
            logger.debug("no image for %s (not localized): skipped", frame.image_path)
            continue
        depth_path = occlusion_path = None
        if frame.model_image is not None:
            depth_path = depth_file(
                sources.depth_dir, frame.image_path, compressed=options.compressed
            )
            if depth_path is None and not frame.interpolated:
                missing_depth.append(frame.image_path)
            if sources.occlusion_dir is not None:
                occlusion_path = depth_file(
                    sources.occlusion_dir, frame.image_path, compressed=options.compressed
                )
        jobs.append(
            ConversionJob(
                image_path=image_path,
                output_name=frame.output_name,
                output_dir=Path(),  # set below, once the temporary folder exists
                camera_size=None if camera is None else (camera.width, camera.height),
                downscale=options.downscale,
                depth_path=depth_path,
                occlusion_path=occlusion_path,
                occlusion_check=options.occlusion_check,
                save_depth=not frame.interpolated,
                interpolated=frame.interpolated,
                visualization=visualization is not None,
                jpeg_quality=options.jpeg_quality,
            )
        )
    if missing_depth:
        logger.warning(
            "%d localized frames have no depth map in %s (e.g. %s)",
            len(missing_depth),
            sources.depth_dir,
            Path(missing_depth[0]).name,
        )
    n = len(frames)
    n_interpolated = sum(f.interpolated for f in frames)
    logger.info(
        "%d/%d frames not localized (%.1f%%), %d/%d interpolated (%.1f%%)",
        n - len(registered),
        n,
        100 * (n - len(registered)) / n,
        n_interpolated,
        n,
        100 * n_interpolated / n,
    )

    depth_maps = images = 0
    with contextlib.ExitStack() as stack:
        tmp_dataset = stack.enter_context(atomic_path(dataset_folder))
        tmp_dataset.mkdir(parents=True)
        writer: VideoWriter | None = None
        png_dir: Path | None = None
        if visualization is not None:
            tmp_visualization = stack.enter_context(atomic_path(visualization))
            if options.video:
                writer = stack.enter_context(VideoWriter(tmp_visualization, fps))
            else:
                tmp_visualization.mkdir(parents=True)
                png_dir = tmp_visualization
        _write_texts(tmp_dataset, frames, poses, intrinsics, single_camera, small_cameras)
        # The temporary folders are only known now.
        jobs = [replace(job, output_dir=tmp_dataset, png_dir=png_dir) for job in jobs]
        progress = tqdm(
            convert_frames(jobs, options.threads),
            total=len(jobs),
            desc=f"converting {dataset_folder.name}",
            unit="frame",
            leave=False,
        )
        for result in progress:
            images += result.image_written
            depth_maps += result.depth_written
            if writer is not None and result.visualization is not None:
                writer.write(result.visualization)
        if writer is not None and writer.frames_written == 0:
            raise RdcError(
                "no frame image found: nothing to put in the visualization video",
                path=sources.images_root,
                fix="check --images_root_folder",
            )
    logger.info(
        "%s: %d frames, %d images, %d depth maps%s",
        dataset_folder,
        n,
        images,
        depth_maps,
        f", visualization {visualization}" if visualization is not None else "",
    )
    return ConversionResult(
        dataset_folder=dataset_folder,
        visualization=visualization,
        frames=n,
        registered=len(registered),
        interpolated=n_interpolated,
        depth_maps=depth_maps,
        images=images,
    )


def _write_texts(
    folder: Path,
    frames: Sequence[_Frame],
    poses: NDArray[np.float64],
    intrinsics: NDArray[np.float64],
    single_camera: CameraInfo | None,
    small_cameras: dict[CameraInfo, CameraInfo],
) -> None:
    """poses.txt, intrinsics and camera files, frame lists and metadata.csv."""
    import pandas as pd

    flat_poses = poses.reshape(len(frames), 12)
    np.savetxt(folder / "poses.txt", flat_poses, fmt="%.10g")
    if single_camera is not None:
        small = small_cameras[single_camera]
        (folder / "intrinsics.txt").write_text(_intrinsics_text(small))
        (folder / "camera.yaml").write_text(_yaml_text(small))
    else:
        for frame in frames:
            if frame.model_image is None:
                continue
            small = small_cameras[frame.model_image.camera]
            (folder / f"{frame.output_name}_intrinsics.txt").write_text(_intrinsics_text(small))
            (folder / f"{frame.output_name}_camera.yaml").write_text(_yaml_text(small))
    interpolated = [f.image_path for f in frames if f.interpolated]
    not_registered = [f.image_path for f in frames if f.model_image is None]
    # a frame not localized has the video's camera when it has one only
    unknown: tuple[CameraInfo | None, int | None] = (None, None)
    if single_camera is not None:
        single_id = next(f.model_image.camera_id for f in frames if f.model_image)
        unknown = (small_cameras[single_camera], single_id)
    cameras: list[CameraInfo | None] = []
    camera_ids: list[int | None] = []
    for frame in frames:
        image = frame.model_image
        camera, camera_id = (small_cameras[image.camera], image.camera_id) if image else unknown
        cameras.append(camera)
        camera_ids.append(camera_id)
    (folder / "interpolated.txt").write_text("".join(f"{p}\n" for p in interpolated))
    (folder / "not_registered.txt").write_text("".join(f"{p}\n" for p in not_registered))
    table = pd.DataFrame(
        {
            "image_path": [f.image_path for f in frames],
            "frame": [f.frame for f in frames],
            "time": pd.array(
                [None if np.isnan(f.time_us) else round(f.time_us) for f in frames], "Int64"
            ),
            "registered": [f.model_image is not None for f in frames],
            "interpolated": [f.interpolated for f in frames],
            "camera_id": pd.array(camera_ids, "Int64"),
            "camera_model": [c.model if c is not None else None for c in cameras],
            "width": pd.array([c.width if c is not None else None for c in cameras], "Int64"),
            "height": pd.array([c.height if c is not None else None for c in cameras], "Int64"),
            "fx": intrinsics[:, 0],
            "fy": intrinsics[:, 1],
            "cx": intrinsics[:, 2],
            "cy": intrinsics[:, 3],
        }
    )
    table = pd.concat([table, pd.DataFrame(flat_poses, columns=POSE_COLUMNS)], axis=1)
    table[METADATA_COLUMNS].to_csv(folder / "metadata.csv", index=False)


def output_paths(
    sources: VideoSources,
    dataset_root: Path,
    visualization_root: Path | None,
    *,
    video: bool = True,
) -> tuple[Path, Path | None]:
    """Where `convert_video` writes a video's folder and visualization, from the roots.

    The folder mirrors the frames' place in the image root (`relative_dataset_folder`):
    `<dataset_root>/<WxH>/<stem>`, and the visualization is
    `<visualization_root>/<WxH>/<stem>.mp4` (`video`) or the folder of PNGs
    `<visualization_root>/<WxH>/<stem>/`; individual pictures always get PNGs, in
    `<visualization_root>/individual_pictures/<folder>/`.
    """
    if sources.metadata_path is not None:
        image_paths = read_frame_table(sources.metadata_path)["image_path"].tolist()
    else:
        image_paths = sorted(read_final_model(sources.final_model))
    if not image_paths:
        raise RdcError(
            "no frame listed",
            path=sources.metadata_path or sources.final_model,
            fix="give the video's metadata.csv and final model",
        )
    try:
        relative = relative_dataset_folder(image_paths)
    except ValueError as error:
        raise RdcError(
            f"the frames are in no common folder ({error})",
            path=sources.metadata_path or sources.final_model,
            fix="one conversion is for the frames of one video or one picture folder",
        ) from error
    folder = Path(dataset_root) / relative
    if visualization_root is None:
        return folder, None
    pictures = relative.parts[0] == INDIVIDUAL_PICTURES.lower()
    if video and not pictures:
        return folder, Path(visualization_root) / relative.parent / f"{relative.name}.mp4"
    return folder, Path(visualization_root) / relative


def convert_into_dataset(
    sources: VideoSources,
    dataset_root: Path,
    visualization_root: Path | None = None,
    options: ConversionOptions | None = None,
) -> ConversionResult:
    """`convert_video` into the dataset tree at `dataset_root` (see `output_paths`)."""
    options = options or ConversionOptions()
    _check_sources(sources)
    folder, visualization = output_paths(
        sources, dataset_root, visualization_root, video=options.video
    )
    if visualization is not None and visualization.suffix != ".mp4":
        options = replace(options, video=False)
    return convert_video(sources, folder, visualization, options)
