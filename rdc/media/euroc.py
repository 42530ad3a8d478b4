"""EuRoC MAV sequences converted into the pipeline's input (`convert_euroc.py`).

The EuRoC MAV dataset's Vicon room sequences (`V1_01_easy`, `V1_02_medium`, ...,
`V2_03_difficult`, in the ASL format that `rdc.formats.euroc` reads) become, per room
(`V1`, `V2`), an input folder of the pipeline:

    <output_dir>/<room>/Lidar/data.ply             the Leica scan, in the ground truth's world
    <output_dir>/<room>/Videos/<sequence>_<cam>.mp4 one H.264 video per camera and sequence
    <output_dir>/<room>/Videos/<sequence>_<cam>_metadata.csv  its frames' poses
    <output_dir>/<room>/Videos/<sequence>_<cam>_calibration.txt  its camera, held by step 4
    <output_dir>/<room>/Pictures/                   empty (EuRoC has no pictures)
    <output_dir>/<room>/colmap_from_GT/             a COLMAP model of every frame's true pose

**The poses.** EuRoC gives, per ground-truth row, the pose of a sensor S (the
estimate's body, for `state_groundtruth_estimate0` the IMU) in the world R: `p_RS_R` and
`q_RS`, so `T_RS = [R(q_RS) | p_RS_R]`. Each sensor's `sensor.yaml` places it on the
drone's body B: `T_BS` (the ground truth's, and each camera's `T_BC`). A camera C at a
frame's time is then

    T_RC = T_RS(t) @ inv(T_BS_groundtruth) @ T_BC

with `T_RS(t)` interpolated at the frame's timestamp between the two ground-truth rows
around it (positions linearly, rotations by spherical linear interpolation; a frame on a
row takes that row's pose). COLMAP's `cam_from_world` is `inv(T_RC)`. The world R
(Vicon's frame: z up) is taken as the pipeline's system frame as it is (the lidar is a
PLY, so the centroid is zero and world = system, docs/formats.md), so the metadata's
`x y z` are the camera centres `T_RC[:3, 3]` and its quaternion the rotation body -> NED of
`rdc.frames` (`ned_quat_from_cam_from_world`), with `location_valid` 1 and `indoor` 1.
Frames outside the ground truth's time span have no pose: they are left out of the
video and its metadata, with a warning (EuRoC's cameras start before the Vicon
estimate); a camera with no frame inside it is an error.

**The cameras.** EuRoC's `pinhole` camera with the `radial-tangential` distortion
`[k1, k2, p1, p2]` is COLMAP's `OPENCV`. Kalibr, which calibrated them, puts the centre of
the top-left pixel at (0, 0), COLMAP at (0.5, 0.5): the principal point moves by half a
pixel (`cx = cu + 0.5`, `cy = cv + 0.5`). Another distortion model is refused. The
camera is also written as the video's `<stem>_calibration.txt`, so that the
photogrammetry holds it as the calibration it is, instead of refining it as a telemetry
prior (a model of videos alone then drifts: fy 3 % off on the synthetic orbit).

**The cloud.** `pointcloud0/data.ply` is in the scan's frame; `pointcloud0/sensor.yaml`'s
`T_WR` places it in the world. The cloud is written placed (`T_WR` applied), so that the
pipeline, which takes a PLY to be in its world frame (docs/formats.md, "Lidar inputs"),
reads it as it is; the PLY's header says so. The first sequence of a room that has a
scan gives it.

**The videos** are the frames in time order at the camera's frame rate (the median
interval of its timestamps), H.264 (yuv420p, crf 18) written with PyAV, or with the
ffmpeg executable when one is given. Every file is written atomically; the input is
never written.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pycolmap
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from rdc.errors import RdcError
from rdc.external import run_program
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.colmap_model import ModelFormat, write_model
from rdc.formats.database import CameraRow
from rdc.formats.euroc import (
    DATA_CSV,
    GROUND_TRUTH,
    POINT_CLOUD,
    RADIAL_TANGENTIAL,
    SENSOR_YAML,
    EurocCamera,
    GroundTruth,
    read_body_from_sensor,
    read_camera_csv,
    read_camera_yaml,
    read_ground_truth,
    read_world_from_cloud,
)
from rdc.formats.meshlab import transform_cloud
from rdc.frames import matrix_to_quat_wxyz, ned_quat_from_cam_from_world
from rdc.fsutil import atomic_path, write_text_atomic
from rdc.media.metadata import metadata_csv_for, write_metadata
from rdc.media.model import build_model
from rdc.media.telemetry.sources import calibration_for

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

ROOMS = ("V1", "V2")
"""The Vicon rooms, whose sequences are `<room>_<NN>_<difficulty>`."""
CRF = 18
"""libx264's constant rate factor of the videos (visually lossless)."""
CAMERA_MODEL = "OPENCV"
PIXEL_CENTRE_SHIFT = 0.5
"""Kalibr's pixel centres are at integers, COLMAP's at half-integers."""
CLOUD_NAME = "data.ply"
MODEL_FOLDER = "colmap_from_GT"

