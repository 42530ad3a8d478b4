"""A synthetic scene written as EuRoC MAV sequences, the input of `convert_euroc.py`.

`write_euroc(scene_dir, root)` films each video of a generated scene (`rdc.synthetic`) as
the camera `cam0` of one EuRoC sequence `<room>_<NN>_synthetic` (`rdc.formats.euroc`):

- `cam0/data/<timestamp>.png`: the video's decoded frames, 8-bit grayscale (their luma);
  `data.csv`; `sensor.yaml` with the truth's intrinsics (the principal point moved to
  Kalibr's convention, half a pixel less than COLMAP's), no distortion (radial-tangential
  zeros) and the body-from-camera transform `CAMERA_T_BS`, EuRoC's own cam0 calibration;
- `state_groundtruth_estimate0/data.csv`: the pose of the ground truth's sensor S in the
  world, `T_RS = T_RC @ inv(T_BC) @ T_BS` with the truth's `T_RC` and the sensor's
  `T_BS = TRUTH_T_BS` (not the identity, so that the converter's chain is tested),
  `GROUND_TRUTH_RATE` rows per frame as EuRoC's 200 Hz estimate against 20 Hz cameras.
  The frames fall on rows (EuRoC's clocks are synchronised so); the rows between two
  frames are the poses interpolated between theirs (positions linearly, rotations by
  Slerp), the velocities the positions' finite differences, the biases zero;
- `pointcloud0/data.ply` (the first sequence only): the scene's first lidar scan, in the
  world frame, expressed in a scanner frame placed by `T_WR = WORLD_FROM_CLOUD` of its
  `sensor.yaml`; x, y, z (float32) and the intensity.

The world R is the truth's world frame (system minus centroid), so what `convert_euroc.py`
makes of these folders is directly comparable with the truth: the poses of
`colmap_from_GT`, the metadata's positions, the lidar. Timestamps start at `ORIGIN_NS`
(a date of 2014, as EuRoC's), frame `i` (0-based) at `round(i * 1e9 / fps)` ns after it.

`write_converted_truth(scene_dir, sequences, out)` writes the truth of the videos
`convert_euroc.py` makes (`<sequence>_cam0`): a truth folder (`rdc.synthetic.truth`) with
those stems, the same frames' poses and links to their depth files, which
`rdc.synthetic.evaluate` scores a dataset made from the converted input against.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_las, write_ply
from rdc.formats.euroc import (
    DATA_CSV,
    GROUND_TRUTH,
    POINT_CLOUD,
    RADIAL_TANGENTIAL,
    SENSOR_YAML,
    EurocCamera,
    GroundTruth,
    write_body_from_sensor,
    write_camera_csv,
    write_camera_yaml,
    write_ground_truth,
    write_world_from_cloud,
)
from rdc.formats.meshlab import transform_cloud
from rdc.frames import camera_centre, matrix_to_quat_wxyz
from rdc.fsutil import atomic_path
from rdc.media.euroc import PIXEL_CENTRE_SHIFT, video_stem
from rdc.synthetic.truth import (
    POSES_TXT,
    SCENE_JSON,
    SceneTruth,
    frame_stem,
    load_truth,
    write_poses,
)

F64 = NDArray[np.float64]

ORIGIN_NS = 1_403_715_273_262_142_976
"""The first frame's timestamp (ns), of EuRoC's V1_01_easy."""
GROUND_TRUTH_RATE = 4
"""Ground-truth rows per frame interval."""
CAMERA = "cam0"


def _rigid(rotvec_deg: Sequence[float], translation: Sequence[float]) -> F64:
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    matrix[:3, 3] = translation
    return matrix


CAMERA_T_BS: F64 = np.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""EuRoC's cam0 `T_BS` (body from camera), made exactly rigid below."""
CAMERA_T_BS[:3, :3] = Rotation.from_matrix(CAMERA_T_BS[:3, :3]).as_matrix()
TRUTH_T_BS: F64 = _rigid((4.0, -7.0, 12.0), (0.05, -0.03, 0.11))
"""The ground truth's sensor on the body (EuRoC's is the identity: here it is not)."""
WORLD_FROM_CLOUD: F64 = _rigid((1.5, -2.0, 33.0), (4.0, -2.5, 0.8))
"""`T_WR` of the scan: the world from the scanner's frame."""


@dataclass(frozen=True)
class EurocSequence:
    """A written sequence: its folder's name, the truth video it films, its frames (the
    video's first `frames`) and the stem `convert_euroc.py` gives its video."""

    name: str
    video: str
    frames: int

    @property
    def converted_stem(self) -> str:
        return video_stem(self.name, CAMERA)


