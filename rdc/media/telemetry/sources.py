"""One telemetry reader for the pipeline: every video's per-frame pose priors, from our
CSV, a Parrot MP4's metadata track, a DJI SRT sidecar or PDrAW.

For each video, step 3 (`rdc.media.videos.load_video`) asks `read_telemetry` for its
table (the columns of `rdc.media.metadata.read_metadata_csv`). The sources are tried in
this order, the first one found wins (`--metadata_source auto`):

1. `csv`: `<stem>_metadata.csv` beside the video (docs/formats.md), as it is;
2. `parrot`: the video's own timed-metadata track of Parrot records
   (`rdc.media.telemetry.parrot`), read from the MP4's boxes (`rdc.media.telemetry.mp4`);
3. `gopro`: the video's own GPMF track (`gpmd`) of a GoPro camera, or of a GoPro Karma
   drone's flight controller (`rdc.media.telemetry.gpmf`): positions only;
4. `srt`: a DJI SRT sidecar, `<stem>.SRT` or `<stem>.srt` (`rdc.media.telemetry.dji_srt`);
5. `pdraw`: PDrAW's `vmeta-extract`, when `--nw` is given (`rdc.media.telemetry.pdraw`);
6. `none`: no telemetry, a generic video.

`--metadata_source csv|parrot|gopro|srt|pdraw|none` forces one; a video without it has no
telemetry (a warning says so).

Records are placed on the video's frames by time (`frames_from_telemetry`; a Parrot
record's time is its frame timestamp where every record has one, anchored by the first
record's sample time, else its sample's time: `_record_times`): a record per
frame (Parrot, DJI's per-frame SRT) goes to the frame nearest in time, within half a frame
interval; sparser records (DJI's 1 Hz SRT) are interpolated between the two around each
frame (positions linearly, orientations by slerp), never extrapolated beyond the first
and last record nor across a gap of more than 3 record intervals. Frames no record
covers have no position and no orientation. Parrot records without a GPS fix get
positions integrated from their speed between the fixes, `location_valid` 0, as PDrAW's
path does (`rdc.media.telemetry.pdraw.fill_positions`).

Conventions of the table (docs/formats.md): positions are `--system` coordinates
(`rdc.media.gps.gps_to_system`, the altitude as the system's z, with its sign);
`frame_quat_*` is the camera's orientation as the body frame (x forward along the optical
axis, y right, z down) to NED: Parrot's frame (view) quaternion as it is, or DJI's gimbal
angles as `R = Rz(yaw) Ry(pitch) Rx(roll)` (yaw from north, pitch from the horizontal,
degrees). Intrinsics: a calibration the user gives (`<stem>_calibration.txt`, one line of
COLMAP's `cameras.txt`: `[CAMERA_ID] MODEL WIDTH HEIGHT PARAMS...`), else PINHOLE with
the principal point at the centre from Parrot's fields of view
(`fx = W / (2 tan(hfov / 2))`, `fy = H / (2 tan(vfov / 2))`) or DJI's 35 mm equivalent
focal length (`f = f35 * sqrt(W^2 + H^2) / 43.27`, the diagonal of a 36 x 24 mm frame),
else the generic model with COLMAP's default guess. Only a calibration is held by the
photogrammetry; intrinsics from telemetry are a prior its bundle adjustments refine
(`VideoTelemetry.intrinsics`, `rdc.sfm.video_cameras`): a rounded 35 mm equivalent, or one
meant against the frame's width, is a few percent off.

`python -m rdc.cli.telemetry SOURCE --out OUT.csv` writes a source's records as a CSV.
"""

from __future__ import annotations

import logging
import math
import mmap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.spatial.transform import Rotation

from rdc.errors import RdcError
from rdc.media.cameras import check_model_name, param_count
from rdc.media.gps import gps_to_system, outside_system
from rdc.media.metadata import (
    QUATERNION_COLUMNS,
    generic_metadata,
    metadata_csv_for,
    read_metadata_csv,
)
from rdc.media.probe import VideoInfo
from rdc.media.telemetry import pdraw
from rdc.media.telemetry.dji_srt import SrtCues, read_srt, srt_for
from rdc.media.telemetry.gpmf import SAMPLE_ENTRY as GPMF_SAMPLE_ENTRY
from rdc.media.telemetry.gpmf import decode_gpmf_track
from rdc.media.telemetry.mp4 import Movie, Mp4Error, Track, read_movie
from rdc.media.telemetry.parrot import (
    MIME_PROTO,
    RecordArrays,
    RecordError,
    SessionMetadata,
    decode_record,
    decode_records,
    is_parrot_mime,
    session_metadata,
)
from rdc.options import default_of