_CAMERA_FOLDER = re.compile(r"cam\d+")


@dataclass(frozen=True)
class ConvertedVideo:
    """One camera of one sequence, as a video of the pipeline's input.

    Attributes:
        video, metadata: the MP4 and its `<stem>_metadata.csv`.
        calibration: its `<stem>_calibration.txt`, the camera's calibration.
        frames: how many frames the video holds.
        framerate: its frame rate.
        left_out: frames outside the ground truth's time span, not in the video.
    """

    video: Path
    metadata: Path
    calibration: Path
    frames: int
    framerate: Fraction
    left_out: int


@dataclass(frozen=True)
class ConvertedRoom:
    """A room's input folder (`folder`), its videos, its model and its cloud (None: none)."""

    name: str
    folder: Path
    videos: tuple[ConvertedVideo, ...]
    model: Path
    cloud: Path | None


def find_sequences(root: Path, room: str) -> list[Path]:
    """The sequences of `room` under `root` (`<room>_*` folders holding `mav0/`), by name."""
    return sorted(p for p in root.glob(f"{room}_*") if p.is_dir() and (p / "mav0").is_dir())


def camera_folders(sequence: Path) -> list[Path]:
    """The `cam<N>` folders of a sequence's `mav0/`, by number."""
    mav = sequence / "mav0"
    found = [p for p in mav.iterdir() if p.is_dir() and _CAMERA_FOLDER.fullmatch(p.name)]
    return sorted(found, key=lambda p: int(p.name[3:]))


def video_stem(sequence: str, camera: str) -> str:
    """The stem of a camera's video: `<sequence>_<cam>` (`V1_01_easy_cam0`)."""
    return f"{sequence}_{camera}"


def colmap_camera(camera: EurocCamera, path: Path) -> CameraRow:
    """EuRoC's pinhole radial-tangential camera as COLMAP's OPENCV (see the module docstring)."""
    if camera.distortion_model != RADIAL_TANGENTIAL:
        raise RdcError(
            f"distortion_model is {camera.distortion_model!r}: only {RADIAL_TANGENTIAL!r} "
            "(k1, k2, p1, p2; COLMAP's OPENCV) is converted",
            path=path,
            fix="give a camera calibrated with the radial-tangential model, as EuRoC's are",
        )
    if camera.camera_model != "pinhole":
        raise RdcError(
            f"camera_model is {camera.camera_model!r}: only 'pinhole' is converted",
            path=path,
            fix="give a pinhole camera, as EuRoC's are",
        )
    if len(camera.distortion) != 4:
        raise RdcError(
            f"{len(camera.distortion)} distortion coefficients, radial-tangential has 4 "
            "(k1, k2, p1, p2)",
            path=path,
            fix="give distortion_coefficients: [k1, k2, p1, p2]",
        )
    fu, fv, cu, cv = camera.intrinsics
    params = (fu, fv, cu + PIXEL_CENTRE_SHIFT, cv + PIXEL_CENTRE_SHIFT, *camera.distortion)
    return CameraRow(CAMERA_MODEL, camera.width, camera.height, tuple(float(p) for p in params))


