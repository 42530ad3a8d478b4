"""The original's per-video lidar registration, measured (issue 39, item 3).

With `--triangulate`, the original triangulates each video's final model, registers those
points onto the lidar (pcl_util's registration) and writes the video's own
`final/matrix.txt`, which its ground truth then uses instead of the global registration.
rdc's `--triangulate` re-triangulates each chunk of a video's frames (step 6) and keeps
the one registration of step 8. This benchmark measures what the original's per-video
registration would change: on a demo run with `--triangulate` (run here, or given with
`--demo`), each video's points (the `full` model's points seen by two of its frames or
more) are registered onto the aligned lidar by rdc's ICP with scale (step 8's), the
video's final model is moved by that correction in a copy of the demo, steps 10 and 11
are run again there, and both datasets are scored against the truth.

Printed as one JSON object: per video, its points, the correction (scale, shift, turn),
the ICP's inliers and RMS residual; and the scores (overall and per video) without and
with the corrections.

Usage: `python benchmarks/video_registration.py [--preset tiny|small] [--seed N] [--out DIR]`
or `--demo DIR` (a finished `python main_pipeline.py --demo DIR --triangulate`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import _common
import numpy as np
import pycolmap

from rdc.demo import DemoFolders, demo_options, run_demo
from rdc.formats.colmap_model import read_model, write_model
from rdc.formats.meshlab import load_project_cloud
from rdc.lidar.icp import IcpOptions, icp
from rdc.options import PipelineOptions
from rdc.synthetic.evaluate import evaluate

MIN_VIEWS = 2
"""A point is the video's when at least this many of its frames see it."""


def video_points(full: pycolmap.Reconstruction, names: set[str]) -> np.ndarray:
    """(N, 3) the points of `full` seen by at least `MIN_VIEWS` of the images `names`."""
    ids = {image_id for image_id, image in full.images.items() if image.name in names}
    return np.array(
        [
            point.xyz
            for point in full.points3D.values()
            if sum(e.image_id in ids for e in point.track.elements) >= MIN_VIEWS
        ]
    ).reshape(-1, 3)


def move_frames(rec: pycolmap.Reconstruction, similarity: np.ndarray) -> None:
    """Move every frame of `rec` by `similarity` (x' = s Q x + T): centres mapped, rotations
    turned, so that each camera sees the moved world as it saw the old one."""
    scale = float(np.cbrt(np.linalg.det(similarity[:3, :3])))
    turn, shift = similarity[:3, :3] / scale, similarity[:3, 3]
    for frame in rec.frames.values():
        matrix = np.asarray(frame.rig_from_world.matrix())
        rotation, centre = matrix[:, :3], -matrix[:, :3].T @ matrix[:, 3]
        moved_rotation = rotation @ turn.T
        moved_centre = scale * turn @ centre + shift
        frame.rig_from_world = pycolmap.Rigid3d(
            pycolmap.Rotation3d(moved_rotation), -moved_rotation @ moved_centre
        )


def _correction(similarity: np.ndarray) -> dict[str, Any]:
    scale = float(np.cbrt(np.linalg.det(similarity[:3, :3])))
    cosine = (np.trace(similarity[:3, :3] / scale) - 1) / 2
    return {
        "scale": round(scale, 6),
        "shift_m": [round(float(v), 4) for v in similarity[:3, 3]],
        "turn_deg": round(float(np.degrees(np.arccos(np.clip(cosine, -1, 1)))), 4),
    }


def register_videos(root: Path, apply: bool) -> dict[str, Any]:
    """Each video of the demo in `root` registered by its own points; with `apply`, its
    final model moved by the correction (in place)."""
    folders = DemoFolders(root)
    raw_models = folders.raw_output / "models"
    lidar = load_project_cloud(folders.workspace / "aligned.mlp").xyz.astype(np.float64)
    options = replace(IcpOptions(), with_scale=True, max_normal_angle_deg=None)
    out = {}
    for final in sorted(raw_models.glob("*/*/final")):
        video = final.parent
        names = {image.name for image in read_model(final).images.values()}
        points = video_points(read_model(video / "full"), names)
        result = icp(points, lidar, options=options)
        out[f"{video.parent.name}/{video.name}"] = {
            "points": len(points),
            **_correction(result.target_from_source),
            "inliers": round(result.inlier_fraction, 4),
            "rms_residual_m": round(result.rms_residual_m, 4),
        }
        if apply:
            rec = read_model(final)
            move_frames(rec, result.target_from_source)
            write_model(rec, final, "txt")
    return out


def _scores(scores: dict[str, Any]) -> dict[str, Any]:
    keys = ("frames_with_depth", "abs_rel_median", "outlier_rate", "ate_rmse_m", "scale_error")
    return {
        "overall": {k: scores["overall"][k] for k in keys},
        "videos": {v: {k: m[k] for k in keys} for v, m in scores["videos"].items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _common.add_scene_options(parser, "tiny", "keep the demo and its registered copy here")
    parser.add_argument("--demo", type=Path, default=None, help="a finished --triangulate demo")
    args = parser.parse_args()
    with _common.work_folder(args.out, "rdc_video_registration_") as out:
        demo = args.demo
        if demo is None:
            demo = out / "demo"
            with contextlib.redirect_stdout(sys.stderr):
                run_demo(demo, PipelineOptions(triangulate=True), args.preset, args.seed)
        folders = DemoFolders(demo.resolve())
        before = evaluate(folders.truth, folders.converted_output / "dataset")
        copy = out / "registered"
        if copy.exists():
            shutil.rmtree(copy)
        for name in ("scene", "workspace", "raw_output"):
            shutil.copytree(demo / name, copy / name, symlinks=True)
        videos = register_videos(copy, apply=True)
        moved = DemoFolders(copy.resolve())
        options = replace(
            demo_options(PipelineOptions(triangulate=True), moved),
            begin_step=10,
            resume_work=False,
            quiet=True,
        )
        from rdc.pipelines.main import run_pipeline

        with contextlib.redirect_stdout(sys.stderr):
            run_pipeline(options, lidar=True)
        after = evaluate(moved.truth, moved.converted_output / "dataset")
    report = {
        "demo": str(demo),
        "videos": videos,
        "global_registration": _scores(before),
        "per_video_registration": _scores(after),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
