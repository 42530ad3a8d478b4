"""The trajectory filter against the truth: which localized frames it rejects, with the
original's fixed thresholds and with thresholds from each video's own noise, and how far
those frames really are from their true poses (issue 35, item 3).

For each video of finished demos (`python main_pipeline.py --demo DIR`, or
`benchmarks/e2e.py --out DIR`), its localized frames before any filtering (the video's
frames of `Video_reconstructions/<WxH>/<stem>/full`) are filtered by each setting
(`rdc.sfm.trajectory.filter_trajectory`), and every frame's localized centre and rotation
are compared with the truth after one similarity alignment of the video's trajectory
(Umeyama, on every localized frame; the rotations by their own mean offset). Printed as
one JSON object: per video, the median
deviation from the first fit, and per setting the thresholds, the frames rejected, and the
true errors (centre, rotation) of the frames rejected against those of the frames kept
(median and 95th percentile): a filter that keeps right frames rejects frames whose true
error stands out.

Usage: `python benchmarks/trajectory_filter.py --demo DIR [DIR ...] [--multiples 3,5,8]`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import _common  # noqa: F401  (rdc importable from a checkout)
import numpy as np
from scipy.spatial.transform import Rotation

from rdc.formats.colmap_model import read_model
from rdc.layout import Layout
from rdc.media.metadata import read_video_metadata
from rdc.sfm.trajectory import FilterSettings, filter_trajectory
from rdc.sfm.video_model import extract_video
from rdc.synthetic import truth as truth_files
from rdc.synthetic.alignment import align_rotations, umeyama


def _localized(model_dir: Path, metadata_csv: Path) -> tuple[Any, np.ndarray, np.ndarray]:
    """The video's frame times (s), centres and `cam_from_world` quaternions (xyzw; NaN
    where not localized) in its `full` model."""
    metadata = read_video_metadata(metadata_csv)
    rec = extract_video(read_model(model_dir), metadata)
    by_name = {image.name: image for image in rec.images.values() if image.has_pose}
    n = len(metadata)
    centres, quats = np.full((n, 3), np.nan), np.full((n, 4), np.nan)
    for i, name in enumerate(metadata["image_path"]):
        image = by_name.get(name)
        if image is not None:
            centres[i] = image.projection_center()
            quats[i] = image.cam_from_world().rotation.quat
    return metadata["time"].to_numpy(dtype=np.float64) / 1e6, centres, quats


def _true_errors(
    truth_dir: Path, stem: str, centres: np.ndarray, quats: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the centre error (m) and rotation error (deg) after one similarity
    alignment of the localized trajectory onto the truth (NaN where not localized)."""
    _, rotations, translations = truth_files.read_poses(truth_dir / stem / truth_files.POSES_TXT)
    true_centres = -np.einsum("nji,nj->ni", rotations, translations)
    ok = np.isfinite(centres).all(axis=1)
    sim = umeyama(centres[ok], true_centres[ok])
    error_c = np.full(len(centres), np.nan)
    error_c[ok] = np.linalg.norm(sim.apply(centres[ok]) - true_centres[ok], axis=1)
    # the rotations aligned on their own (a straight flight leaves the centres' rotation
    # about its line free): the chordal mean of the world frames' offsets
    world_from_cam = Rotation.from_quat(quats[ok]).inv().as_matrix()
    true_world_from_cam = np.transpose(rotations[ok], (0, 2, 1))
    offset = align_rotations(true_world_from_cam, world_from_cam)
    aligned = Rotation.from_matrix(offset @ world_from_cam)
    error_r = np.full(len(centres), np.nan)
    error_r[ok] = np.degrees(
        (aligned.inv() * Rotation.from_matrix(true_world_from_cam)).magnitude()
    )
    return error_c, error_r


def _stats(values: np.ndarray) -> dict[str, float | None]:
    values = values[np.isfinite(values)]
    if not len(values):
        return {"median": None, "p95": None}
    return {
        "median": round(float(np.median(values)), 4),
        "p95": round(float(np.percentile(values, 95)), 4),
    }


def video_figures(
    layout: Layout, truth_dir: Path, key: str, settings: dict[str, FilterSettings]
) -> dict[str, Any]:
    resolution, stem = key.split("/")
    folder = layout.workspace.video_folder(resolution, stem)
    times, centres, quats = _localized(
        layout.workspace.video_workspace(resolution, stem).full_model, folder.metadata
    )
    error_c, error_r = _true_errors(truth_dir, stem, centres, quats)
    registered = np.isfinite(centres).all(axis=1)
    out: dict[str, Any] = {
        "frames": len(times),
        "registered": int(registered.sum()),
        "true_error_all": {"centre_m": _stats(error_c), "rotation_deg": _stats(error_r)},
    }
    for name, setting in settings.items():
        result = filter_trajectory(times, centres, quats, setting)
        rejected, kept = result.rejected, registered & ~result.rejected
        out[name] = {
            "threshold_m": round(result.threshold_t, 4),
            "threshold_deg": round(float(np.degrees(result.threshold_q)), 3),
            "rejected": int(rejected.sum()),
            "rejected_for_rotation": int(np.sum(result.rejected_for_rotation))
            if result.rejected_for_rotation is not None
            else 0,
            "rejected_true_error": {
                "centre_m": _stats(error_c[rejected]),
                "rotation_deg": _stats(error_r[rejected]),
            },
            "kept_true_error": {
                "centre_m": _stats(error_c[kept]),
                "rotation_deg": _stats(error_r[kept]),
            },
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", type=Path, nargs="+", required=True, help="finished demos")
    parser.add_argument("--multiples", default="3,5,8", help="noise multiples to try")
    args = parser.parse_args()
    settings = {"fixed (the original's)": FilterSettings(noise_multiple=None)}
    for k in (float(v) for v in args.multiples.split(",") if v):
        settings[f"{k:g} x the video's noise"] = FilterSettings(noise_multiple=k)
    report: dict[str, Any] = {}
    for demo in args.demo:
        layout = Layout.from_folders(
            demo / "scene" / "Input",
            demo / "workspace",
            demo / "raw_output",
            demo / "converted_output",
        )
        keys = sorted(
            f"{p.parent.parent.name}/{p.parent.name}"
            for p in layout.workspace.videos.glob("*/*/video.json")
            if (
                layout.workspace.video_workspace(p.parent.parent.name, p.parent.name).full_model
            ).is_dir()
        )
        report[str(demo)] = {
            key: video_figures(layout, demo / "scene" / "truth", key, settings) for key in keys
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
