"""Telemetry as drones write it, for the synthetic videos (`--telemetry`).

From the noisy GPS positions and attitudes of `rdc.synthetic.videos.metadata_rows` (the
same values the metadata CSV holds), write one of:

- `parrot`: a Parrot metadata track in the MP4 itself (`rdc.synthetic.mp4_writer`): one v3
  record (`rdc.synthetic.parrot_writer.encode_v3`) per frame at the frame's presentation
  time, with the position as WGS84 latitude and longitude and the system z as altitude,
  the frame quaternion, the NED speed, the fields of view of the camera and a timestamp
  extension; the session's maker, model and field of view as `moov/meta` keys;
- `srt`: a DJI SRT sidecar of DJI's per-frame form (`FrameCnt`, `[latitude: ..]
  [longitude: ..] [rel_alt: .. abs_alt: ..]`, `[focal_len: ..]` as a 35 mm equivalent,
  no orientation), six decimals of a degree as DJI writes them; the focal length by the
  diagonal or the width convention and off by a chosen share (`SrtFocal`), as drones
  write it;
- `gopro`: a GoPro GPMF track in the MP4 itself (`rdc.synthetic.gpmf_writer`): the
  positions as a camera's `GPS5` samples at the frames' times, in payloads of one second
  (positions only, as a GoPro video gives them);
- `srt_1hz`: a DJI SRT sidecar of the 1 Hz one-line form of the Phantom 4 RTK (`GPS (lon,
  lat, satellites)`, `HOME (lon, lat, altitude m)`, `H` the height above it, `G.PRY` the
  gimbal's pitch, roll and yaw in tenths of a degree), one cue a second, no focal length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from rdc.media.telemetry.mp4 import read_movie
from rdc.media.telemetry.parrot import MIME_V3
from rdc.synthetic.cameras import SyntheticCamera
from rdc.synthetic.gpmf_writer import add_gpmf_track, gps5_payloads
from rdc.synthetic.mp4_writer import add_metadata_track
from rdc.synthetic.parrot_writer import encode_v3
from rdc.synthetic.pictures import system_to_wgs84

F64 = NDArray[np.float64]

KINDS = ("csv", "parrot", "gopro", "srt", "srt_1hz")
"""What a synthetic video's telemetry can be."""
MIXED_CYCLE = ("parrot", "srt_1hz", "srt", "csv")
"""`--telemetry mixed`: the videos with telemetry take these in turn."""
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
FULL_FRAME_WIDTH_MM = 36.0


def fields_of_view_deg(camera: SyntheticCamera) -> tuple[float, float]:
    """Horizontal and vertical fields of view of a PINHOLE camera, degrees."""
    fx, fy = camera.params[0], camera.params[1]
    return (
        math.degrees(2 * math.atan(camera.width / (2 * fx))),
        math.degrees(2 * math.atan(camera.height / (2 * fy))),
    )


def focal_35mm(camera: SyntheticCamera) -> float:
    """The 35 mm equivalent focal length (diagonal convention) of a camera, mm."""
    return camera.focal_px * FULL_FRAME_DIAGONAL_MM / math.hypot(camera.width, camera.height)


FOCAL_CONVENTIONS = ("diagonal", "width")
"""What a 35 mm equivalent is equivalent to: the frame's diagonal (43.27 mm, what rdc
assumes) or its width (36 mm, what some drones and video modes mean)."""


@dataclass(frozen=True)
class SrtFocal:
    """How a synthetic SRT writes `focal_len`: by `convention` (`FOCAL_CONVENTIONS`), then
    multiplied by `1 + error` (a telemetry focal length 5 % long: `error=0.05`)."""

    convention: str = "diagonal"
    error: float = 0.0

    def __post_init__(self) -> None:
        if self.convention not in FOCAL_CONVENTIONS:
            raise ValueError(f"{self.convention=} but expected one of {FOCAL_CONVENTIONS}")
        if not -0.5 < self.error < 1.0:
            raise ValueError(f"{self.error=} but expected a share in (-0.5, 1)")

    def focal_mm(self, camera: SyntheticCamera) -> float:
        """The `focal_len` written for `camera`, mm."""
        if self.convention == "width":
            exact = camera.focal_px * FULL_FRAME_WIDTH_MM / camera.width
        else:
            exact = focal_35mm(camera)
        return exact * (1.0 + self.error)

    def to_json(self) -> dict[str, object]:
        return {"convention": self.convention, "error": self.error}


EXACT_SRT_FOCAL = SrtFocal()
"""A `focal_len` by rdc's own (diagonal) convention and exact: the default."""


def frame_times_s(video: Path) -> F64:
    """The presentation time of every frame of `video` on its movie timeline, sorted."""
    movie = read_movie(video)
    track = next(t for t in movie.tracks if t.handler == "vide")
    return np.sort(track.presentation_s())


def _speed_ned(xyz_system: F64, times_s: F64) -> F64:
    """Finite-difference speed (north, east, down) of system positions (east, north, up)."""
    if len(xyz_system) < 2:
        return np.zeros((len(xyz_system), 3))
    enu = np.gradient(xyz_system, times_s, axis=0)
    return np.column_stack([enu[:, 1], enu[:, 0], -enu[:, 2]])


