"""A small run written by hand for the report's tests: real files of each kind, each with a
known answer (states, distances, densities, residuals).

One video `64x48/v` of 10 frames: frames 1 to 8 in its final model (pycolmap's synthetic
dataset, renamed), frame 3 interpolated, 9 and 10 not registered. `matrix_thorough.txt`
is the similarity `SCALE`, `SHIFT`; the telemetry is the registered centres moved by
`TELEMETRY_OFFSET_M`. Depth maps (64 x 48) of frame k have their first 4 k rows finite,
for the localized frames. The lidar is a 0.1 m grid of the plane z = 0; the
reconstruction's cloud lies `RESIDUAL_M` above it once registered. Markers of steps 1 to
6 (7 to 11 not done), a log with warnings and a two-line error, and a second video
`64x48/w` that step 6 could not localize.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap

from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.depth_maps import write_depth_gz
from rdc.formats.meshlab import create_project
from rdc.layout import Layout
from rdc.pipelines import PIPELINE_STEPS
from rdc.steps import Marker

WIDTH, HEIGHT = 64, 48
FRAMES = 10
IN_MODEL = 8
INTERPOLATED_FRAME = 3
SCALE = 2.0
SHIFT = np.array([1.0, 2.0, 3.0])
TELEMETRY_OFFSET_M = np.array([0.5, 0.0, 0.0])
RESIDUAL_M = 0.1
LOCALIZED_STEP = 6
"""The last step with a marker."""
LOG_LINES = """\
2026-01-02 10:00:00,001 WARNING rdc.steps: step 1: Lidar point cloud preparation
2026-01-02 10:00:01,002 DEBUG   rdc.external.pycolmap: not shown
2026-01-02 10:00:02,003 WARNING rdc.sfm.localization: v: 8 of 10 frames localized
2026-01-02 10:00:03,004 ERROR   rdc.sfm.localization: w: only 2 of 10 frames localized
second line of the error
"""


def frame_path(stem: str, frame: int) -> str:
    return f"Videos/{WIDTH}x{HEIGHT}/{stem}/{stem}_{frame:05d}.jpg"


@dataclass(frozen=True)
class SmallRun:
    root: Path
    layout: Layout
    log: Path
    centres: np.ndarray
    """(IN_MODEL, 3) camera centres of the final model, reconstruction frame."""

    @property
    def matrix(self) -> np.ndarray:
        matrix = np.eye(4)
        matrix[:3, :3] *= SCALE
        matrix[:3, 3] = SHIFT
        return matrix


def _model(path: Path) -> np.ndarray:
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_cameras_per_rig=1, num_frames_per_rig=IN_MODEL, num_points3D=50,
        camera_width=WIDTH, camera_height=HEIGHT,
    )  # fmt: skip
    reconstruction = pycolmap.synthesize_dataset(options)
    images = sorted(reconstruction.images.values(), key=lambda image: image.image_id)
    for k, image in enumerate(images, start=1):
        image.name = frame_path("v", k)
    path.mkdir(parents=True)
    reconstruction.write(str(path))
    return np.array([image.projection_center() for image in images])


def _markers(layout: Layout) -> None:
    folder = layout.workspace.state / "steps"
    folder.mkdir(parents=True)
    for step in PIPELINE_STEPS[:LOCALIZED_STEP]:
        marker = Marker(
            step=step.number, key=step.key, options={"SOR": [10, 6], "lowfps": 1}, inputs="",
            upstream="", outputs=[], started=1.7e9 + step.number, duration_s=float(step.number),
        )  # fmt: skip
        (folder / f"{step.marker_name}.json").write_text(marker.dumps())


def write_small_run(root: Path) -> SmallRun:
    """Write the run described in the module docstring under `root`."""
    layout = Layout.from_folders(root / "in", root / "ws", root / "raw", root / "conv")
    workspace, raw = layout.workspace, layout.raw
    resolution = f"{WIDTH}x{HEIGHT}"
    models = workspace.video_workspace(resolution, "v")
    centres = _model(models.final_model)
    models.interpolated_frames.write_text(frame_path("v", INTERPOLATED_FRAME) + "\n")
    registered = centres * SCALE + SHIFT
    frames = workspace.video_folder(resolution, "v")
    frames.root.mkdir(parents=True)
    lines = ["frame,time,image_path,x,y,z,location_valid"]
    for k in range(1, FRAMES + 1):
        x, y, z = registered[k - 1] + TELEMETRY_OFFSET_M if k <= IN_MODEL else (np.nan,) * 3
        lines.append(f"{k},{(k - 1) * 33333},{frame_path('v', k)},{x},{y},{z},{int(k <= IN_MODEL)}")
    frames.metadata.write_text("\n".join(lines) + "\n")
    info = {"stem": "v", "resolution": resolution, "width": WIDTH, "height": HEIGHT,
            "fps": 30.0, "frames": FRAMES, "kind": "csv", "source": "v.mp4"}  # fmt: skip
    frames.info.write_text(json.dumps(info))
    for k in range(1, IN_MODEL + 1):
        if k == INTERPOLATED_FRAME:
            continue
        depth = np.full((HEIGHT, WIDTH), np.inf, dtype=np.float32)
        depth[: 4 * k] = 10.0
        write_depth_gz(raw.video_depth("v") / f"v_{k:05d}.jpg.gz", depth)
    workspace.video_folder(resolution, "w").root.mkdir(parents=True)
    workspace.videos_not_localized.write_text(
        json.dumps({f"{resolution}/w": "only 2 of 10 frames localized"})
    )
    # the lidar, a plane; the reconstruction RESIDUAL_M above it once registered
    grid = np.stack(np.meshgrid(np.arange(0, 4, 0.1), np.arange(0, 4, 0.1)), -1).reshape(-1, 2)
    plane = np.column_stack([grid, np.zeros(len(grid))])
    write_ply(workspace.lidar / "scan.ply", PointCloud(plane.astype(np.float32)))
    create_project(workspace.lidar_mlp, [workspace.lidar / "scan.ply"])
    above = plane[::7] + np.array([0.0, 0.0, RESIDUAL_M])
    matrix = np.eye(4)
    matrix[:3, :3] *= SCALE
    matrix[:3, 3] = SHIFT
    np.savetxt(workspace.matrix_thorough, matrix)
    write_ply(workspace.georef_dense_ply, PointCloud(((above - SHIFT) / SCALE).astype(np.float32)))
    _markers(layout)
    log = root / "run.log"
    log.write_text(LOG_LINES)
    return SmallRun(root, layout, log, centres)


def add_lidar_normals(run: SmallRun) -> None:
    """Step 9's `lidar_with_normals.ply`: the lidar in the reconstruction's frame, normals up."""
    workspace = run.layout.workspace
    grid = np.stack(np.meshgrid(np.arange(0, 4, 0.1), np.arange(0, 4, 0.1)), -1).reshape(-1, 2)
    plane = np.column_stack([grid, np.zeros(len(grid))])
    normals = np.tile(np.float32([0, 0, 1]), (len(plane), 1))
    cloud = PointCloud(((plane - SHIFT) / SCALE).astype(np.float32), normals=normals)
    write_ply(workspace.lidar_with_normals, cloud)