logger = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]

SOURCES = ("auto", "csv", "parrot", "gopro", "srt", "pdraw", "none")
"""The values of `--metadata_source`."""
#: The share of bad records above which a Parrot track is refused.
MAX_BAD_SHARE = 0.5
#: The diagonal of a 36 x 24 mm frame, for 35 mm equivalent focal lengths.
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
#: Gaps in sparse records wider than this many record intervals are not interpolated.
MAX_GAP_INTERVALS = 3.0

SOURCE_NAMES = {
    "csv": "metadata CSV",
    "parrot": "Parrot metadata track",
    "gopro": "GoPro GPMF track",
    "srt": "DJI SRT sidecar",
    "pdraw": "PDrAW vmeta-extract",
    "none": "none",
}


@dataclass
class Telemetry:
    """The records of one source, in time order (arrays of one value per record)."""

    source: str
    """`parrot`, `gopro` or `srt`."""
    path: Path
    description: str
    number: npt.NDArray[np.int64]
    """Each record's number (1-based sample index, or the cue number as written)."""
    time_s: F64
    """On the video's timeline: 0 is the first frame's presentation time."""
    latitude: F64
    longitude: F64
    altitude_m: F64
    location_valid: npt.NDArray[np.bool_]
    quat: F64
    """`(N, 4)` body -> NED (w, x, y, z), NaN where unknown."""
    gimbal_deg: F64
    """`(N, 3)` gimbal yaw, pitch, roll where the source gives them (DJI), else NaN."""
    hfov_deg: F64
    vfov_deg: F64
    focal_35mm: F64
    speed_ned: F64
    """`(N, 3)` north, east, down (m/s), NaN where unknown."""
    end_s: F64 | None = None
    """When each record stops holding (an SRT cue's end), None for instants (Parrot)."""
    drone_deg: F64 | None = None
    """`(N, 3)` the aircraft's yaw, pitch, roll (degrees; DJI's `F.PRY` or `[Drone: ...]`,
    the GoPro Karma's `ATTD`), NaN where unknown; None when the source has none. Read, not
    used: the camera hangs on a gimbal."""
    altitude_reference: str = "absolute"
    session: SessionMetadata | None = None
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def label(self) -> str:
        """E.g. `DJI SRT sidecar flight.SRT (per frame [key: value] fields)`."""
        return f"{SOURCE_NAMES[self.source]} {self.path.name} ({self.description})"


def _nan(n: int, *shape: int) -> F64:
    return np.full((n, *shape), np.nan)


# --------------------------------------------------------------------------- Parrot


def parrot_track(movie: Movie) -> Track | None:
    """The Parrot timed-metadata track of `movie`, or None."""
    for track in movie.tracks:
        if track.sample_entry in ("mett", "metx") and is_parrot_mime(track.mime_format):
            return track
    return None


def _video_start_s(movie: Movie, track: Track) -> float:
    """The presentation time (movie timeline) of the first frame of the video `track`
    describes (its `cdsc` reference, else the first video track); 0 without one."""
    ids = track.references.get("cdsc", [])
    video = next((movie.track(i) for i in ids if movie.track(i) is not None), None)
    if video is None:
        video = next((t for t in movie.tracks if t.handler == "vide"), None)
    if video is None or video.n_samples == 0:
        return 0.0
    return float(video.presentation_s().min())


def _unit_quaternions(q: F64) -> F64:
    """`(N, 4)` quaternions normalised; NaN where unknown or far from unit norm (zeros)."""
    norm = np.linalg.norm(q, axis=1)
    good = np.isfinite(norm) & (norm > 0.9) & (norm < 1.1)
    out = np.full_like(q, np.nan)
    out[good] = q[good] / norm[good, None]
    return out


def _parrot_telemetry(
    records: RecordArrays, keep: npt.NDArray[np.int64], times_s: F64, path: Path, description: str
) -> Telemetry:
    n = len(keep)
    speed = records.speed_ned[keep]
    return Telemetry(
        source="parrot",
        path=path,
        description=description,
        number=keep + 1,
        time_s=times_s,
        latitude=records.latitude[keep],
        longitude=records.longitude[keep],
        altitude_m=records.altitude_m[keep],
        location_valid=records.location_valid[keep],
        quat=_unit_quaternions(records.frame_quat[keep]),
        gimbal_deg=_nan(n, 3),
        hfov_deg=records.hfov_deg[keep],
        vfov_deg=records.vfov_deg[keep],
        focal_35mm=_nan(n),
        speed_ned=speed,
    )


