"""Reading and writing the truth files of a synthetic scene (`DIR/truth`, see the package doc)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from plyfile import PlyData, PlyElement

from rdc.errors import RdcError
from rdc.frames import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from rdc.synthetic.cameras import SyntheticCamera

F64 = NDArray[np.float64]

SCENE_JSON = "scene.json"
MESH_PLY = "mesh.ply"
PICTURES_TXT = "pictures.txt"
POSES_TXT = "cam_from_world.txt"
CAPTURE_TXT = "capture.txt"


def frame_stem(stem: str, frame: int) -> str:
    """`<stem>_<frame:05d>` (frame 1-based)."""
    return f"{stem}_{frame:05d}"


def write_poses(path: Path, names: list[str], cam_from_world_r: F64, cam_from_world_t: F64) -> None:
    """One line per pose: `name qw qx qy qz tx ty tz` (`cam_from_world`, world frame)."""
    q = matrix_to_quat_wxyz(cam_from_world_r)
    lines = []
    for name, qi, ti in zip(names, q, cam_from_world_t, strict=True):
        values = " ".join(repr(float(v)) for v in (*qi, *ti))
        lines.append(f"{name} {values}\n")
    path.write_text("".join(lines))


def write_capture_frames(path: Path, times_s: F64, gains: F64, samples: list[int]) -> None:
    """A real capture's frames (`rdc.synthetic.capture`): `frame time_s gain_r gain_g gain_b
    samples` (the frame's time, its red, green and blue gains, its blur's sub-samples)."""
    lines = ["# frame time_s gain_r gain_g gain_b samples\n"]
    for i, (t, g, k) in enumerate(zip(times_s, gains, samples, strict=True)):
        lines.append(f"{i + 1} {float(t)!r} {float(g[0])!r} {float(g[1])!r} {float(g[2])!r} {k}\n")
    path.write_text("".join(lines))


def read_poses(path: Path) -> tuple[list[str], F64, F64]:
    """Inverse of `write_poses`: names, rotations (N, 3, 3), translations (N, 3)."""
    names: list[str] = []
    values: list[list[float]] = []
    for line in path.read_text().splitlines():
        if line.strip():
            parts = line.split()
            names.append(parts[0])
            values.append([float(v) for v in parts[1:8]])
    if not values:
        raise RdcError("no poses in the file", path=path, fix="regenerate the synthetic scene")
    arr = np.array(values, dtype=np.float64)
    return names, quat_wxyz_to_matrix(arr[:, :4]), arr[:, 4:7]


def write_mesh_ply(path: Path, triangles: F64, material: NDArray[np.uint8]) -> None:
    """The scene's triangles (world frame, float32) with a `material` per face, binary PLY."""
    n = len(triangles)
    vertices = np.empty(3 * n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    flat = triangles.reshape(-1, 3)
    vertices["x"], vertices["y"], vertices["z"] = flat[:, 0], flat[:, 1], flat[:, 2]
    faces = np.empty(n, dtype=[("vertex_indices", "i4", (3,)), ("material", "u1")])
    faces["vertex_indices"] = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    faces["material"] = material
    PlyData(
        [PlyElement.describe(vertices, "vertex"), PlyElement.describe(faces, "face")],
        comments=["rdc synthetic scene, world frame (system minus centroid), metres"],
    ).write(str(path))


def read_mesh_ply(path: Path) -> NDArray[np.float32]:
    """Triangles (N, 3, 3) float32 of `write_mesh_ply`'s file."""
    ply = PlyData.read(str(path))
    v = ply["vertex"]
    xyz = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float32)
    faces = np.stack(ply["face"]["vertex_indices"]).astype(np.int64)
    return xyz[faces]


@dataclass
class VideoTruth:
    """One video's truth."""

    stem: str
    folder: Path
    """`truth/<stem>`."""
    camera: SyntheticCamera
    frames: list[int]
    cam_from_world_r: F64
    cam_from_world_t: F64
    has_depth: bool
    info: dict[str, Any]

    def depth_path(self, frame: int) -> Path:
        """`truth/<stem>/<stem>_<frame:05d>.npy`."""
        return self.folder / f"{frame_stem(self.stem, frame)}.npy"

    def depth(self, frame: int) -> NDArray[np.float32]:
        """True z-depth (H, W), metres, `inf` on sky."""
        return np.load(self.depth_path(frame))


@dataclass
class SceneTruth:
    """`truth/scene.json` and the files it points to."""

    root: Path
    scene: dict[str, Any]

    @property
    def centroid(self) -> F64:
        """(3,) system coordinates of the world frame's origin."""
        return np.asarray(self.scene["centroid"], dtype=np.float64)

    @property
    def video_stems(self) -> list[str]:
        """Every video in the scene, in scene.json order."""
        return list(self.scene["videos"])

    def video(self, stem: str) -> VideoTruth:
        """The truth of video `stem`."""
        try:
            info = self.scene["videos"][stem]
        except KeyError:
            raise RdcError(f"no video {stem!r} in the truth", path=self.root / SCENE_JSON) from None
        folder = self.root / stem
        names, r, t = read_poses(folder / POSES_TXT)
        return VideoTruth(
            stem=stem,
            folder=folder,
            camera=SyntheticCamera.from_json(info),
            frames=[int(n) for n in names],
            cam_from_world_r=r,
            cam_from_world_t=t,
            has_depth=bool(info["depth"]),
            info=info,
        )

    def pictures(self) -> tuple[list[str], F64, F64]:
        """Picture paths (relative to `Input/Pictures`) and their true `cam_from_world`."""
        return read_poses(self.root / PICTURES_TXT)

    def picture_camera(self, folder: str) -> SyntheticCamera:
        """The camera of a picture leaf folder (relative to `Input/Pictures`)."""
        return SyntheticCamera.from_json(self.scene["pictures"][folder])


def load_truth(truth_dir: Path | str) -> SceneTruth:
    """Open `truth_dir` (the `truth` folder of a synthetic scene)."""
    root = Path(truth_dir)
    path = root / SCENE_JSON
    if not path.is_file():
        raise RdcError(
            "not the truth folder of a synthetic scene (no scene.json)",
            path=root,
            fix="give DIR/truth of `python -m rdc.cli.synthetic --out DIR`",
        )
    return SceneTruth(root=root, scene=json.loads(path.read_text()))