def interpolate_poses(truth: GroundTruth, times_ns: NDArray[np.int64]) -> tuple[F64, F64]:
    """`T_RS` at `times_ns` (within the truth's span): rotations (N, 3, 3) and positions (N, 3).

    Positions are interpolated linearly, rotations by Slerp, on times relative to the
    first row (nanoseconds as float64 are exact over 104 days, not from 1970)."""
    origin = truth.timestamps_ns[0]
    knots = (truth.timestamps_ns - origin).astype(np.float64)
    at = (np.asarray(times_ns, dtype=np.int64) - origin).astype(np.float64)
    rotations = Rotation.from_quat(truth.quaternions_wxyz, scalar_first=True)
    if len(knots) == 1:
        return np.repeat(rotations.as_matrix(), len(at), axis=0), np.repeat(
            truth.positions, len(at), axis=0
        )
    rotation = Slerp(knots, rotations)(at).as_matrix()
    position = np.column_stack([np.interp(at, knots, truth.positions[:, i]) for i in range(3)])
    return rotation, position


def world_from_camera(
    world_from_sensor_r: F64,
    world_from_sensor_t: F64,
    body_from_sensor: F64,
    body_from_camera: F64,
) -> F64:
    """`T_RC = T_RS @ inv(T_BS) @ T_BC`, (N, 4, 4), from the ground truth's `T_RS` (rotations
    and positions), its sensor's `T_BS` and the camera's `T_BC`."""
    n = len(world_from_sensor_r)
    world_from_sensor = np.tile(np.eye(4), (n, 1, 1))
    world_from_sensor[:, :3, :3] = world_from_sensor_r
    world_from_sensor[:, :3, 3] = world_from_sensor_t
    sensor_from_camera = np.linalg.inv(body_from_sensor) @ body_from_camera
    result: F64 = world_from_sensor @ sensor_from_camera
    return result


def frame_rate(timestamps_ns: NDArray[np.int64]) -> Fraction:
    """The frame rate of a camera: one over the median interval, as a fraction of
    denominator at most 1001 (29.97 is 30000/1001)."""
    if len(timestamps_ns) < 2:
        return Fraction(20)  # EuRoC's cameras' rate
    interval_s = float(np.median(np.diff(timestamps_ns))) * 1e-9
    return Fraction(1.0 / interval_s).limit_denominator(1001)


def _read_frame(path: Path, camera: EurocCamera, yaml_path: Path) -> NDArray[np.uint8]:
    if not path.is_file():
        raise RdcError(
            "no such frame (listed in data.csv)", path=path, fix="give the sequence complete"
        )
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise RdcError("not a readable image", path=path, fix="give the sequence complete")
    if image.dtype == np.uint16:  # 16-bit frames: their 8 high bits
        image = (np.asarray(image, dtype=np.uint16) >> 8).astype(np.uint8)
    if image.shape[:2] != (camera.height, camera.width):
        raise RdcError(
            f"the frame is {image.shape[1]}x{image.shape[0]}, the camera's resolution "
            f"{camera.width}x{camera.height} ({yaml_path})",
            path=path,
            fix="give the frames of that camera, or its own sensor.yaml",
        )
    return np.asarray(image, dtype=np.uint8)


def write_video_pyav(
    path: Path, frames: Sequence[Path], rate: Fraction, read: Callable[[Path], NDArray[np.uint8]]
) -> None:
    """Encode the frames (grayscale or BGR, even size) as H.264 into `path` atomically."""
    import av

    with atomic_path(path) as tmp:
        with av.open(str(tmp), mode="w", format="mp4") as container:
            stream = container.add_stream("libx264", rate=rate)
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": str(CRF)}
            for index, frame_path in enumerate(frames):
                image = read(frame_path)
                if index == 0:
                    stream.width, stream.height = image.shape[1], image.shape[0]
                kind = "gray" if image.ndim == 2 else "bgr24"
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format=kind)
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)


