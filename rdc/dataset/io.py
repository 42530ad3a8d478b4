"""Reading what the conversion consumes: final models, raw depth maps, metadata.

Contracts between stages read here:

- Raw depth maps (step 10, ETH3D GroundTruthCreator-compatible):
  `<depth_dir>/<frame image file name>.gz` (e.g. `vid1_00001.jpg.gz`), the gzip of
  float32 row-major H x W at the camera's resolution in the final model, metres
  (z-depth); `inf` or 0 where there is no ground truth (both are invalid). The
  uncompressed variant, named `<frame image file name>` without `.gz`, is accepted
  too. Occlusion depth maps are the same files in another folder.
- The final model: a COLMAP model (binary or text) with only this video's
  localized frames; image names are relative to the image root
  (`Videos/640x360/vid1/vid1_00001.jpg`); any COLMAP camera model.
- The video's `metadata.csv` (step 3): at least `image_path` (relative to the image
  root, like the model's image names); `frame` (1-based, default row number + 1)
  and `time` (microseconds) are optional; other columns are ignored.
- The registration matrix (`matrix_thorough.txt`): `rdc.formats.registration_matrix`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from rdc.errors import RdcError

if TYPE_CHECKING:
    import pandas as pd

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraInfo:
    """A COLMAP camera, in plain values (picklable, no pycolmap object).

    `params` follow COLMAP's order for `model`; `focal_idxs` and `pp_idxs` say which
    of them are focal lengths and principal point (pixels). Pixel coordinates follow
    COLMAP: the centre of the top-left pixel is (0.5, 0.5).
    """

    model: str
    width: int
    height: int
    params: tuple[float, ...]
    focal_idxs: tuple[int, ...]
    pp_idxs: tuple[int, ...]

    @property
    def fx(self) -> float:
        return self.params[self.focal_idxs[0]]

    @property
    def fy(self) -> float:
        """The second focal length; single-focal models (SIMPLE_*) have fy = fx."""
        return self.params[self.focal_idxs[-1]]

    @property
    def cx(self) -> float:
        return self.params[self.pp_idxs[0]]

    @property
    def cy(self) -> float:
        return self.params[self.pp_idxs[1]]

    def intrinsics(self) -> FloatArray:
        """The 3x3 calibration matrix K (pixels); distortion is not in it."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def downscaled(self, downscale: int) -> CameraInfo:
        """The camera of an image shrunk by the integer `downscale`.

        The image is first cropped to a multiple of `downscale` (right and bottom
        rows only, so the origin stays), then each `downscale` x `downscale` block
        becomes one pixel: focal lengths and principal point are divided by
        `downscale`, distortion parameters (dimensionless) are kept.
        """
        if downscale < 1:
            raise ValueError(f"{downscale=} but it must be a positive integer")
        params = list(self.params)
        for i in (*self.focal_idxs, *self.pp_idxs):
            params[i] = params[i] / downscale
        return CameraInfo(
            model=self.model,
            width=self.width // downscale,
            height=self.height // downscale,
            params=tuple(params),
            focal_idxs=self.focal_idxs,
            pp_idxs=self.pp_idxs,
        )

    def yaml_dict(self) -> dict[str, object]:
        """`camera.yaml` content: COLMAP model name, all params (distortion too), size."""
        return {
            "model": self.model,
            "params": [float(p) for p in self.params],
            "width": int(self.width),
            "height": int(self.height),
        }


@dataclass(frozen=True)
class ModelImage:
    """One localized frame of a final model."""

    name: str
    """Image name, relative to the image root."""
    camera: CameraInfo
    camera_id: int
    """The camera's id in the model."""
    cam_from_world: FloatArray
    """3x4 `[R | t]`, world (reconstruction) to COLMAP camera, reconstruction units."""


