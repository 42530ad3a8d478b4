"""EuRoC MAV (ASL) sequences: their sensor files read and written.

A sequence folder (`V1_01_easy`, ...) holds `mav0/` with, per sensor, a `sensor.yaml` and
its data:

    mav0/cam0/sensor.yaml          T_BS (4 x 4, body from camera), rate_hz, resolution
                                   [w, h], camera_model pinhole, intrinsics [fu, fv, cu, cv],
                                   distortion_model, distortion_coefficients
    mav0/cam0/data.csv             `#timestamp [ns],filename`, one row per frame
    mav0/cam0/data/<ts>.png        the frames, 8-bit grayscale
    mav0/state_groundtruth_estimate0/sensor.yaml   T_BS (body from the estimate's sensor)
    mav0/state_groundtruth_estimate0/data.csv      `#timestamp, p_RS_R_x [m], p_RS_R_y [m],
                                   p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [],
                                   v_RS_R_x [m s^-1], ...`: the pose of the sensor S in the
                                   world R (position, then the quaternion scalar first)
    mav0/pointcloud0/sensor.yaml   T_WR (4 x 4, the world from the cloud's frame)
    mav0/pointcloud0/data.ply      the Leica scan (x, y, z, intensity)

Timestamps are nanoseconds (int64). `T_AB` maps a point from frame B into frame A
(`X_A = T_AB @ X_B`). The readers raise `RdcError` naming the file and the field; the
writers (the synthetic scenes' EuRoC folders, `rdc.synthetic.euroc`) write atomically.
Some tools write a `%YAML:1.0` first line (OpenCV's): it is skipped.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from numpy.typing import NDArray

from rdc.errors import RdcError
from rdc.fsutil import write_text_atomic

F64 = NDArray[np.float64]

SENSOR_YAML = "sensor.yaml"
DATA_CSV = "data.csv"
GROUND_TRUTH = "state_groundtruth_estimate0"
POINT_CLOUD = "pointcloud0"
CAMERA_TIMESTAMP = "#timestamp [ns]"
GROUND_TRUTH_TIMESTAMP = "#timestamp"
POSITION_COLUMNS = ("p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]")
QUATERNION_COLUMNS = ("q_RS_w []", "q_RS_x []", "q_RS_y []", "q_RS_z []")
VELOCITY_COLUMNS = ("v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]")
BIAS_COLUMNS = (
    "b_w_RS_S_x [rad s^-1]",
    "b_w_RS_S_y [rad s^-1]",
    "b_w_RS_S_z [rad s^-1]",
    "b_a_RS_S_x [m s^-2]",
    "b_a_RS_S_y [m s^-2]",
    "b_a_RS_S_z [m s^-2]",
)
RADIAL_TANGENTIAL = "radial-tangential"

_FIX = "give the sequence as EuRoC publishes it (the 'ASL Dataset Format')"


@dataclass(frozen=True)
class EurocCamera:
    """A camera's `sensor.yaml`.

    Attributes:
        body_from_camera: `T_BS`, (4, 4).
        width, height: `resolution`, pixels.
        intrinsics: `[fu, fv, cu, cv]`, pixels.
        distortion_model: e.g. `radial-tangential`.
        distortion: `distortion_coefficients` (`[k1, k2, p1, p2]` for radial-tangential).
        rate_hz: `rate_hz`, or None when the file has none.
        camera_model: `camera_model` (`pinhole`).
    """

    body_from_camera: F64
    width: int
    height: int
    intrinsics: tuple[float, float, float, float]
    distortion_model: str
    distortion: tuple[float, ...]
    rate_hz: float | None = None
    camera_model: str = "pinhole"


@dataclass(frozen=True)
class EurocFrames:
    """A camera's `data.csv`: the frames' timestamps (ns, int64) and file names (in `data/`)."""

    timestamps_ns: NDArray[np.int64]
    filenames: tuple[str, ...]


@dataclass(frozen=True)
class GroundTruth:
    """`state_groundtruth_estimate0/data.csv`: per row, the time (ns) and the pose of the
    sensor S in the world R: `p_RS_R` (N, 3), metres, and `q_RS` (N, 4), (w, x, y, z)."""

    timestamps_ns: NDArray[np.int64]
    positions: F64
    quaternions_wxyz: F64


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise RdcError(f"no {path.name}", path=path, fix=_FIX)
    text = path.read_text()
    if text.startswith("%YAML:"):  # OpenCV's directive, which PyYAML refuses
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RdcError(f"not a readable YAML file: {error}", path=path, fix=_FIX) from error
    if not isinstance(data, dict):
        raise RdcError("not a sensor description (a YAML mapping)", path=path, fix=_FIX)
    return data


def _field(data: dict[str, Any], name: str, path: Path) -> Any:
    if name not in data:
        raise RdcError(f"no {name!r} field", path=path, fix=_FIX)
    return data[name]


def _numbers(value: Any, name: str, path: Path, count: int | None = None) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise RdcError(
            f"{name!r} is not a list of numbers: {value!r}", path=path, fix=_FIX
        ) from None
    if count is not None and len(numbers) != count:
        raise RdcError(f"{name!r} has {len(numbers)} values, expected {count}", path=path, fix=_FIX)
    if not all(np.isfinite(numbers)):
        raise RdcError(f"{name!r} holds a value that is not finite", path=path, fix=_FIX)
    return numbers


def _transform(data: dict[str, Any], name: str, path: Path) -> F64:
    """A `{rows: 4, cols: 4, data: [...]}` field as a rigid (4, 4) transform."""
    value = _field(data, name, path)
    if isinstance(value, dict):
        rows, cols = value.get("rows", 4), value.get("cols", 4)
        value = value.get("data")
        if (rows, cols) != (4, 4):
            raise RdcError(f"{name!r} is {rows} x {cols}, expected 4 x 4", path=path, fix=_FIX)
    matrix = np.array(_numbers(value, name, path, 16), dtype=np.float64).reshape(4, 4)
    rotation = matrix[:3, :3]
    rigid = (
        np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
        and np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5)
        and np.linalg.det(rotation) > 0
    )
    if not rigid:
        raise RdcError(
            f"{name!r} is not a rigid transform (a rotation and a translation, last row 0 0 0 1)",
            path=path,
            fix=_FIX,
        )
    return matrix


def read_camera_yaml(path: Path | str) -> EurocCamera:
    """A camera's `sensor.yaml` (see the module docstring)."""
    path = Path(path)
    data = _read_yaml(path)
    resolution = _numbers(_field(data, "resolution", path), "resolution", path, 2)
    intrinsics = _numbers(_field(data, "intrinsics", path), "intrinsics", path, 4)
    rate = data.get("rate_hz")
    return EurocCamera(
        body_from_camera=_transform(data, "T_BS", path),
        width=int(resolution[0]),
        height=int(resolution[1]),
        intrinsics=(intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]),
        distortion_model=str(_field(data, "distortion_model", path)),
        distortion=_numbers(
            _field(data, "distortion_coefficients", path), "distortion_coefficients", path
        ),
        rate_hz=None if rate is None else float(rate),
        camera_model=str(data.get("camera_model", "pinhole")),
    )