def read_parrot_track(path: Path | str, movie: Movie | None = None) -> Telemetry | None:
    """The records of a Parrot MP4's metadata track, or None when it has none.

    A record that does not decode is skipped with a warning naming it when few are bad;
    `RdcError` names the file when more than half are."""
    path = Path(path)
    movie = read_movie(path) if movie is None else movie
    track = parrot_track(movie)
    if track is None:
        return None
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        buffer = np.frombuffer(data, dtype=np.uint8)
        try:
            records = decode_records(buffer, track.offsets, track.sizes, track.mime_format)
        finally:
            del buffer  # the mmap closes only once no array holds it
    bad = [(k + 1, message) for k, message in sorted(records.errors.items())]
    _check_bad(path, bad, track.n_samples, "records", "record")
    keep = np.flatnonzero([k not in records.errors for k in range(track.n_samples)])
    sample_times = track.presentation_s()[keep] - _video_start_s(movie, track)
    notes: list[str] = []
    times = _record_times(path, sample_times, records.timestamp_us[keep], notes)
    kinds: dict[str, int] = {}
    for k in keep.tolist():
        kinds[records.kind[k]] = kinds.get(records.kind[k], 0) + 1
    description = f"track {track.track_id}, {track.mime_format.split('=')[-1]}: " + ", ".join(
        f"{count} {kind} records" for kind, count in kinds.items()
    )
    telemetry = _parrot_telemetry(records, keep.astype(np.int64), times, path, description)
    telemetry.session = session_metadata(movie.items)
    telemetry.notes = notes
    for note in notes:
        logger.info("%s: %s", path, note)
    return telemetry


def _record_times(path: Path, sample_times_s: F64, timestamps_us: F64, notes: list[str]) -> F64:
    """The records' times on the video's timeline: by their frame timestamps (the drone's
    capture clock) when every record has one and they increase, the first record's sample
    time anchoring that clock on the video's timeline; else their samples' times."""
    if len(sample_times_s) == 0:
        return sample_times_s
    stamped = np.isfinite(timestamps_us)
    if not stamped.all():
        if stamped.any():
            notes.append(
                f"{int((~stamped).sum())} of {len(stamped)} records without a frame "
                "timestamp: all placed by their samples' times"
            )
        return sample_times_s
    if len(timestamps_us) > 1 and not (np.diff(timestamps_us) > 0).all():
        logger.warning(
            "%s: frame timestamps that do not increase: the records are placed by their "
            "samples' times",
            path,
        )
        return sample_times_s
    times = sample_times_s[0] + (timestamps_us - timestamps_us[0]) * 1e-6
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    moved = int((np.abs(times - sample_times_s) > 0.5 * step).sum()) if step > 0 else 0
    notes.append(
        "records placed by their frame timestamps"
        + (f" ({moved} of {len(times)} away from their samples' times)" if moved else "")
    )
    return times