def write_video_ffmpeg(ffmpeg: Path, path: Path, frames: Sequence[Path], rate: Fraction) -> None:
    """Encode the frames with the ffmpeg executable (links to them, numbered, in a scratch
    folder beside `path`), atomically."""
    with (
        tempfile.TemporaryDirectory(prefix=".rdc_euroc_", dir=path.parent) as scratch,
        atomic_path(path) as tmp,
    ):
        for index, frame in enumerate(frames):
            os.symlink(frame.resolve(), Path(scratch) / f"{index:06d}{frame.suffix}")
        pattern = os.path.join(scratch, f"%06d{frames[0].suffix}")
        rate_text = f"{rate.numerator}/{rate.denominator}"
        args: list[str | os.PathLike[str]] = [
            ffmpeg,
            "-nostdin",
            "-hide_banner",
            "-loglevel",
            "error",
            "-y",
        ]
        args += ["-framerate", rate_text, "-i", pattern, "-c:v", "libx264", "-pix_fmt", "yuv420p"]
        args += ["-crf", str(CRF), "-f", "mp4", tmp]
        run_program(
            args,
            fix="give --ffmpeg the path to an ffmpeg executable with libx264, or leave it out",
        )


@dataclass
class _Images:
    """The model's cameras and images, gathered over a room's sequences."""

    cameras: dict[int, CameraRow]
    names: list[str]
    camera_ids: list[int]
    cam_from_world: list[F64]

    def add(self, camera: CameraRow, names: Sequence[str], world_from_cam: F64) -> None:
        camera_id = len(self.cameras) + 1
        self.cameras[camera_id] = camera
        self.names += list(names)
        self.camera_ids += [camera_id] * len(names)
        self.cam_from_world += list(np.linalg.inv(world_from_cam))

    def model(self) -> pycolmap.Reconstruction:
        cam_from_world = np.asarray(self.cam_from_world).reshape(-1, 4, 4)
        return build_model(
            self.cameras,
            np.arange(1, len(self.names) + 1),
            self.names,
            self.camera_ids,
            matrix_to_quat_wxyz(cam_from_world[:, :3, :3]),
            cam_from_world[:, :3, 3],
        )


def convert_camera(
    sequence: Path,
    camera_folder: Path,
    truth: GroundTruth,
    body_from_truth: F64,
    videos_folder: Path,
    images: _Images,
    *,
    ffmpeg: Path | None = None,
) -> ConvertedVideo:
    """One camera of a sequence: its video and metadata CSV, its frames added to `images`."""
    yaml_path = camera_folder / SENSOR_YAML
    csv_path = camera_folder / DATA_CSV
    camera = read_camera_yaml(yaml_path)
    row = colmap_camera(camera, yaml_path)
    frames = read_camera_csv(csv_path)
    first, last = truth.timestamps_ns[0], truth.timestamps_ns[-1]
    inside = (frames.timestamps_ns >= first) & (frames.timestamps_ns <= last)
    left_out = int((~inside).sum())
    if not inside.any():
        raise RdcError(
            f"none of its {len(inside)} frames ({frames.timestamps_ns[0]} to "
            f"{frames.timestamps_ns[-1]} ns) is within the ground truth's time span "
            f"({first} to {last} ns, {sequence / 'mav0' / GROUND_TRUTH / DATA_CSV})",
            path=csv_path,
            fix="give the camera and the ground truth of the same sequence",
        )
    if left_out:
        logger.warning(
            "%s: %d of %d frames are outside the ground truth's time span (%d to %d ns) and "
            "are left out of the video",
            csv_path,
            left_out,
            len(inside),
            first,
            last,
        )
    stamps = frames.timestamps_ns[inside]
    names = [n for n, keep in zip(frames.filenames, inside, strict=True) if keep]
    rotation, position = interpolate_poses(truth, stamps)
    world_from_cam = world_from_camera(rotation, position, body_from_truth, camera.body_from_camera)
    video = videos_folder / f"{video_stem(sequence.name, camera_folder.name)}.mp4"
    rate = frame_rate(stamps)
    paths = [camera_folder / "data" / n for n in names]
    logger.info("%s: %d frames at %.3f fps -> %s", camera_folder, len(paths), float(rate), video)

    def read(path: Path) -> NDArray[np.uint8]:
        return _read_frame(path, camera, yaml_path)

    if ffmpeg is None:
        write_video_pyav(video, paths, rate, read)
    else:
        for path in paths:  # the same checks as PyAV's path makes
            read(path)
        write_video_ffmpeg(ffmpeg, video, paths, rate)
    write_calibration(calibration_for(video), row, yaml_path.relative_to(sequence.parent))
    metadata = metadata_csv_for(video)
    table = metadata_table(stamps, row, world_from_cam)
    table["timestamp_ns"] = stamps
    table["source_image"] = [f"{sequence.name}/mav0/{camera_folder.name}/data/{n}" for n in names]
    with atomic_path(metadata) as tmp:
        write_metadata(table, tmp)
    images.add(row, list(table["source_image"]), world_from_cam)
    return ConvertedVideo(video, metadata, calibration_for(video), len(paths), rate, left_out)


