"""What a COLMAP model holds, in words: `read_model.py`'s summary.

The figures are COLMAP's own (pycolmap's `Reconstruction.compute_*`): the mean track
length is the mean number of images that see a 3D point, the mean observations per
image the mean number of 3D points a registered image sees, the mean reprojection
error the mean of the points' errors as the model stores them (pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pycolmap


@dataclass(frozen=True)
class CameraLine:
    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]
    param_names: tuple[str, ...]

    def describe(self) -> str:
        values = ", ".join(
            f"{name}={value:.6g}" for name, value in zip(self.param_names, self.params, strict=True)
        )
        return f"camera {self.camera_id}: {self.model} {self.width}x{self.height}, {values}"


@dataclass(frozen=True)
class ImageLine:
    image_id: int
    name: str
    camera_id: int
    centre: tuple[float, float, float] | None
    """The camera centre (the model's frame), None for an image not registered."""
    observations: int

    def describe(self) -> str:
        where = (
            "not registered"
            if self.centre is None
            else "centre " + " ".join(f"{c:.3f}" for c in self.centre)
        )
        return (
            f"image {self.image_id}: {self.name}, camera {self.camera_id}, {where}, "
            f"{self.observations} observations"
        )


@dataclass(frozen=True)
class ModelSummary:
    cameras: tuple[CameraLine, ...]
    images: int
    registered: int
    points: int
    observations: int
    """2D points with a 3D point, over every image."""
    mean_track_length: float
    mean_observations_per_image: float
    mean_reprojection_px: float
    first_images: tuple[ImageLine, ...]

    def lines(self) -> list[str]:
        """The summary, a line a figure, the cameras and the first images indented."""
        out = [f"cameras: {len(self.cameras)}"]
        out += [f"  {camera.describe()}" for camera in self.cameras]
        out.append(
            f"images: {self.images}, {self.registered} registered, {self.observations} observations"
        )
        out.append(f"3D points: {self.points}")
        if self.points:
            out.append(f"mean track length: {self.mean_track_length:.2f} images")
            out.append(
                f"mean observations per registered image: {self.mean_observations_per_image:.1f}"
            )
            out.append(f"mean reprojection error: {self.mean_reprojection_px:.3f} px")
        if self.first_images:
            out.append(f"first {len(self.first_images)} images (by id):")
            out += [f"  {image.describe()}" for image in self.first_images]
        return out


def summarize(rec: pycolmap.Reconstruction, max_images: int = 0) -> ModelSummary:
    """The summary of `rec`, with its first `max_images` images (by id) listed."""
    cameras = tuple(
        CameraLine(
            camera_id=int(camera_id),
            model=str(camera.model_name),
            width=int(camera.width),
            height=int(camera.height),
            params=tuple(float(p) for p in camera.params),
            param_names=tuple(n.strip() for n in str(camera.params_info).split(",")),
        )
        for camera_id, camera in sorted(rec.cameras.items())
    )
    first = []
    for image_id in sorted(rec.images)[: max(0, max_images)]:
        image = rec.images[image_id]
        centre = None
        if image.has_pose:
            x, y, z = (float(c) for c in np.asarray(image.projection_center()))
            centre = (x, y, z)
        first.append(
            ImageLine(int(image_id), image.name, int(image.camera_id), centre, image.num_points3D)
        )
    return ModelSummary(
        cameras=cameras,
        images=rec.num_images(),
        registered=rec.num_reg_images(),
        points=rec.num_points3D(),
        observations=int(rec.compute_num_observations()),
        mean_track_length=float(rec.compute_mean_track_length()),
        mean_observations_per_image=float(rec.compute_mean_observations_per_reg_image()),
        mean_reprojection_px=float(rec.compute_mean_reprojection_error()),
        first_images=tuple(first),
    )
