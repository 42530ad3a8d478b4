"""Write a converted dataset (docs/formats.md, "Converted dataset") straight from a scene's truth.

A perfect pipeline's output: for tests of the evaluator here and as a stand-in
input for tests of later stages. Depth can be downscaled by an integer factor
(block minimum over finite values, like the pipeline); the frames' JPEGs are
written only when the scene's `Input` folder is given.
"""

from __future__ import annotations

import logging
from pathlib import Path

import av
import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from rdc.fsutil import atomic_path
from rdc.synthetic.truth import VideoTruth, frame_stem, load_truth

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]


def block_min(depth_m: NDArray[np.floating], factor: int) -> NDArray[np.float32]:
    """Downscale a depth map by an integer `factor`: minimum of the finite depths of each block.

    A block with no finite depth is `inf`. Rows and columns beyond a whole
    number of blocks are dropped.
    """
    if factor < 1:
        raise ValueError(f"{factor=} but expected an integer >= 1")
    d = np.asarray(depth_m, dtype=np.float32)
    d = np.where(np.isnan(d), np.float32(np.inf), d)
    if factor == 1:
        return d
    h, w = d.shape[0] // factor, d.shape[1] // factor
    blocks = d[: h * factor, : w * factor].reshape(h, factor, w, factor)
    return blocks.min(axis=(1, 3))


def first_cam_from_cam(cam_from_world_r: F64, cam_from_world_t: F64) -> F64:
    """(N, 3, 4) poses `first_cam_from_cam_i` (KITTI), the first pose being the reference."""
    r1, t1 = cam_from_world_r[0], cam_from_world_t[0]
    centres = -np.einsum("nji,nj->ni", cam_from_world_r, cam_from_world_t)
    rotation = r1 @ np.swapaxes(cam_from_world_r, 1, 2)
    translation = centres @ r1.T + t1
    return np.concatenate([rotation, translation[:, :, None]], axis=2)


def _decoded_frames(video_path: Path) -> list[NDArray[np.uint8]]:
    with av.open(str(video_path)) as container:
        return [
            np.asarray(f.to_ndarray(format="rgb24"), np.uint8) for f in container.decode(video=0)
        ]


def write_video_dataset(
    video: VideoTruth,
    folder: Path,
    downscale: int = 1,
    video_path: Path | None = None,
) -> Path:
    """Write one video's converted-dataset folder from its truth (atomically)."""
    camera = video.camera.scaled(downscale)
    poses = first_cam_from_cam(video.cam_from_world_r, video.cam_from_world_t)
    fx, fy, cx, cy = camera.params
    fps = float(video.info.get("fps", 30))
    frames_rgb = _decoded_frames(video_path) if video_path is not None else None
    with atomic_path(folder) as tmp:
        tmp.mkdir(parents=True)
        rows = []
        for k, frame in enumerate(video.frames):
            name = frame_stem(video.stem, frame)
            np.save(tmp / f"{name}.npy", block_min(video.depth(frame), downscale))
            if frames_rgb is not None:
                image = cv2.resize(
                    frames_rgb[frame - 1],
                    (camera.width, camera.height),
                    interpolation=cv2.INTER_AREA,
                )
                cv2.imwrite(str(tmp / f"{name}.jpg"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            pose = poses[k].ravel()
            time_us = round((frame - 1) * 1e6 / fps)
            row = [f"{name}.jpg", str(frame), str(time_us), "1", "0", "1", camera.model]
            row += [str(camera.width), str(camera.height)]
            row += [repr(float(v)) for v in (fx, fy, cx, cy)]
            rows.append(",".join(row + [repr(float(v)) for v in pose]))
        pose_columns = [f"pose{i}{j}" for i in range(3) for j in range(4)]
        header = [
            "image_path", "frame", "time", "registered", "interpolated", "camera_id",
            "camera_model", "width", "height", "fx", "fy", "cx", "cy",
        ]  # fmt: skip
        (tmp / "metadata.csv").write_text(
            ",".join(header + pose_columns) + "\n" + "\n".join(rows) + "\n"
        )
        (tmp / "poses.txt").write_text(
            "".join(" ".join(repr(float(v)) for v in p.ravel()) + "\n" for p in poses)
        )
        k_matrix = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        np.savetxt(tmp / "intrinsics.txt", k_matrix)
        camera_yaml = {
            "model": camera.model,
            "params": [float(p) for p in camera.params],
            "width": camera.width,
            "height": camera.height,
        }
        (tmp / "camera.yaml").write_text(yaml.safe_dump(camera_yaml, sort_keys=False))
        (tmp / "interpolated.txt").write_text("")
        (tmp / "not_registered.txt").write_text("")
    return folder


def write_dataset_from_truth(
    truth_dir: Path | str,
    out_dir: Path | str,
    *,
    downscale: int = 1,
    videos: list[str] | None = None,
    input_dir: Path | str | None = None,
) -> Path:
    """Write `out_dir/<W>x<H>/<stem>/` for every video with truth depth (or those in `videos`).

    `<W>x<H>` is the video's full resolution. With `input_dir` (the scene's
    `Input`), the frames are decoded and written as JPEGs resized like the depth.
    """
    truth = load_truth(truth_dir)
    out = Path(out_dir)
    stems = (
        videos
        if videos is not None
        else [s for s in truth.video_stems if truth.scene["videos"][s]["depth"]]
    )
    for stem in stems:
        video = truth.video(stem)
        resolution = f"{video.camera.width}x{video.camera.height}"
        video_path = Path(input_dir) / str(video.info["path"]) if input_dir is not None else None
        write_video_dataset(video, out / resolution / stem, downscale, video_path)
        logger.info("dataset of %s written (downscale %d)", stem, downscale)
    return out