def write_calibration(path: Path, camera: CameraRow, source: Path) -> None:
    """The video's `<stem>_calibration.txt` (docs/formats.md, "Input folder"): one line of
    COLMAP's `cameras.txt`, which the photogrammetry holds as a calibration."""
    params = " ".join(repr(float(p)) for p in camera.params)
    text = (
        f"# {source} (Kalibr), in COLMAP's convention: convert_euroc.py\n"
        f"{camera.model} {camera.width} {camera.height} {params}\n"
    )
    write_text_atomic(path, text)


def metadata_table(
    stamps_ns: NDArray[np.int64], camera: CameraRow, world_from_cam: F64
) -> pd.DataFrame:
    """The metadata CSV's rows (docs/formats.md, 'Video metadata CSV') of frames at
    `stamps_ns` with poses `T_RC` (N, 4, 4), the world R taken as the system frame."""
    n = len(stamps_ns)
    cam_from_world_r = np.swapaxes(world_from_cam[:, :3, :3], 1, 2)
    quaternion = ned_quat_from_cam_from_world(cam_from_world_r)
    table = pd.DataFrame({"frame": np.arange(1, n + 1)})
    table["time"] = (np.asarray(stamps_ns, dtype=np.int64) + 500) // 1000
    table["camera_model"] = camera.model
    table["camera_params"] = [camera.params] * n
    for i, axis in enumerate("xyz"):
        table[axis] = world_from_cam[:, i, 3]
    for i, part in enumerate("wxyz"):
        table[f"frame_quat_{part}"] = quaternion[:, i]
    table["location_valid"] = True
    table["indoor"] = True
    return table


def convert_cloud(sequence: Path, lidar_folder: Path) -> Path | None:
    """The sequence's `pointcloud0` placed by its `T_WR` into `lidar_folder/data.ply`; None
    when the sequence has no scan."""
    folder = sequence / "mav0" / POINT_CLOUD
    source = folder / CLOUD_NAME
    if not source.is_file():
        return None
    world_from_cloud = read_world_from_cloud(folder / SENSOR_YAML)
    cloud = read_ply(source)
    placed = transform_cloud(cloud, world_from_cloud)
    output = lidar_folder / CLOUD_NAME
    comment = f"rdc convert_euroc: {sequence.name}/mav0/{POINT_CLOUD}/{CLOUD_NAME} placed by T_WR"
    write_ply(output, placed, comments=[comment])
    logger.info("%s: %d points -> %s", source, len(placed), output)
    return output