def euroc_camera(
    model: str, params: Sequence[float], width: int, height: int, rate: float
) -> EurocCamera:
    """A truth camera (PINHOLE, or OPENCV) as EuRoC's `sensor.yaml` says it."""
    if model == "PINHOLE":
        fx, fy, cx, cy = params
        distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    elif model == "OPENCV":
        fx, fy, cx, cy, *rest = params
        distortion = tuple(float(v) for v in rest)
    else:
        raise RdcError(f"a {model} camera has no EuRoC radial-tangential equivalent")
    return EurocCamera(
        body_from_camera=CAMERA_T_BS,
        width=width,
        height=height,
        intrinsics=(fx, fy, cx - PIXEL_CENTRE_SHIFT, cy - PIXEL_CENTRE_SHIFT),
        distortion_model=RADIAL_TANGENTIAL,
        distortion=distortion,
        rate_hz=rate,
    )


def _gray_frames(video: Path, count: int) -> list[NDArray[np.uint8]]:
    frames = []
    with av.open(str(video)) as container:
        for frame in container.decode(video=0):
            frames.append(np.asarray(frame.to_ndarray(format="gray"), dtype=np.uint8))
            if len(frames) == count:
                break
    if len(frames) < count:
        raise RdcError(f"the video has {len(frames)} frames, {count} were asked for", path=video)
    return frames


def ground_truth_rows(
    world_from_cam: F64, frame_ns: NDArray[np.int64], rate: int
) -> tuple[GroundTruth, F64]:
    """The ground truth's rows (`rate` per frame interval) and velocities from the cameras'
    true poses `T_RC` (N, 4, 4) at `frame_ns`."""
    world_from_sensor = world_from_cam @ np.linalg.inv(CAMERA_T_BS) @ TRUTH_T_BS
    n = len(frame_ns)
    offsets = frame_ns - frame_ns[0]
    if n == 1:
        stamps = frame_ns.copy()
        rotation = world_from_sensor[:, :3, :3]
        position = world_from_sensor[:, :3, 3]
    else:
        steps = np.arange((n - 1) * rate + 1)
        index, part = np.divmod(steps, rate)
        index = np.minimum(index, n - 2)
        part = np.where(steps == (n - 1) * rate, rate, part)
        span = offsets[index + 1] - offsets[index]
        stamps = frame_ns[0] + offsets[index] + np.round(span * part / rate).astype(np.int64)
        stamps[::rate] = frame_ns  # the frames' rows are the frames' times and poses
        knots = offsets.astype(np.float64)
        at = (stamps - frame_ns[0]).astype(np.float64)
        rotation = Slerp(knots, Rotation.from_matrix(world_from_sensor[:, :3, :3]))(at).as_matrix()
        position = np.column_stack(
            [np.interp(at, knots, world_from_sensor[:, i, 3]) for i in range(3)]
        )
        rotation[::rate] = world_from_sensor[:, :3, :3]
        position[::rate] = world_from_sensor[:, :3, 3]
    seconds = (stamps - stamps[0]).astype(np.float64) * 1e-9
    velocity = np.gradient(position, seconds, axis=0) if len(stamps) > 1 else np.zeros((1, 3))
    truth = GroundTruth(
        timestamps_ns=stamps, positions=position, quaternions_wxyz=matrix_to_quat_wxyz(rotation)
    )
    return truth, velocity


def write_scan(las: Path, centroid: F64, folder: Path) -> Path:
    """The scan `las` (system coordinates) in the scanner's frame (`WORLD_FROM_CLOUD`) as
    `folder/data.ply`, with its `sensor.yaml`."""
    source = read_las(las).to_cloud()
    world = PointCloud(xyz=source.xyz.astype(np.float64) - centroid, intensity=source.intensity)
    scanner = transform_cloud(world, np.linalg.inv(WORLD_FROM_CLOUD))
    write_ply(folder / "data.ply", scanner, comments=["rdc synthetic scan, scanner frame"])
    write_world_from_cloud(folder / SENSOR_YAML, WORLD_FROM_CLOUD, "synthetic lidar scan")
    return folder / "data.ply"


