"""A smooth drone-like video trajectory, as arrays and as a COLMAP model with its metadata."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
from scipy.spatial.transform import Rotation

FPS = 30.0


def truth_trajectory(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), camera centres (m) and cam_from_world quaternions (xyzw) of a smooth flight."""
    t = np.arange(n) / FPS
    centres = np.stack([6 * np.sin(0.4 * t), 2.5 * t, 12 + 0.5 * np.cos(0.7 * t)], axis=1)
    world_from_cam = Rotation.from_euler(
        "zyx", np.stack([0.25 * t, 0.08 * np.sin(t), np.pi / 2 + 0.3 + 0.04 * t], axis=1)
    )
    return t, centres, world_from_cam.inv().as_quat()


@dataclass
class VideoModel:
    folder: Path
    metadata_path: Path
    rec: pycolmap.Reconstruction
    names: list[str]
    centres: np.ndarray
    quats: np.ndarray


def make_video_model(
    folder: Path, n: int = 120, missing: tuple[int, ...] = (), others: int = 3
) -> VideoModel:
    """A model with the video's `n` frames (minus `missing`) and `others` unrelated pictures."""
    t, centres, quats = truth_trajectory(n)
    rec = pycolmap.Reconstruction()
    camera = pycolmap.Camera(
        model="PINHOLE", width=320, height=240, params=[250.0, 250.0, 160.0, 120.0], camera_id=1
    )
    rec.add_camera_with_trivial_rig(camera)
    other_camera = pycolmap.Camera(
        model="SIMPLE_RADIAL", width=400, height=300, params=[300.0, 200, 150, 0.01], camera_id=2
    )
    rec.add_camera_with_trivial_rig(other_camera)
    names = [f"Videos/320x240/clip/clip_{i + 1:05d}.jpg" for i in range(n)]
    for i in range(n):
        if i in missing:
            continue
        rotation = pycolmap.Rotation3d(quats[i])
        pose = pycolmap.Rigid3d(rotation, -(rotation.matrix() @ centres[i]))
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=names[i], camera_id=1, image_id=100 + i), pose
        )
    for j in range(others):
        rotation = pycolmap.Rotation3d(np.array([0.0, 0.0, 0.0, 1.0]))
        pose = pycolmap.Rigid3d(rotation, np.array([float(j), 0.0, 0.0]))
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=f"Individual_pictures/p{j}.jpg", camera_id=2, image_id=1 + j), pose
        )
    folder.mkdir(parents=True, exist_ok=True)
    rec.write_text(folder)
    metadata = pd.DataFrame(
        {
            "image_path": names,
            "frame": np.arange(1, n + 1),
            "time": np.round(t * 1e6).astype(np.int64),
            "db_id": 100 + np.arange(n),
            "camera_id": 1,
        }
    )
    metadata_path = folder.parent / "metadata.csv"
    metadata.sample(frac=1.0, random_state=0).to_csv(metadata_path, index=False)  # any order
    return VideoModel(folder, metadata_path, rec, names, centres, quats)