def read_parrot_record_file(path: Path | str, mime: str | None = None) -> Telemetry:
    """A file holding the raw bytes of one Parrot metadata sample, as one record at its
    frame timestamp (seconds on the drone's clock; 0 without a timestamp). Raises
    `RdcError` naming the file and record 1 when it does not decode."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise RdcError(f"cannot read the file: {error}", path=path) from error
    record_mime = mime
    try:
        record = decode_record(raw, mime)
    except RecordError as first:
        try:
            record = decode_record(raw, MIME_PROTO)
            record_mime = MIME_PROTO
        except RecordError:
            raise RdcError(
                f"record 1: {first}",
                path=path,
                fix="give the raw bytes of one sample of a Parrot metadata track",
            ) from first
    raw_array = np.frombuffer(raw, dtype=np.uint8)
    records = decode_records(raw_array, np.zeros(1, np.int64), np.array([len(raw)]), record_mime)
    stamp = records.timestamp_us[:1] * 1e-6  # the drone's clock: no video timeline to put it on
    times = np.where(np.isfinite(stamp), stamp, 0.0)
    return _parrot_telemetry(
        records, np.zeros(1, np.int64), times, path, f"one {record.kind} record"
    )


# --------------------------------------------------------------------------- GoPro


def gopro_track(movie: Movie) -> Track | None:
    """The GPMF track (sample entry `gpmd`) of `movie`, or None."""
    return next((t for t in movie.tracks if t.sample_entry == GPMF_SAMPLE_ENTRY), None)


def read_gopro_track(path: Path | str, movie: Movie | None = None) -> Telemetry | None:
    """The positions of a GoPro MP4's GPMF track (`rdc.media.telemetry.gpmf`), or None
    when it has no such track, or one without any position stream (GPS off).

    A payload that does not decode is skipped with a warning naming it when few are bad;
    `RdcError` names the file when more than half are."""
    path = Path(path)
    movie = read_movie(path) if movie is None else movie
    track = gopro_track(movie)
    if track is None:
        return None
    starts = track.presentation_s()
    durations = track.duration_ticks.astype(np.float64) / track.timescale
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        buffer = np.frombuffer(data, dtype=np.uint8)
        try:
            gpmf = decode_gpmf_track(buffer, track.offsets, track.sizes, starts, durations)
        finally:
            del buffer  # the mmap closes only once no array holds it
    _check_bad(path, gpmf.bad, track.n_samples, "GPMF payloads", "payload")
    if not gpmf.key:
        logger.info(
            "%s: a GPMF track without positions (no GPS5, GPS9, GLPI or GPRI: the camera's "
            "GPS was off)",
            path,
        )
        return None
    n = len(gpmf)
    attitude = np.isfinite(gpmf.drone_deg).all(axis=1).any()
    description = f"track {track.track_id}: {n} {gpmf.key} positions of " + (
        f"{gpmf.device}" if gpmf.device else "the camera"
    )
    if attitude:
        description += ", the aircraft's ATTD attitude"
    return Telemetry(
        source="gopro",
        path=path,
        description=description,
        number=np.arange(1, n + 1, dtype=np.int64),
        time_s=gpmf.time_s - _video_start_s(movie, track),
        latitude=gpmf.latitude,
        longitude=gpmf.longitude,
        altitude_m=gpmf.altitude_m,
        location_valid=gpmf.location_valid,
        quat=_nan(n, 4),
        gimbal_deg=_nan(n, 3),
        hfov_deg=_nan(n),
        vfov_deg=_nan(n),
        focal_35mm=_nan(n),
        speed_ned=gpmf.speed_ned,
        drone_deg=gpmf.drone_deg if attitude else None,
        notes=list(gpmf.notes),
    )


def _check_bad(path: Path, bad: list[tuple[int, str]], total: int, what: str, one: str) -> None:
    if not bad:
        return
    if len(bad) > MAX_BAD_SHARE * total:
        raise RdcError(
            f"{len(bad)} of {total} {what} do not decode (first: {one} {bad[0][0]}, {bad[0][1]})",
            path=path,
            fix="copy the video again from the drone's card, or give <video>_metadata.csv",
        )
    shown = ", ".join(str(number) for number, _ in bad[:8])
    more = f" and {len(bad) - 8} more" if len(bad) > 8 else ""
    logger.warning(
        "%s: %d bad %s skipped: %s %s%s (%s)",
        path,
        len(bad),
        what if len(bad) > 1 else one,
        one,
        shown,
        more,
        bad[0][1],
    )


# --------------------------------------------------------------------------- DJI


def gimbal_quaternions(gimbal_deg: npt.ArrayLike) -> F64:
    """`(N, 4)` body -> NED quaternions (w, x, y, z) from DJI gimbal yaw, pitch, roll in
    degrees (`R = Rz(yaw) Ry(pitch) Rx(roll)`); NaN where yaw or pitch is unknown (an
    unknown roll counts as 0)."""
    angles = np.asarray(gimbal_deg, dtype=np.float64).reshape(-1, 3).copy()
    out = _nan(len(angles), 4)
    known = np.isfinite(angles[:, :2]).all(axis=1)
    if known.any():
        angles[:, 2] = np.nan_to_num(angles[:, 2])
        rotation = Rotation.from_euler("ZYX", angles[known], degrees=True)
        out[known] = rotation.as_quat(canonical=True, scalar_first=True)
    return out


def srt_telemetry(cues: SrtCues) -> Telemetry:
    """The `Telemetry` of DJI SRT cues (time: each cue's start)."""
    n = len(cues)
    return Telemetry(
        source="srt",
        path=cues.path,
        description=cues.form,
        number=cues.number,
        time_s=cues.start_s,
        latitude=cues.latitude,
        longitude=cues.longitude,
        altitude_m=cues.altitude_m,
        location_valid=cues.location_valid,
        quat=gimbal_quaternions(cues.gimbal_deg),
        gimbal_deg=cues.gimbal_deg,
        hfov_deg=_nan(n),
        vfov_deg=_nan(n),
        focal_35mm=cues.focal_35mm,
        speed_ned=_nan(n, 3),
        end_s=cues.end_s,
        drone_deg=cues.drone_deg,
        altitude_reference=cues.altitude_reference,
        notes=list(cues.notes),
    )


def read_srt_telemetry(path: Path | str) -> Telemetry:
    return srt_telemetry(read_srt(path))


# --------------------------------------------------------------------------- to frames


@dataclass
class FrameTelemetry:
    """Per-frame values (arrays of one value per frame) placed from a `Telemetry`."""

    covered: npt.NDArray[np.bool_]
    """A record (or two around it) covers the frame."""
    latitude: F64
    longitude: F64
    altitude_m: F64
    location_valid: npt.NDArray[np.bool_]
    quat: F64
    speed_ned: F64
    record: npt.NDArray[np.int64]
    """The index (into the telemetry) of the frame's nearest record, -1 if none."""


def _frame_interval(frame_times_s: F64) -> float:
    if len(frame_times_s) > 1:
        steps = np.diff(frame_times_s)
        steps = steps[steps > 0]
        if len(steps):
            return float(np.median(steps))
    return 1.0 / 30.0


def _nearest(times: F64, t: F64) -> npt.NDArray[np.int64]:
    right = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
    left = np.clip(right - 1, 0, len(times) - 1)
    pick_left = np.abs(t - times[left]) <= np.abs(times[right] - t)
    return np.where(pick_left, left, right).astype(np.int64)


def _slerp(q0: F64, q1: F64, fraction: F64) -> F64:
    """Row-wise slerp of `(M, 4)` (w, x, y, z) quaternions."""
    r0 = Rotation.from_quat(q0, scalar_first=True)
    r1 = Rotation.from_quat(q1, scalar_first=True)
    step = (r0.inv() * r1).as_rotvec()
    out = r0 * Rotation.from_rotvec(step * fraction[:, None])
    result: F64 = out.as_quat(canonical=True, scalar_first=True)
    return result


def frames_from_telemetry(telemetry: Telemetry, frame_times_s: npt.ArrayLike) -> FrameTelemetry:
    """Place `telemetry` on frames at `frame_times_s` (the video's timeline, seconds):
    module docstring, nearest record or interpolation."""
    t = np.asarray(frame_times_s, dtype=np.float64)
    n = len(t)
    out = FrameTelemetry(
        covered=np.zeros(n, dtype=bool),
        latitude=_nan(n),
        longitude=_nan(n),
        altitude_m=_nan(n),
        location_valid=np.zeros(n, dtype=bool),
        quat=_nan(n, 4),
        speed_ned=_nan(n, 3),
        record=np.full(n, -1, dtype=np.int64),
    )
    times = telemetry.time_s
    if len(times) == 0 or n == 0:
        return out
    frame_dt = _frame_interval(t)
    record_dt = float(np.median(np.diff(times))) if len(times) > 1 else frame_dt
    nearest = _nearest(times, t)
    if record_dt <= 1.5 * frame_dt:
        hit = np.abs(times[nearest] - t) <= 0.5 * max(frame_dt, record_dt) + 1e-6
        rows = np.flatnonzero(hit)
        k = nearest[rows]
        out.covered[rows] = True
        out.record[rows] = k
        out.latitude[rows] = telemetry.latitude[k]
        out.longitude[rows] = telemetry.longitude[k]
        out.altitude_m[rows] = telemetry.altitude_m[k]
        out.location_valid[rows] = telemetry.location_valid[k]
        out.quat[rows] = telemetry.quat[k]
        out.speed_ned[rows] = telemetry.speed_ned[k]
        return out
    # Sparse records: between the two around each frame (the same one on a record's time).
    right = np.searchsorted(times, t, side="left")
    exact = (right < len(times)) & (times[np.minimum(right, len(times) - 1)] == t)
    left = np.where(exact, right, right - 1)
    if telemetry.end_s is not None:  # the last cue holds until its end
        hold = (right == len(times)) & (t < telemetry.end_s[-1])
        right = np.where(hold, len(times) - 1, right)
    inside = (left >= 0) & (right < len(times))
    left_c, right_c = np.clip(left, 0, len(times) - 1), np.clip(right, 0, len(times) - 1)
    gap = times[right_c] - times[left_c]
    inside &= gap <= MAX_GAP_INTERVALS * record_dt
    rows = np.flatnonzero(inside)
    a, b = left_c[rows], right_c[rows]
    span = times[b] - times[a]
    fraction = np.where(span > 0, (t[rows] - times[a]) / np.where(span > 0, span, 1.0), 0.0)
    out.covered[rows] = True
    out.record[rows] = np.where(fraction <= 0.5, a, b)
    both = telemetry.location_valid[a] & telemetry.location_valid[b]
    for name in ("latitude", "longitude", "altitude_m"):
        values = getattr(telemetry, name)
        getattr(out, name)[rows] = np.where(
            both, values[a] + fraction * (values[b] - values[a]), np.nan
        )
    out.location_valid[rows] = both
    qa, qb = telemetry.quat[a], telemetry.quat[b]
    known = np.isfinite(qa).all(axis=1) & np.isfinite(qb).all(axis=1)
    if known.any():
        out.quat[rows[known]] = _slerp(qa[known], qb[known], fraction[known])
    return out


# --------------------------------------------------------------------------- the table


def calibration_for(video: Path) -> Path:
    """`<dir>/<stem>_calibration.txt` beside `video`."""
    return video.with_name(f"{video.stem}_calibration.txt")


def read_calibration(path: Path, width: int, height: int) -> tuple[str, tuple[float, ...]]:
    """The camera of a `<stem>_calibration.txt`: one COLMAP `cameras.txt` line
    (`[CAMERA_ID] MODEL WIDTH HEIGHT PARAMS...`, `#` comments). Raises `RdcError` when it
    does not parse or its size is not the video's."""
    fix = (
        "write one line of COLMAP's cameras.txt for the video's size, e.g. "
        f"`PINHOLE {width} {height} fx fy cx cy`"
    )
    try:
        lines = [
            line.split("#", 1)[0].split() for line in path.read_text(encoding="utf-8").splitlines()
        ]
    except (OSError, UnicodeDecodeError) as error:
        raise RdcError(f"cannot read the calibration: {error}", path=path, fix=fix) from error
    lines = [line for line in lines if line]
    if len(lines) != 1:
        raise RdcError(f"{len(lines)} camera lines, one expected", path=path, fix=fix)
    words = lines[0]
    if words and words[0].isdigit():
        words = words[1:]
    if len(words) < 3:
        raise RdcError("not a camera line", path=path, fix=fix)
    model = check_model_name(words[0], path=path)
    try:
        size = (int(words[1]), int(words[2]))
        params = tuple(float(w) for w in words[3:])
    except ValueError as error:
        raise RdcError(f"not a camera line: {error}", path=path, fix=fix) from error
    if size != (width, height):
        raise RdcError(
            f"the calibration is for {size[0]}x{size[1]}, the video is {width}x{height}",
            path=path,
            fix=fix,
        )
    if len(params) != param_count(model) or not all(math.isfinite(p) for p in params):
        raise RdcError(
            f"{model} takes {param_count(model)} parameters, the line has {len(params)}",
            path=path,
            fix=fix,
        )
    return model, params


def _fill_nearest(values: F64, times: F64, t: F64) -> F64:
    """`values` (per record, NaN where unknown) at the record nearest each time among those
    with a value; all NaN when none has one."""
    known = np.isfinite(values)
    if not known.any():
        return np.full(len(t), np.nan)
    return values[known][_nearest(times[known], t)]


def _intrinsics(
    telemetry: Telemetry, video: VideoInfo, frame_times_s: F64
) -> list[tuple[float, ...]] | None:
    """PINHOLE `(fx, fy, cx, cy)` per frame from the fields of view or the 35 mm equivalent
    focal length of the nearest record giving them; None when no record does."""
    w, h = video.width, video.height
    times = telemetry.time_s
    hfov = _fill_nearest(telemetry.hfov_deg, times, frame_times_s)
    vfov = _fill_nearest(telemetry.vfov_deg, times, frame_times_s)
    if not np.isfinite(hfov).all() and telemetry.session is not None:
        if telemetry.session.picture_hfov_deg and telemetry.session.picture_vfov_deg:
            hfov = np.full(len(frame_times_s), telemetry.session.picture_hfov_deg)
            vfov = np.full(len(frame_times_s), telemetry.session.picture_vfov_deg)
    if np.isfinite(hfov).all() and np.isfinite(vfov).all() and (hfov > 0).all():
        fx = w / (2.0 * np.tan(np.radians(hfov) / 2.0))
        fy = h / (2.0 * np.tan(np.radians(vfov) / 2.0))
        return [(float(a), float(b), w / 2.0, h / 2.0) for a, b in zip(fx, fy, strict=True)]
    focal = _fill_nearest(telemetry.focal_35mm, times, frame_times_s)
    if np.isfinite(focal).all() and (focal > 0).all():
        f = focal * math.hypot(w, h) / FULL_FRAME_DIAGONAL_MM
        return [(float(v), float(v), w / 2.0, h / 2.0) for v in f]
    return None


INTRINSICS_ORIGINS = ("calibration", "telemetry", "guess")
"""Where a video's camera parameters come from (`VideoTelemetry.intrinsics`)."""


def _with_calibration(
    table: pd.DataFrame, calibration: tuple[str, tuple[float, ...]] | None
) -> pd.DataFrame:
    """`table` with every frame's camera the calibration's, when there is one."""
    if calibration is not None:
        table["camera_model"] = calibration[0]
        table["camera_params"] = [calibration[1]] * len(table)
    return table


@dataclass
class VideoTelemetry:
    """A video's metadata table and where it came from."""

    kind: str
    """`csv`, `parrot`, `srt`, `pdraw` or `none`."""
    table: pd.DataFrame
    path: Path | None = None
    description: str = ""
    intrinsics: str = "telemetry"
    """Where the camera parameters come from (`INTRINSICS_ORIGINS`): a calibration the user
    gives (held by the photogrammetry), the telemetry (a prior the bundle adjustments refine)
    or the generic model's guess (refined too, one camera for the video)."""

    @property
    def known_intrinsics(self) -> bool:
        """The camera parameters come from the calibration or the telemetry."""
        return self.intrinsics != "guess"

    @property
    def frames_with_position(self) -> int:
        """Frames with an absolute position (`location_valid`)."""
        return int(self.table["location_valid"].to_numpy(dtype=bool).sum())

    @property
    def frames_with_orientation(self) -> int:
        q = self.table[list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64)
        return int(np.isfinite(q).all(axis=1).sum())

    def summary(self, video: Path) -> str:
        n = len(self.table)
        source = SOURCE_NAMES[self.kind] if self.kind != "none" else "no telemetry"
        inside = self.kind in ("parrot", "gopro")  # the video's own track
        where = f" {self.path.name}" if self.path is not None and not inside else ""
        detail = f" ({self.description})" if self.description else ""
        return (
            f"{video.name}: {source}{where}{detail}: {self.frames_with_position} of {n} frames "
            f"with a position, {self.frames_with_orientation} with an orientation"
        )


def telemetry_metadata(
    telemetry: Telemetry,
    video: VideoInfo,
    system: str,
    generic_model: str,
    calibration: tuple[str, tuple[float, ...]] | None = None,
) -> tuple[pd.DataFrame, bool]:
    """The metadata table (`read_metadata_csv`'s columns, plus `location_latitude`,
    `location_longitude`, `location_altitude`) of `video` from `telemetry`, and whether
    its intrinsics are known (module docstring)."""
    frame_times = video.time_us.astype(np.float64) * 1e-6
    placed = frames_from_telemetry(telemetry, frame_times)
    xyz = gps_to_system(placed.latitude, placed.longitude, placed.altitude_m, system)
    valid = placed.location_valid & np.isfinite(xyz).all(axis=1)
    xyz[~valid] = np.nan
    speed = placed.speed_ned
    with_records = np.flatnonzero(placed.covered)
    if telemetry.source == "parrot" and len(with_records) and not valid[with_records].all():
        # Records without a fix: positions from the speed, pinned to the fixes (as PDrAW's).
        enu = np.nan_to_num(speed[with_records][:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0]))
        filled = pdraw.fill_positions(
            xyz[with_records], valid[with_records], enu, frame_times[with_records]
        )
        xyz[with_records] = filled
    out = generic_metadata(video, generic_model)
    known = True
    if calibration is not None:
        _with_calibration(out, calibration)
    else:
        params = _intrinsics(telemetry, video, frame_times)
        if params is not None:
            out["camera_model"] = "PINHOLE"
            out["camera_params"] = params
        else:
            known = False
    out["x"], out["y"], out["z"] = xyz.T
    for i, column in enumerate(QUATERNION_COLUMNS):
        out[column] = placed.quat[:, i]
    out["location_valid"] = valid
    out["indoor"] = not bool(valid.any())
    out["location_latitude"] = placed.latitude
    out["location_longitude"] = placed.longitude
    out["location_altitude"] = placed.altitude_m
    return out, known