def read_body_from_sensor(path: Path | str) -> F64:
    """`T_BS` of a sensor's `sensor.yaml` (the ground truth's: body from its sensor)."""
    path = Path(path)
    return _transform(_read_yaml(path), "T_BS", path)


def read_world_from_cloud(path: Path | str) -> F64:
    """`T_WR` of `pointcloud0/sensor.yaml`: the world from the cloud's frame."""
    path = Path(path)
    return _transform(_read_yaml(path), "T_WR", path)


def _read_csv(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise RdcError(f"no {path.name}", path=path, fix=_FIX)
    try:
        table = pd.read_csv(path, skipinitialspace=True, dtype=str)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise RdcError(f"not a readable CSV file: {error}", path=path, fix=_FIX) from error
    table.columns = [str(c).strip() for c in table.columns]
    return table


def _timestamps(table: pd.DataFrame, column: str, path: Path) -> NDArray[np.int64]:
    if column not in table.columns:
        raise RdcError(
            f"no column {column!r} (the columns: {', '.join(table.columns)})", path=path, fix=_FIX
        )
    text = table[column].str.strip()
    if not text.str.fullmatch(r"\d+").all():
        first = int(np.argmax(~text.str.fullmatch(r"\d+").to_numpy(dtype=bool)))
        raise RdcError(
            f"line {first + 2}: {table[column].iloc[first]!r} is not a timestamp in nanoseconds",
            path=path,
            fix=_FIX,
        )
    stamps = text.astype(np.int64).to_numpy()
    if len(stamps) == 0:
        raise RdcError("no rows", path=path, fix=_FIX)
    repeated = pd.Series(stamps).duplicated().to_numpy()
    if repeated.any():
        first = int(np.argmax(repeated))
        raise RdcError(
            f"line {first + 2}: the timestamp {stamps[first]} is on an earlier line too",
            path=path,
            fix="give each timestamp once",
        )
    return stamps


def read_camera_csv(path: Path | str) -> EurocFrames:
    """A camera's `data.csv`: `#timestamp [ns],filename`, its rows in time order."""
    path = Path(path)
    table = _read_csv(path)
    if "filename" not in table.columns:
        raise RdcError("no column 'filename'", path=path, fix=_FIX)
    stamps = _timestamps(table, CAMERA_TIMESTAMP, path)
    order = np.argsort(stamps, kind="stable")
    names = tuple(str(table["filename"].iloc[i]).strip() for i in order)
    return EurocFrames(timestamps_ns=stamps[order], filenames=names)


def read_ground_truth(path: Path | str) -> GroundTruth:
    """`state_groundtruth_estimate0/data.csv` (the columns after the quaternion are not read),
    its rows in time order.

    The quaternions are normalised; one that is far from unit length is refused.
    """
    path = Path(path)
    table = _read_csv(path)
    stamps = _timestamps(table, GROUND_TRUTH_TIMESTAMP, path)
    missing = [c for c in (*POSITION_COLUMNS, *QUATERNION_COLUMNS) if c not in table.columns]
    if missing:
        raise RdcError(f"no column {', '.join(map(repr, missing))}", path=path, fix=_FIX)
    values = table[[*POSITION_COLUMNS, *QUATERNION_COLUMNS]].apply(pd.to_numeric, errors="coerce")
    array = values.to_numpy(dtype=np.float64)
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        raise RdcError(f"line {first + 2}: a pose value is not a number", path=path, fix=_FIX)
    quaternions = array[:, 3:]
    norm = np.linalg.norm(quaternions, axis=1)
    off = np.abs(norm - 1.0) > 1e-2
    if off.any():
        first = int(np.argmax(off))
        raise RdcError(
            f"line {first + 2}: the quaternion has norm {norm[first]:.4f}, not 1",
            path=path,
            fix=_FIX,
        )
    order = np.argsort(stamps, kind="stable")
    unit = quaternions / norm[:, None]
    return GroundTruth(
        timestamps_ns=stamps[order], positions=array[order, :3], quaternions_wxyz=unit[order]
    )


# --------------------------------------------------------------------------- writers


def _transform_yaml(matrix: F64) -> dict[str, Any]:
    return {"cols": 4, "rows": 4, "data": [float(v) for v in np.asarray(matrix).reshape(16)]}


def _write_yaml(path: Path, comment: str, data: dict[str, Any]) -> None:
    text = f"# {comment}\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    write_text_atomic(path, text)


def write_camera_yaml(path: Path | str, camera: EurocCamera, comment: str = "camera") -> None:
    """`camera` as a camera's `sensor.yaml`."""
    data: dict[str, Any] = {
        "sensor_type": "camera",
        "comment": comment,
        "T_BS": _transform_yaml(camera.body_from_camera),
    }
    if camera.rate_hz is not None:
        data["rate_hz"] = float(camera.rate_hz)
    data.update(
        resolution=[int(camera.width), int(camera.height)],
        camera_model=camera.camera_model,
        intrinsics=[float(v) for v in camera.intrinsics],
        distortion_model=camera.distortion_model,
        distortion_coefficients=[float(v) for v in camera.distortion],
    )
    _write_yaml(Path(path), "General sensor definitions.", data)


def write_body_from_sensor(path: Path | str, body_from_sensor: F64, comment: str) -> None:
    """A `sensor.yaml` with `T_BS` (the ground truth's)."""
    data = {"sensor_type": "visual-inertial", "comment": comment}
    _write_yaml(
        Path(path),
        "General sensor definitions.",
        {**data, "T_BS": _transform_yaml(body_from_sensor)},
    )


def write_world_from_cloud(path: Path | str, world_from_cloud: F64, comment: str) -> None:
    """`pointcloud0/sensor.yaml` with `T_WR`."""
    data = {"sensor_type": "pointcloud", "comment": comment}
    _write_yaml(
        Path(path),
        "General sensor definitions.",
        {**data, "T_WR": _transform_yaml(world_from_cloud)},
    )


def write_camera_csv(
    path: Path | str, timestamps_ns: Sequence[int], filenames: Sequence[str]
) -> None:
    """A camera's `data.csv`."""
    lines = [f"{CAMERA_TIMESTAMP},filename\n"]
    lines += [f"{int(t)},{name}\n" for t, name in zip(timestamps_ns, filenames, strict=True)]
    write_text_atomic(path, "".join(lines))


def write_ground_truth(
    path: Path | str,
    truth: GroundTruth,
    velocities: F64 | None = None,
) -> None:
    """`state_groundtruth_estimate0/data.csv`: the poses, the velocities (zero unless given)
    and zero biases, every number as the shortest text that reads back the same."""
    n = len(truth.timestamps_ns)
    speed = np.zeros((n, 3)) if velocities is None else np.asarray(velocities, dtype=np.float64)
    header = ", ".join(
        [
            GROUND_TRUTH_TIMESTAMP,
            *POSITION_COLUMNS,
            *QUATERNION_COLUMNS,
            *VELOCITY_COLUMNS,
            *BIAS_COLUMNS,
        ]
    )
    out = io.StringIO()
    out.write(header + "\n")
    zeros = ",".join(["0.0"] * len(BIAS_COLUMNS))
    for i in range(n):
        values = (*truth.positions[i], *truth.quaternions_wxyz[i], *speed[i])
        out.write(f"{int(truth.timestamps_ns[i])}," + ",".join(repr(float(v)) for v in values))
        out.write(f",{zeros}\n")
    write_text_atomic(path, out.getvalue())
