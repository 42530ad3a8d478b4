"""H.264 videos (PyAV) and their metadata CSV as docs/formats.md defines it.

The metadata simulates a drone's log: a GPS position with a slowly drifting bias
plus white noise, and an attitude quaternion (body -> NED) with about a degree
of error, one row per frame in decode order.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from rdc.frames import ned_quat_from_cam_from_world
from rdc.synthetic.cameras import SyntheticCamera
from rdc.synthetic.trajectories import smooth_signal

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

METADATA_COLUMNS = [
    "frame",
    "time",
    "camera_model",
    "camera_params",
    "x",
    "y",
    "z",
    "frame_quat_w",
    "frame_quat_x",
    "frame_quat_y",
    "frame_quat_z",
    "location_valid",
    "indoor",
]


class SceneVideoWriter:
    """Encode RGB frames to an H.264 mp4 (yuv420p, constant frame rate)."""

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int):
        self.path = path
        self._container = av.open(str(path), mode="w", format="mp4")
        stream = self._container.add_stream("libx264", rate=Fraction(fps, 1))
        stream.width = width
        stream.height = height
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, fps)
        # Same bytes on every run and machine: x264's macroblock-tree rate control
        # is not reproducible (it is off), and the thread count is fixed.
        stream.options = {"crf": str(crf), "preset": "medium", "x264-params": "mbtree=0"}
        stream.codec_context.thread_count = 2
        self._stream = stream
        self._time_base = Fraction(1, fps)
        self.frames = 0

    def write(self, rgb: NDArray[np.uint8]) -> None:
        """Append one (H, W, 3) frame."""
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        frame.time_base = self._time_base
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()


def count_decoded_frames(path: Path) -> int:
    """How many frames a decoder returns for the video at `path`."""
    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


def metadata_rows(
    camera: SyntheticCamera,
    cam_from_world: F64,
    centres_system: F64,
    fps: int,
    gps_noise_m: float,
    orientation_noise_deg: float,
    rng: np.random.Generator,
) -> list[dict[str, object]]:
    """Rows of `<stem>_metadata.csv`: noisy GPS (system coordinates) and attitude per frame.

    GPS: a slowly drifting bias of about `gps_noise_m` per axis plus white noise
    of a third of it. Attitude: a slow and a white rotation error, about
    `orientation_noise_deg` RMS in all.

    `cam_from_world` (N, 3, 3) are the true rotations (world axes = system axes)
    and `centres_system` (N, 3) the true camera centres in system coordinates.
    """
    n = len(centres_system)
    times_s = np.arange(n) / fps
    bias = smooth_signal(rng, times_s + rng.uniform(0, 100), gps_noise_m, (25.0, 80.0), 3)
    white = rng.normal(0.0, 0.35 * gps_noise_m, size=(n, 3))
    xyz = centres_system + bias + white
    # per axis sigma / sqrt(3): the rotation error's RMS angle is about `orientation_noise_deg`
    per_axis = orientation_noise_deg / np.sqrt(3.0)
    slow = smooth_signal(rng, times_s, 0.9 * per_axis, (4.0, 15.0), 3)
    fast = rng.normal(0.0, 0.4 * per_axis, size=(n, 3))
    noise = Rotation.from_rotvec(np.radians(slow + fast)).as_matrix()
    # The noise is a rotation of the body frame: R_ned_from_body_noisy = R_ned_from_body @ noise.
    q_true = ned_quat_from_cam_from_world(cam_from_world)
    ned_from_body = Rotation.from_quat(q_true, scalar_first=True).as_matrix() @ noise
    q = Rotation.from_matrix(ned_from_body).as_quat(canonical=True, scalar_first=True)
    params = "(" + ", ".join(repr(float(p)) for p in camera.params) + ")"
    rows = []
    for i in range(n):
        rows.append(
            {
                "frame": i + 1,
                "time": round(times_s[i] * 1e6),
                "camera_model": camera.model,
                "camera_params": params,
                "x": repr(float(xyz[i, 0])),
                "y": repr(float(xyz[i, 1])),
                "z": repr(float(xyz[i, 2])),
                "frame_quat_w": repr(float(q[i, 0])),
                "frame_quat_x": repr(float(q[i, 1])),
                "frame_quat_y": repr(float(q[i, 2])),
                "frame_quat_z": repr(float(q[i, 3])),
                "location_valid": 1,
                "indoor": 0,
            }
        )
    return rows


def write_metadata(path: Path, rows: Iterable[dict[str, object]]) -> None:
    """Write the metadata CSV (header + one row per frame)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=METADATA_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
