"""Camera errors of a world-frame model against the truth (`rdc.synthetic.model_errors`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from rdc.synthetic.model_errors import model_errors, true_poses


def test_a_model_of_the_true_poses_has_no_error_and_a_shifted_one_its_shift(
    tiny_scene: Path, tmp_path: Path
) -> None:
    poses = true_poses(tiny_scene / "truth")
    pictures = [k for k in poses if k.startswith("Individual_pictures/")]
    frames = [k for k in poses if not k.startswith("Individual_pictures/")][:10]
    assert pictures and frames
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera.create_from_model_name(1, "PINHOLE", 200.0, 320, 240)
    )
    names = pictures + [f"Videos/320x240/x/{k}.jpg" for k in frames] + ["Videos/unknown.jpg"]
    for image_id, name in enumerate(names, start=1):
        key = name if name in poses else Path(name).stem
        r, t = poses.get(key, (np.eye(3), np.zeros(3)))
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(r), t)
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=name, camera_id=1, image_id=image_id), pose
        )
    rec.write(tmp_path)
    errors = model_errors(tiny_scene / "truth", tmp_path)
    assert errors["images"] == len(pictures) + len(frames)
    assert errors["centre_error_max_m"] < 1e-9 and errors["rotation_error_median_deg"] < 1e-6

    rec.transform(pycolmap.Sim3d(1.0, pycolmap.Rotation3d(), np.array([0.3, 0.0, 0.4])))
    rec.write(tmp_path)
    shifted = model_errors(tiny_scene / "truth", tmp_path)
    assert abs(shifted["centre_error_median_m"] - 0.5) < 1e-9