# --------------------------------------------------------------------------- the reader


def read_telemetry(
    video: VideoInfo,
    *,
    source: str = default_of("metadata_source").value,
    system: str = default_of("system"),
    generic_model: str = default_of("generic_model"),
    nw: Path | None = None,
) -> VideoTelemetry:
    """The metadata of `video` from the first source found (module docstring), or the
    forced `source`. Raises `RdcError` for a source that is there but unreadable."""
    if source not in SOURCES:
        raise RdcError(
            f"unknown metadata source {source!r}", fix=f"use one of {', '.join(SOURCES)}"
        )
    path = video.path
    tried = SOURCES[1:-1] if source == "auto" else (source,)
    calibration_path = calibration_for(path)
    calibration = None
    if calibration_path.is_file():
        calibration = read_calibration(calibration_path, video.width, video.height)
        logger.info("%s: camera from %s (%s)", path.name, calibration_path.name, calibration[0])
    for kind in tried:
        found = _try_source(kind, video, system, generic_model, nw, calibration)
        if found is not None:
            return found
        if source != "auto" and kind != "none":
            logger.warning(
                "%s: --metadata_source %s, but the video has no %s: no telemetry",
                path,
                kind,
                SOURCE_NAMES[kind],
            )
    table = _with_calibration(generic_metadata(video, generic_model), calibration)
    return VideoTelemetry(
        "none", table, intrinsics="calibration" if calibration is not None else "guess"
    )