def read_final_model(path: Path) -> dict[str, ModelImage]:
    """The posed images of the COLMAP model at `path` (binary or text), keyed by name."""
    import pycolmap

    path = Path(path)
    if not path.is_dir():
        raise RdcError(
            "the final model folder does not exist",
            path=path,
            fix="give --final_model the video's final model (Video_reconstructions/<WxH>/<stem>/"
            "final), written by the video localization step",
        )
    try:
        reconstruction = pycolmap.Reconstruction(str(path))
    except Exception as error:  # pycolmap raises plain exceptions for unreadable models
        raise RdcError(
            f"cannot read this COLMAP model ({error})",
            path=path,
            fix="the folder must hold cameras, images (and points3D) files in COLMAP's "
            "binary or text format",
        ) from error
    cameras: dict[int, CameraInfo] = {}
    for camera_id, camera in reconstruction.cameras.items():
        cameras[camera_id] = CameraInfo(
            model=camera.model_name,
            width=int(camera.width),
            height=int(camera.height),
            params=tuple(float(p) for p in camera.params),
            focal_idxs=tuple(int(i) for i in camera.focal_length_idxs()),
            pp_idxs=tuple(int(i) for i in camera.principal_point_idxs()),
        )
    images: dict[str, ModelImage] = {}
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        images[image.name] = ModelImage(
            name=image.name,
            camera=cameras[image.camera_id],
            camera_id=int(image.camera_id),
            cam_from_world=np.asarray(image.cam_from_world().matrix(), dtype=np.float64),
        )
    return images


def depth_file(depth_dir: Path, image_name: str, *, compressed: bool = False) -> Path | None:
    """The raw depth map of the frame `image_name` in `depth_dir`, or None if there is none.

    `<depth_dir>/<file name>.gz` is preferred to the uncompressed `<depth_dir>/<file name>`.
    With `compressed` (the original's `convert_dataset.py --compressed`: the ground truth was
    written with `--compress_depth_maps`), only the `.gz` map is taken, and an uncompressed
    one without it raises `RdcError`.
    """
    file_name = Path(image_name).name
    gzipped, raw = depth_dir / f"{file_name}.gz", depth_dir / file_name
    if compressed and not gzipped.is_file() and raw.is_file():
        raise RdcError(
            "this depth map is not gzip-compressed (no .gz file), but --compressed was given",
            path=raw,
            fix="leave --compressed out (either form is then read), or gzip the map to "
            f"{gzipped.name}",
        )
    for candidate in (gzipped, raw):
        if candidate.is_file():
            return candidate
    return None


def read_frame_table(path: Path) -> pd.DataFrame:
    """The video's frames: `image_path`, `frame` (1-based), `time` (us, nan when absent).

    Sorted by frame. Raises `RdcError` on a missing file or a missing `image_path` column.
    """
    import pandas as pd  # not at module level: frame workers import this module

    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "the metadata file does not exist",
            path=path,
            fix="give --metadata_path the video's metadata.csv, written when its frames "
            "were extracted (step 3)",
        )
    try:
        table = pd.read_csv(path)
    except (ValueError, pd.errors.ParserError) as error:
        raise RdcError(
            f"cannot read this CSV ({error})", path=path, fix="check the file's CSV syntax"
        ) from error
    if "image_path" not in table.columns:
        raise RdcError(
            f"no image_path column (columns: {', '.join(map(str, table.columns))})",
            path=path,
            fix="the metadata CSV needs an image_path column with each frame's path relative "
            "to the image root, like the final model's image names",
        )
    if "frame" in table.columns:
        frames = pd.to_numeric(table["frame"], errors="coerce")
        if frames.isna().any():
            raise RdcError(
                "the frame column has empty or non-numeric values",
                path=path,
                fix="frame must be the 1-based frame index of every row",
            )
        frames = frames.astype(int)
    else:
        frames = pd.Series(np.arange(1, len(table) + 1), index=table.index)
    times = (
        pd.to_numeric(table["time"], errors="coerce")
        if "time" in table.columns
        else pd.Series(np.nan, index=table.index)
    )
    result = pd.DataFrame(
        {
            "image_path": table["image_path"].astype(str),
            "frame": frames,
            "time": times.astype(float),
        }
    )
    if result["image_path"].duplicated().any():
        duplicate = result["image_path"][result["image_path"].duplicated()].iloc[0]
        raise RdcError(
            f"image_path {duplicate} appears more than once",
            path=path,
            fix="one row per frame",
        )
    return result.sort_values("frame", kind="stable").reset_index(drop=True)


def read_frame_list(path: Path | None) -> list[str]:
    """Non-empty lines of a frame list (e.g. interpolated frames); empty when `path` is None."""
    if path is None:
        return []
    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "the frame list does not exist",
            path=path,
            fix="give the interpolated frames list written by the trajectory filtering, or "
            "leave the option out",
        )
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def frames_per_second(times_us: NDArray[np.float64], default: float = 30.0) -> float:
    """The framerate from timestamps in microseconds (median step), `default` if unknown."""
    steps = np.diff(np.asarray(times_us, dtype=np.float64))
    steps = steps[np.isfinite(steps) & (steps > 0)]
    if steps.size == 0:
        return default
    return float(1e6 / np.median(steps))