def add_cloud_points(model: pycolmap.Reconstruction, cloud: PointCloud) -> None:
    """The cloud's points as the model's 3D points (no track), grey from the intensity
    (or the cloud's colours)."""
    if cloud.colors is not None:
        colors = cloud.colors
        if colors.dtype == np.uint16:
            colors = (colors >> 8).astype(np.uint8)
    elif cloud.intensity is not None:
        level = cloud.intensity.astype(np.float64)
        top = float(level.max()) if len(level) else 1.0
        gray = np.clip(level / (top if top > 0 else 1.0) * 255.0, 0, 255).astype(np.uint8)
        colors = np.repeat(gray[:, None], 3, axis=1)
    else:
        colors = np.full((len(cloud), 3), 128, dtype=np.uint8)
    xyz = cloud.xyz.astype(np.float64)
    for point, color in zip(xyz, np.asarray(colors, dtype=np.uint8), strict=True):
        model.add_point3D(point, pycolmap.Track(), color)


def convert_room(
    root: Path,
    output_dir: Path,
    room: str,
    sequences: Sequence[Path],
    *,
    colmap_format: ModelFormat = "txt",
    pointcloud_to_colmap: bool = False,
    ffmpeg: Path | None = None,
) -> ConvertedRoom:
    """One room's sequences into `output_dir/<room>` (see the module docstring)."""
    folder = output_dir / room
    lidar, videos = folder / "Lidar", folder / "Videos"
    for sub in (lidar, videos, folder / "Pictures"):
        sub.mkdir(parents=True, exist_ok=True)
    images = _Images({}, [], [], [])
    converted: list[ConvertedVideo] = []
    cloud_path: Path | None = None
    for sequence in sequences:
        logger.info("converting %s", sequence)
        if cloud_path is None:
            cloud_path = convert_cloud(sequence, lidar)
        truth_folder = sequence / "mav0" / GROUND_TRUTH
        body_from_truth = read_body_from_sensor(truth_folder / SENSOR_YAML)
        truth = read_ground_truth(truth_folder / DATA_CSV)
        cameras = camera_folders(sequence)
        if not cameras:
            raise RdcError(
                "no camera folder (cam0, cam1, ...)",
                path=sequence / "mav0",
                fix="give the sequence as EuRoC publishes it",
            )
        for camera in cameras:
            converted.append(
                convert_camera(
                    sequence, camera, truth, body_from_truth, videos, images, ffmpeg=ffmpeg
                )
            )
    if cloud_path is None:
        logger.warning(
            "%s: no sequence of %s has a scan (mav0/%s/%s): the Lidar folder is empty",
            root,
            room,
            POINT_CLOUD,
            CLOUD_NAME,
        )
    model = images.model()
    if pointcloud_to_colmap and cloud_path is not None:
        add_cloud_points(model, read_ply(cloud_path))
    model_folder = write_model(model, folder / MODEL_FOLDER, colmap_format)
    logger.info("%s: %d images, %d points", model_folder, model.num_images(), model.num_points3D())
    return ConvertedRoom(room, folder, tuple(converted), model_folder, cloud_path)


def convert_euroc(
    root: Path | str,
    output_dir: Path | str,
    *,
    colmap_format: ModelFormat = "txt",
    pointcloud_to_colmap: bool = False,
    ffmpeg: Path | None = None,
) -> list[ConvertedRoom]:
    """Every room of `root` (`V1`, `V2`: those with sequences) into `output_dir`."""
    root, output_dir = Path(root), Path(output_dir)
    found = {room: find_sequences(root, room) for room in ROOMS}
    if not any(found.values()):
        raise RdcError(
            f"no EuRoC sequence here (folders {', '.join(f'{r}_*' for r in ROOMS)} holding mav0/)",
            path=root,
            fix="give --root the folder where the sequences (V1_01_easy, ...) were unpacked",
        )
    return [
        convert_room(
            root,
            output_dir,
            room,
            sequences,
            colmap_format=colmap_format,
            pointcloud_to_colmap=pointcloud_to_colmap,
            ffmpeg=ffmpeg,
        )
        for room, sequences in found.items()
        if sequences
    ]