def _try_source(
    kind: str,
    video: VideoInfo,
    system: str,
    generic_model: str,
    nw: Path | None,
    calibration: tuple[str, tuple[float, ...]] | None,
) -> VideoTelemetry | None:
    path = video.path
    if kind == "none":
        return None
    if kind == "csv":
        csv = metadata_csv_for(path)
        if not csv.is_file():
            return None
        table = _with_calibration(read_metadata_csv(csv, video), calibration)
        return VideoTelemetry("csv", table, csv, intrinsics=_origin(True, calibration))
    if kind == "pdraw":
        if nw is None:
            return None
        try:
            table = pdraw.read_anafi_metadata(nw, video, system)
        except RdcError as error:
            logger.warning(
                "%s: no Anafi metadata (%s); treated as a generic video",
                path,
                str(error).splitlines()[0],
            )
            return None
        table = _with_calibration(table, calibration)
        return VideoTelemetry("pdraw", table, nw, intrinsics=_origin(True, calibration))
    telemetry: Telemetry | None
    if kind in ("parrot", "gopro"):
        try:
            movie = read_movie(path)
        except Mp4Error:
            return None  # not an ISO-BMFF file: PyAV reads it, it has no such track
        reader = read_parrot_track if kind == "parrot" else read_gopro_track
        telemetry = reader(path, movie)
    else:
        srt = srt_for(path)
        telemetry = None if srt is None else read_srt_telemetry(srt)
    if telemetry is None:
        return None
    table, known = telemetry_metadata(telemetry, video, system, generic_model, calibration)
    for note in telemetry.notes:
        logger.debug("%s: %s", telemetry.path, note)
    if len(telemetry) and not telemetry.location_valid.any():
        # The one place a video with telemetry but no position is decided: its table has
        # no `location_valid` frame, so the pipeline takes it as a video without positions.
        logger.warning(
            "%s: none of its %d %s gives a position: %s goes on as a video without "
            "positions (frames sampled evenly in time, no position prior; orientations "
            "and intrinsics from the telemetry where it gives them)",
            telemetry.path,
            len(telemetry),
            "cues" if telemetry.source == "srt" else "records",
            path.name,
        )
    valid = telemetry.location_valid
    far = outside_system(telemetry.latitude[valid], telemetry.longitude[valid], system)
    if far is not None:
        logger.warning("%s: %s", path.name, far)
    if telemetry.altitude_reference != "absolute" and table["location_valid"].any():
        logger.warning(
            "%s: the altitudes are heights above the take-off point, used as the system's z",
            telemetry.path,
        )
    return VideoTelemetry(
        kind, table, telemetry.path, telemetry.description, _origin(known, calibration)
    )


def _origin(from_telemetry: bool, calibration: tuple[str, tuple[float, ...]] | None) -> str:
    """`VideoTelemetry.intrinsics` of a source that gives them (`from_telemetry`) or not."""
    if calibration is not None:
        return "calibration"
    return "telemetry" if from_telemetry else "guess"
