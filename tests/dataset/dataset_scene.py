"""A tiny converted-dataset scene written by the tests: model, raw depth, frames, metadata.

The scene is laid out as the pipeline leaves it before step 11 (`rdc.layout`):
`Raw_output/models/32x24/vid1/final` (a PINHOLE model of 10 frames on a known
trajectory, frame 4 not localized), `Raw_output/ground_truth_depth/vid1` (gzip raw
depth, frame 8 uncompressed), `occlusion_depth/vid1`, the frames and `metadata.csv` in
`Raw_output/COLMAP_img_root/Videos/32x24/vid1`, `interpolated_frames.txt` (frame 6)
and `Workspace/matrix_thorough.txt` (a similarity of scale 2).
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pycolmap

from rdc.dataset.convert import ConversionOptions, VideoSources, convert_into_dataset
from rdc.layout import Layout

WIDTH, HEIGHT = 32, 24
FOCAL, CX, CY = 30.0, 16.0, 12.0
N_FRAMES = 10
NOT_REGISTERED = 4
INTERPOLATED = 6
UNCOMPRESSED = 8
SCALE = 2.0
RESOLUTION, STEM = f"{WIDTH}x{HEIGHT}", "vid1"
SKY_ROWS = 5
"""Rows 0-4 of every depth map have no ground truth (inf)."""


def rotation_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def centre(frame: int) -> np.ndarray:
    """Camera centre of `frame` (1-based) in the reconstruction frame (its units)."""
    return np.array([0.1 * frame, 0.0, 0.5 * frame])


def cam_from_world(frame: int) -> np.ndarray:
    """4x4 pose of `frame` in the reconstruction frame."""
    r = rotation_y(0.02 * frame)
    pose = np.eye(4)
    pose[:3, :3] = r
    pose[:3, 3] = -r @ centre(frame)
    return pose


def true_depth(frame: int) -> np.ndarray:
    """Raw depth map (float32 H x W, metres): a plane at 5 + 0.1 frame, a 3 m pixel, a hole."""
    depth = np.full((HEIGHT, WIDTH), 5.0 + 0.1 * frame, dtype=np.float32)
    depth[:SKY_ROWS] = np.inf
    depth[12, 12] = 3.0
    depth[10, 10] = 0.0  # no ground truth either
    return depth


def image_name(frame: int) -> str:
    return f"Videos/{RESOLUTION}/{STEM}/{STEM}_{frame:05d}.jpg"


@dataclass(frozen=True)
class TinyScene:
    root: Path
    layout: Layout

    @property
    def final_model(self) -> Path:
        return self.layout.raw.video_models(RESOLUTION, STEM).final_model

    @property
    def depth_dir(self) -> Path:
        return self.layout.raw.video_depth(STEM)

    @property
    def occlusion_dir(self) -> Path:
        return self.layout.raw.video_occlusion_depth(STEM)

    @property
    def images_root(self) -> Path:
        return self.layout.raw.colmap_img_root

    @property
    def metadata(self) -> Path:
        return self.layout.raw.video_folder(RESOLUTION, STEM).metadata

    @property
    def interpolated_list(self) -> Path:
        return self.layout.raw.video_models(RESOLUTION, STEM).interpolated_frames

    @property
    def registration(self) -> Path:
        return self.layout.workspace.matrix_thorough

    @property
    def dataset_root(self) -> Path:
        return self.layout.converted.dataset

    @property
    def video_dataset(self) -> Path:
        return self.layout.converted.video_dataset(RESOLUTION, STEM)

    @property
    def visualization(self) -> Path:
        return self.layout.converted.video_visualization(RESOLUTION, STEM)


def _write_depth(path: Path, depth: np.ndarray, compress: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = depth.astype(np.float32).tobytes()
    if compress:
        with gzip.open(f"{path}.gz", "wb") as f:
            f.write(data)
    else:
        path.write_bytes(data)


def write_tiny_scene(root: Path) -> TinyScene:
    layout = Layout.from_folders(root / "Input", root / "ws", root / "raw", root / "converted")
    scene = TinyScene(root, layout)
    rng = np.random.default_rng(0)

    reconstruction = pycolmap.Reconstruction()
    camera = pycolmap.Camera.create_from_model_name(1, "PINHOLE", FOCAL, WIDTH, HEIGHT)
    reconstruction.add_camera_with_trivial_rig(camera)
    for frame in range(1, N_FRAMES + 1):
        name = image_name(frame)
        path = scene.images_root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), rng.integers(0, 255, (HEIGHT, WIDTH, 3), dtype=np.uint8))
        if frame == NOT_REGISTERED:
            continue
        image = pycolmap.Image(name=name, camera_id=1, image_id=frame)
        reconstruction.add_image_with_trivial_frame(
            image, pycolmap.Rigid3d(cam_from_world(frame)[:3])
        )
        file_name = Path(name).name
        _write_depth(scene.depth_dir / file_name, true_depth(frame), frame != UNCOMPRESSED)
        # the occluders: the plane, 1 m behind the points (the 3 m pixel and the hole have
        # none of their own, so they empty no neighbouring block: see `checked_block_min`)
        occlusion = true_depth(frame) + 1
        occlusion[12, 12] = occlusion[10, 10] = occlusion[12, 13]
        _write_depth(scene.occlusion_dir / file_name, occlusion, True)
    scene.final_model.mkdir(parents=True)
    reconstruction.write_binary(str(scene.final_model))

    pd.DataFrame(
        {
            "image_path": [image_name(f) for f in range(1, N_FRAMES + 1)],
            "frame": range(1, N_FRAMES + 1),
            "time": [round((f - 1) * 1e6 / 30) for f in range(1, N_FRAMES + 1)],
            "camera_model": "PINHOLE",
        }
    ).to_csv(scene.metadata, index=False)
    scene.interpolated_list.write_text(image_name(INTERPOLATED) + "\n")

    similarity = np.eye(4)
    angle = 0.3
    similarity[:3, :3] = SCALE * np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    similarity[:3, 3] = (5.0, -3.0, 1.0)
    scene.registration.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(scene.registration, similarity)
    return scene


def expected_pose(frame: int) -> np.ndarray:
    """`first_cam_from_cam_i` (4x4, metres) of `frame`; frame 1 is the first localized."""
    relative = cam_from_world(1) @ np.linalg.inv(cam_from_world(frame))
    relative[:3, 3] *= SCALE
    return relative


def sources(scene: TinyScene, **changes: object) -> VideoSources:
    """The conversion inputs of `scene`, with `changes` (VideoSources fields)."""
    values: dict[str, object] = dict(
        final_model=scene.final_model,
        depth_dir=scene.depth_dir,
        images_root=scene.images_root,
        metadata_path=scene.metadata,
        occlusion_dir=scene.occlusion_dir,
        interpolated_frames_list=scene.interpolated_list,
        registration_matrix=scene.registration,
    )
    values.update(changes)
    return VideoSources(**values)  # type: ignore[arg-type]


def convert_tiny_scene(scene: TinyScene) -> TinyScene:
    """Convert `scene` with downscale 2 and an mp4 visualization."""
    convert_into_dataset(
        sources(scene),
        scene.dataset_root,
        scene.layout.converted.visualization,
        ConversionOptions(downscale=2, threads=1, video=True),
    )
    return scene