def write_parrot_track(
    video: Path,
    camera: SyntheticCamera,
    xyz_system: F64,
    quats_wxyz: F64,
    true_xyz_system: F64,
    times_s: F64 | None = None,
) -> None:
    """Add a Parrot v3 metadata track to `video`: one record per frame, at the frames'
    presentation times (or at `times_s`, movie timeline, seconds)."""
    times = frame_times_s(video) if times_s is None else np.asarray(times_s, dtype=np.float64)
    if len(times) != len(xyz_system):
        raise RuntimeError(f"{video}: {len(times)} frames but {len(xyz_system)} positions")
    lon_lat_alt = system_to_wgs84(xyz_system)
    speed = _speed_ned(true_xyz_system, times - times[0])
    hfov, vfov = fields_of_view_deg(camera)
    samples = [
        encode_v3(
            latitude=float(lon_lat_alt[i, 1]),
            longitude=float(lon_lat_alt[i, 0]),
            altitude_m=float(lon_lat_alt[i, 2]),
            frame_quat=(
                float(quats_wxyz[i, 0]),
                float(quats_wxyz[i, 1]),
                float(quats_wxyz[i, 2]),
                float(quats_wxyz[i, 3]),
            ),
            speed_ned=(float(speed[i, 0]), float(speed[i, 1]), float(speed[i, 2])),
            hfov_deg=hfov,
            vfov_deg=vfov,
            ground_distance_m=0.0,
            timestamp_us=1_000_000 + round((times[i] - times[0]) * 1e6),
        )
        for i in range(len(times))
    ]
    items = {
        "com.apple.quicktime.make": "Parrot",
        "com.apple.quicktime.model": "ANAFI (rdc synthetic)",
        "com.parrot.picture.fov": f"{hfov:.2f},{vfov:.2f}",
    }
    add_metadata_track(
        video, samples, times, MIME_V3, items=items, handler_name="Parrot Video Metadata"
    )


def write_gopro_track(video: Path, xyz_system: F64, times_s: F64 | None = None) -> None:
    """Add a GoPro GPMF track to `video`: one `GPS5` sample per frame, at the frames'
    presentation times (or at `times_s`), in payloads of one second from the first."""
    times = frame_times_s(video) if times_s is None else np.asarray(times_s, dtype=np.float64)
    if len(times) != len(xyz_system):
        raise RuntimeError(f"{video}: {len(times)} frames but {len(xyz_system)} positions")
    lon_lat_alt = system_to_wgs84(xyz_system)
    payloads, starts = gps5_payloads(
        times - times[0], lon_lat_alt[:, 1], lon_lat_alt[:, 0], lon_lat_alt[:, 2]
    )
    add_gpmf_track(video, payloads, starts + times[0])


def _timecode(seconds: float) -> str:
    ms = round(seconds * 1000)
    h, rest = divmod(ms, 3_600_000)
    m, rest = divmod(rest, 60_000)
    s, ms = divmod(rest, 1000)
    return f"{h:02d}:{m:02d}:{s:02d},{ms:03d}"


def srt_per_frame(
    camera: SyntheticCamera,
    xyz_system: F64,
    times_s: F64,
    take_off_altitude_m: float,
    focal: SrtFocal = EXACT_SRT_FOCAL,
) -> str:
    """A DJI per-frame SRT (the modern `[key: value]` form, without orientation), its
    `focal_len` as `focal` says."""
    lon_lat_alt = system_to_wgs84(xyz_system)
    focal_mm = focal.focal_mm(camera)
    step = float(np.median(np.diff(times_s))) if len(times_s) > 1 else 1 / 30
    cues = []
    for i, t in enumerate(times_s):
        lon, lat, alt = lon_lat_alt[i]
        cues.append(
            f"{i + 1}\n{_timecode(t)} --> {_timecode(t + step)}\n"
            f'<font size="28">FrameCnt: {i + 1}, DiffTime: {round(step * 1000)}ms\n'
            f"2024-05-14 10:00:{t:06.3f}\n"
            f"[iso: 100] [shutter: 1/500.0] [fnum: 2.8] [ev: 0] [focal_len: {focal_mm:.2f}] "
            f"[dzoom_ratio: 1.00], [latitude: {lat:.6f}] [longitude: {lon:.6f}] "
            f"[rel_alt: {alt - take_off_altitude_m:.3f} abs_alt: {alt:.3f}]</font>\n"
        )
    return "\n".join(cues)


def gimbal_angles_deg(quats_wxyz: F64) -> F64:
    """`(N, 3)` DJI gimbal yaw, pitch, roll (degrees) of body -> NED quaternions."""
    rotation = Rotation.from_quat(quats_wxyz, scalar_first=True)
    return np.asarray(rotation.as_euler("ZYX", degrees=True))


def srt_one_hz(xyz_system: F64, quats_wxyz: F64, times_s: F64, home_system: F64, fps: float) -> str:
    """A DJI 1 Hz SRT of the one-line form with gimbal angles (Phantom 4 RTK's)."""
    lon_lat_alt = system_to_wgs84(xyz_system)
    home = system_to_wgs84(home_system.reshape(1, 3))[0]
    angles = gimbal_angles_deg(quats_wxyz)
    duration = float(times_s[-1]) + 1.0 / fps
    cues = []
    for k in range(math.ceil(duration - 1e-9)):
        i = int(np.argmin(np.abs(times_s - k)))
        lon, lat, alt = lon_lat_alt[i]
        yaw, pitch, roll = angles[i]
        distance = float(np.linalg.norm(xyz_system[i, :2] - home_system[:2]))
        cues.append(
            f"{k + 1}\n{_timecode(k)} --> {_timecode(k + 1)}\n"
            f"F/2.8, SS 500, ISO 100, EV 0, GPS ({lon:.6f}, {lat:.6f}, 15), "
            f"HOME ({home[0]:.6f}, {home[1]:.6f}, {home[2]:.2f}m), D {distance:.2f}m, "
            f"H {alt - home[2]:.2f}m, H.S 0.00m/s, V.S 0.00m/s, "
            f"F.PRY ({pitch:.1f}°, {roll:.1f}°, {yaw:.1f}°), "
            f"G.PRY ({pitch:.1f}°, {roll:.1f}°, {yaw:.1f}°)\n"
        )
    return "\n".join(cues)