def _write_sequence(
    scene_dir: Path, truth: SceneTruth, sequence: EurocSequence, folder: Path, scan: bool
) -> None:
    """One sequence's `mav0/` into `folder` (see the module docstring)."""
    info = truth.scene["videos"][sequence.video]
    video = truth.video(sequence.video)
    count, fps = sequence.frames, float(info["fps"])
    frame_ns = ORIGIN_NS + np.round(np.arange(count) * 1e9 / fps).astype(np.int64)
    r, t = video.cam_from_world_r[:count], video.cam_from_world_t[:count]
    world_from_cam = np.tile(np.eye(4), (count, 1, 1))
    world_from_cam[:, :3, :3] = np.swapaxes(r, 1, 2)
    world_from_cam[:, :3, 3] = camera_centre(r, t)
    mav = folder / "mav0"
    camera_folder = mav / CAMERA
    (camera_folder / "data").mkdir(parents=True)
    names = [f"{int(ts)}.png" for ts in frame_ns]
    frames = _gray_frames(scene_dir / "Input" / info["path"], count)
    for name, gray in zip(names, frames, strict=True):
        cv2.imwrite(str(camera_folder / "data" / name), gray)
    write_camera_csv(camera_folder / DATA_CSV, [int(ts) for ts in frame_ns], names)
    camera = euroc_camera(
        info["camera_model"], info["camera_params"], info["width"], info["height"], fps
    )
    write_camera_yaml(camera_folder / SENSOR_YAML, camera, f"synthetic {sequence.video}")
    rows, velocity = ground_truth_rows(world_from_cam, frame_ns, GROUND_TRUTH_RATE)
    (mav / GROUND_TRUTH).mkdir()
    write_ground_truth(mav / GROUND_TRUTH / DATA_CSV, rows, velocity)
    write_body_from_sensor(mav / GROUND_TRUTH / SENSOR_YAML, TRUTH_T_BS, "synthetic truth")
    if scan:
        (mav / POINT_CLOUD).mkdir()
        las = scene_dir / "Input" / truth.scene["lidar"][0]["path"]
        write_scan(las, truth.centroid, mav / POINT_CLOUD)


def write_euroc(
    scene_dir: Path | str,
    root: Path | str,
    *,
    room: str = "V1",
    videos: Sequence[str] | None = None,
    max_frames: int | None = None,
) -> list[EurocSequence]:
    """The scene's videos with depth (or `videos`), their first `max_frames` frames (all by
    default), as the sequences `<room>_01_synthetic`, ... under `root` (see the module
    docstring). Each sequence folder is written whole or not at all."""
    scene_dir, root = Path(scene_dir), Path(root)
    truth = load_truth(scene_dir / "truth")
    chosen = truth.scene["videos"]
    stems = list(videos) if videos is not None else [
        s for s in truth.video_stems if chosen[s]["depth"] and not chosen[s]["no_groundtruth"]
    ]  # fmt: skip
    written = []
    for k, stem in enumerate(stems):
        frames = len(truth.video(stem).frames)
        count = frames if max_frames is None else min(max_frames, frames)
        sequence = EurocSequence(f"{room}_{k + 1:02d}_synthetic", stem, count)
        with atomic_path(root / sequence.name) as tmp:
            _write_sequence(scene_dir, truth, sequence, tmp, scan=k == 0)
        written.append(sequence)
    return written


def write_converted_truth(
    scene_dir: Path | str, sequences: Sequence[EurocSequence], out: Path | str
) -> Path:
    """The truth of the videos `convert_euroc.py` makes of `sequences`, at `out` (a truth
    folder: `scene.json`, per video its poses and links to the scene's depth files)."""
    truth = load_truth(Path(scene_dir) / "truth")
    out = Path(out)
    scene = dict(truth.scene)
    videos = {}
    with atomic_path(out) as tmp:
        tmp.mkdir()
        for sequence in sequences:
            source = truth.video(sequence.video)
            stem = sequence.converted_stem
            info = dict(truth.scene["videos"][sequence.video])
            info.update(path=f"Videos/{stem}.mp4", metadata=f"Videos/{stem}_metadata.csv")
            info["frames"] = sequence.frames
            videos[stem] = info
            folder = tmp / stem
            folder.mkdir()
            frames = source.frames[: sequence.frames]
            names = [str(f) for f in frames]
            r = source.cam_from_world_r[: sequence.frames]
            t = source.cam_from_world_t[: sequence.frames]
            write_poses(folder / POSES_TXT, names, r, t)
            for frame in frames:
                target = source.depth_path(frame).resolve()
                link = folder / f"{frame_stem(stem, frame)}.npy"
                try:
                    os.symlink(target, link)
                except OSError:
                    shutil.copyfile(target, link)
        scene["videos"] = videos
        (tmp / SCENE_JSON).write_text(json.dumps(scene, indent=2) + "\n")
    return out
