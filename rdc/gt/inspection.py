"""Inspection images (`--inspect_dataset`): lidar points drawn over sampled frames by depth.

The original opens ETH3D's DatasetInspector window at three points of the pipeline;
here the same views are written as PNG files a person can look at, under
`Workspace/inspection/`:

- `1_registration/`, after step 8: frames of the thorough model
  (`Thorough/georef_full`, else `georef`) with the registered lidar
  (`aligned.mlp`);
- `2_occlusion_mesh/`, after step 9: the same frames, with the occlusion mesh
  (and splats);
- `3_<video>/`, in step 10, before each video's ground truth: frames of its
  final model, with the occluders.

For each of up to `max_frames` frames, evenly spread over the model's images
sorted by name (those whose image file is found first), one PNG
`<k>_<image stem>.png` holds panels side by side, each the (rescaled) image's size:

```
+-------+-----------------------+        without occluders (1_registration)
| image | lidar points (all)    |
+-------+-----------------------+----------------------------------+
| occlusion depth over the image | points passing the occlusion test |
+--------------------------------+----------------------------------+
```

and below them a legend: the image name and the colour bar, in metres (near is
red, far is blue; the range is the frame's 1st to 99th percentile of the drawn
depths). The points are projected with the model's exact COLMAP camera
(distortion included) by the ground-truth renderer (`rdc.gt.ground_truth`):
"all" is its z-buffer without occluders, the last panel its ground truth with
them. Each point is drawn as a dot of 1 to 5 pixels, the nearest one winning
where dots overlap. Images are read from `Workspace/COLMAP_img_root` or
`Raw_output/COLMAP_img_root` (a frame whose image is gone is drawn on black).

To stay quick, the lidar is randomly subsampled to `max_points` and images
wider than `max_width` are drawn at that width (the camera rescaled as COLMAP
does). Depths are metric: the reconstruction's frame is scaled by the
registration's scale (`matrix_thorough.txt`), as in step 10.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray

from rdc.formats.mesh import TriangleMesh
from rdc.fsutil import atomic_path
from rdc.gt.camera import rescaled_camera
from rdc.gt.ground_truth import (
    FrameJob,
    GroundTruthOptions,
    GroundTruthRenderer,
    frame_jobs,
)
from rdc.gt.raycast import OcclusionScene
from rdc.gt.spatial_index import BlockIndex

if TYPE_CHECKING:
    from rdc.layout import Layout, Workspace

logger = logging.getLogger(__name__)

T = TypeVar("T")
UInt8Image = NDArray[np.uint8]

REGISTRATION = "1_registration"
OCCLUSION_MESH = "2_occlusion_mesh"
VIDEO_PREFIX = "3_"

COLORMAP = cv2.COLORMAP_TURBO
"""Level 255 (near) is dark red, level 0 (far) dark blue."""
OCCLUSION_ALPHA = 0.55
"""Weight of the occlusion depth's colour over the image."""
TITLES = (
    "image",
    "lidar points (all)",
    "occlusion depth",
    "points passing the occlusion test",
)


@dataclass(frozen=True, kw_only=True)
class InspectionOptions:
    """How many frames, how many lidar points, what size."""

    max_frames: int = 8
    """Frames drawn per inspection point, evenly spread over the model's images."""
    max_points: int = 2_000_000
    """The lidar is randomly subsampled to about this many points."""
    max_width: int = 1600
    """Wider images are drawn at this width (their camera rescaled)."""
    seed: int = 0
    """Of the lidar subsampling."""


# --------------------------------------------------------------------------- drawing


def sample_evenly(items: Sequence[T], count: int) -> list[T]:
    """Up to `count` items evenly spread over `items`, first and last included, in order."""
    if count <= 0 or not items:
        return []
    if len(items) <= count:
        return list(items)
    indices = np.unique(np.round(np.linspace(0, len(items) - 1, count)).astype(np.int64))
    return [items[int(i)] for i in indices]


def subsample_points(xyz: np.ndarray, max_points: int, seed: int = 0) -> np.ndarray:
    """About `max_points` of the (N, 3) points, drawn at random (all when there are fewer)."""
    xyz = np.asarray(xyz)
    if len(xyz) <= max_points:
        return xyz
    keep = np.random.default_rng(seed).random(len(xyz)) < max_points / len(xyz)
    return xyz[keep]


def depth_range(depth: np.ndarray) -> tuple[float, float]:
    """(near, far) metres of the colour map: the 1st and 99th percentiles of finite depths."""
    finite = depth[np.isfinite(depth)]
    if finite.size == 0:
        return 0.0, 1.0
    near, far = (float(v) for v in np.percentile(finite, [1.0, 99.0]))
    if far - near < 1e-3 * max(far, 1.0):
        near, far = near * 0.9, far * 1.1 + 1e-3
    return near, far


def depth_colors(depth: np.ndarray, near: float, far: float) -> UInt8Image:
    """(..., 3) BGR colours of depths (metres): red at `near` and nearer, blue at `far`."""
    depth = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        level = np.clip((far - depth) / max(far - near, 1e-9), 0.0, 1.0)
    levels = np.round(np.nan_to_num(level) * 255).astype(np.uint8).reshape(-1, 1)
    colors = np.asarray(cv2.applyColorMap(levels, COLORMAP), dtype=np.uint8).reshape(-1, 3)
    return colors.reshape((*depth.shape, 3))


def dot_radius(drawn_pixels: int, total_pixels: int) -> int:
    """Dots of radius 2 for sparse points, 1 for medium, single pixels for dense ones."""
    coverage = drawn_pixels / max(total_pixels, 1)
    if coverage < 0.02:
        return 2
    if coverage < 0.1:
        return 1
    return 0


def splat(depth: np.ndarray, radius: int) -> np.ndarray:
    """`depth` (H, W, `inf` = none) with each value spread over a disc, the nearest winning."""
    if radius <= 0:
        return depth
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    none = np.float32(np.finfo(np.float32).max)
    finite = np.where(np.isfinite(depth), depth, none).astype(np.float32)
    # a minimum filter; a replicated border adds no value to the windows it enters
    eroded = cv2.erode(finite, kernel, borderType=cv2.BORDER_REPLICATE)
    return np.where(eroded < none, eroded, np.inf).astype(np.float32)


def draw_depth_points(
    image: UInt8Image, depth: np.ndarray, near: float, far: float, radius: int
) -> UInt8Image:
    """`image` with each pixel holding a depth painted in its colour (dots of `radius`)."""
    spread = splat(depth, radius)
    out = image.copy()
    has = np.isfinite(spread)
    out[has] = depth_colors(spread[has], near, far)
    return out


def blend_depth(
    image: UInt8Image, depth: np.ndarray, near: float, far: float, alpha: float = OCCLUSION_ALPHA
) -> UInt8Image:
    """`image` with the colour of `depth` blended over it where the depth is finite."""
    out = image.copy()
    has = np.isfinite(depth)
    colors = depth_colors(depth[has], near, far).astype(np.float32)
    out[has] = np.round(alpha * colors + (1 - alpha) * image[has]).astype(np.uint8)
    return out


def _font_scale(width: int) -> tuple[float, int]:
    scale = float(np.clip(width / 900, 0.35, 1.2))
    return scale, 1 if scale < 0.8 else 2


def put_title(panel: UInt8Image, text: str) -> None:
    """Write `text` in the top-left corner of `panel` (white on a dark band), in place."""
    scale, thickness = _font_scale(panel.shape[1])
    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), base = cv2.getTextSize(text, font, scale, thickness)
    pad = max(2, h // 3)
    band = panel[: h + base + 2 * pad, : w + 2 * pad]
    band[:] = band // 3
    cv2.putText(panel, text, (pad, pad + h), font, scale, (255, 255, 255), thickness, cv2.LINE_AA)


def legend(
    width: int, name: str, near: float, far: float, text_width: int | None = None
) -> UInt8Image:
    """A strip `width` wide: the image name, then `near m [colour bar] far m`.

    The text is sized as on a panel `text_width` wide (default `width`).
    """
    scale, thickness = _font_scale(text_width or width)
    font = cv2.FONT_HERSHEY_SIMPLEX
    (_, text_h), base = cv2.getTextSize("0.0 m", font, scale, thickness)
    pad = max(3, text_h // 2)
    row = text_h + base + 2 * pad
    strip = np.full((2 * row, width, 3), 32, dtype=np.uint8)
    white = (255, 255, 255)
    cv2.putText(strip, name, (pad, pad + text_h), font, scale, white, thickness, cv2.LINE_AA)
    left, right = f"near {near:.1f} m", f"{far:.1f} m far"
    (left_w, _), _ = cv2.getTextSize(left, font, scale, thickness)
    (right_w, _), _ = cv2.getTextSize(right, font, scale, thickness)
    y = row + pad + text_h
    cv2.putText(strip, left, (pad, y), font, scale, white, thickness, cv2.LINE_AA)
    cv2.putText(
        strip, right, (width - pad - right_w, y), font, scale, white, thickness, cv2.LINE_AA
    )
    x0, x1 = 2 * pad + left_w, width - 2 * pad - right_w
    if x1 - x0 > 8:
        bar = depth_colors(np.linspace(near, far, x1 - x0), near, far)
        strip[row + pad : 2 * row - pad, x0:x1] = bar[None, :, :]
    return strip


def compose(panels: Sequence[UInt8Image], strip: UInt8Image | None = None) -> UInt8Image:
    """Panels (all H x W) two per row, left to right, top to bottom, then the strip below."""
    h, w = panels[0].shape[:2]
    cols = min(2, len(panels))
    rows = (len(panels) + cols - 1) // cols
    out = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for k, panel in enumerate(panels):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = panel
    if strip is not None:
        out = np.concatenate([out, strip], axis=0)
    return out


# --------------------------------------------------------------------------- frames


def find_image(name: str, roots: Sequence[Path]) -> Path | None:
    """The first `root / name` that is a file."""
    for root in roots:
        path = Path(root) / name
        if path.is_file():
            return path
    return None


def load_image(path: Path | None, width: int, height: int) -> UInt8Image:
    """The BGR image at `path` resized to `width` x `height`; black when there is none."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR) if path is not None else None
    if image is None:
        return np.zeros((height, width, 3), dtype=np.uint8)
    if image.shape[:2] != (height, width):
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return np.asarray(image, dtype=np.uint8)


@dataclass
class FrameInspection:
    """One frame's inspection: the composed image and what it shows."""

    image: UInt8Image
    """The panels and the legend, BGR."""
    panels: list[UInt8Image]
    """Each H x W: image, all points, then (with occluders) occlusion depth, passing points."""
    depth_range: tuple[float, float]
    """(near, far) metres of the colour map."""
    points_drawn: int
    """Pixels holding a lidar point (no occlusion test)."""
    points_passing: int | None
    """Pixels holding a point that passes the occlusion test (None without occluders)."""


@dataclass
class Inspector:
    """Draws frames from a lidar renderer without occluders and, optionally, one with them."""

    plain: GroundTruthRenderer
    occluded: GroundTruthRenderer | None = None
    options: InspectionOptions = field(default_factory=InspectionOptions)

    @classmethod
    def build(
        cls,
        points_xyz: np.ndarray,
        occluders: Sequence[TriangleMesh] = (),
        gt_options: GroundTruthOptions | None = None,
        options: InspectionOptions | None = None,
        scene: OcclusionScene | None = None,
    ) -> Inspector:
        """Over points (N, 3, metres, subsampled here) and occluders (or an Embree `scene`)."""
        options = options or InspectionOptions()
        gt_options = gt_options or GroundTruthOptions()
        index = BlockIndex(subsample_points(points_xyz, options.max_points, options.seed))
        plain = GroundTruthRenderer(index, OcclusionScene([]), gt_options)
        if scene is None and any(len(mesh) for mesh in occluders):
            scene = OcclusionScene(occluders)
        occluded = None
        if scene is not None and scene.num_triangles:
            occluded = GroundTruthRenderer(index, scene, gt_options)
        return cls(plain, occluded, options)

    def camera_of(self, job: FrameJob) -> pycolmap.Camera:
        camera = job.camera.camera()
        if camera.width > self.options.max_width:
            camera = rescaled_camera(camera, width=self.options.max_width)
        return camera

    def frame(self, job: FrameJob, image_path: Path | None) -> FrameInspection:
        """The inspection of one frame (pose metric, `cam_from_world`)."""
        camera = self.camera_of(job)
        width, height = int(camera.width), int(camera.height)
        image = load_image(image_path, width, height)
        points = self.plain.render(camera, job.rotation, job.translation, job.motion).depth
        near, far = depth_range(points)
        drawn = int(np.isfinite(points).sum())
        radius = dot_radius(drawn, width * height)
        panels = [image.copy(), draw_depth_points(image, points, near, far, radius)]
        titles = [TITLES[0], f"{TITLES[1]}: {drawn} px"]
        passing = None
        if self.occluded is not None:
            result = self.occluded.render(camera, job.rotation, job.translation, job.motion)
            passing = result.valid_pixels
            panels.append(blend_depth(image, result.occlusion, near, far))
            panels.append(draw_depth_points(image, result.depth, near, far, radius))
            share = f" ({100 * passing / drawn:.0f} %)" if drawn else ""
            titles += [TITLES[2], f"{TITLES[3]}: {passing} px{share}"]
        for panel, title in zip(panels, titles, strict=True):
            put_title(panel, title)
        strip = legend(min(2, len(panels)) * width, job.name, near, far, width)
        return FrameInspection(compose(panels, strip), panels, (near, far), drawn, passing)

    def write(
        self, jobs: Sequence[FrameJob], image_roots: Sequence[Path], out_dir: Path
    ) -> list[Path]:
        """PNGs of up to `max_frames` of `jobs` in `out_dir` (replaced whole); their paths."""
        found = [(job, find_image(job.name, image_roots)) for job in jobs]
        with_image = [item for item in found if item[1] is not None]
        if len(with_image) < len(found):
            logger.info(
                "inspection: %d of %d images not found under %s",
                len(found) - len(with_image),
                len(found),
                ", ".join(str(root) for root in image_roots),
            )
        chosen = sample_evenly(with_image or found, self.options.max_frames)
        names = []
        with atomic_path(out_dir) as tmp:
            tmp.mkdir(parents=True)
            for k, (job, path) in enumerate(chosen, start=1):
                inspection = self.frame(job, path)
                name = f"{k:02d}_{Path(job.name).stem}.png"
                ok, buffer = cv2.imencode(".png", inspection.image)
                if not ok:  # pragma: no cover - OpenCV's PNG encoder does not fail on uint8
                    raise RuntimeError(f"could not encode {name}")
                (tmp / name).write_bytes(buffer.tobytes())
                names.append(name)
        logger.info("inspection images: %s (%d frames)", out_dir, len(names))
        return [out_dir / name for name in names]


# --------------------------------------------------------------------------- pipeline hooks


def _safely(what: str, action: Callable[[], list[Path]]) -> list[Path]:
    """Run an inspection; a failure is logged, never stops the pipeline."""
    try:
        return action()
    except Exception as error:
        logger.warning("inspection %s failed: %s", what, error, exc_info=True)
        return []


def _thorough_jobs(workspace: Workspace, scale: float) -> list[FrameJob]:
    model = workspace.georef_full if workspace.georef_full.exists() else workspace.georef
    jobs = frame_jobs(pycolmap.Reconstruction(model))
    return [job.scaled(scale) for job in jobs]


def _scale(workspace: Workspace) -> float:
    from rdc.formats.registration_matrix import registration_scale

    matrix = workspace.matrix_thorough
    return registration_scale(matrix if matrix.is_file() else None)


def _lidar(workspace: Workspace, scale: float, options: InspectionOptions) -> np.ndarray:
    from rdc.formats.meshlab import load_project_cloud

    xyz = load_project_cloud(workspace.aligned_mlp).xyz
    return subsample_points(xyz, options.max_points, options.seed).astype(np.float64) * scale


def inspect_registration(
    layout: Layout, gt_options: GroundTruthOptions, options: InspectionOptions | None = None
) -> list[Path]:
    """After step 8: the thorough model's frames with the registered lidar (`1_registration`)."""
    options = options or InspectionOptions()
    workspace = layout.workspace

    def run() -> list[Path]:
        scale = _scale(workspace)
        inspector = Inspector.build(
            _lidar(workspace, scale, options), gt_options=gt_options, options=options
        )
        roots = [workspace.colmap_img_root, layout.raw.colmap_img_root]
        jobs = _thorough_jobs(workspace, scale)
        return inspector.write(jobs, roots, workspace.inspection / REGISTRATION)

    return _safely(REGISTRATION, run)


def inspect_occlusion_mesh(
    layout: Layout,
    occluders: Sequence[TriangleMesh],
    gt_options: GroundTruthOptions,
    options: InspectionOptions | None = None,
) -> list[Path]:
    """After step 9: the thorough model's frames with `occluders` (`2_occlusion_mesh`)."""
    options = options or InspectionOptions()
    workspace = layout.workspace

    def run() -> list[Path]:
        scale = _scale(workspace)
        meshes = [TriangleMesh(mesh.vertices * scale, mesh.faces) for mesh in occluders]
        inspector = Inspector.build(_lidar(workspace, scale, options), meshes, gt_options, options)
        roots = [workspace.colmap_img_root, layout.raw.colmap_img_root]
        jobs = _thorough_jobs(workspace, scale)
        return inspector.write(jobs, roots, workspace.inspection / OCCLUSION_MESH)

    return _safely(OCCLUSION_MESH, run)


def inspect_video(
    layout: Layout,
    folder: str,
    jobs: Sequence[FrameJob],
    renderer: GroundTruthRenderer,
    options: InspectionOptions | None = None,
) -> list[Path]:
    """In step 10: a video's frames (`jobs`, metric) with step 10's renderer (`3_<folder>`).

    The renderer's occluders are reused; its points are subsampled.
    """
    options = options or InspectionOptions()
    point = f"{VIDEO_PREFIX}{folder}"

    def run() -> list[Path]:
        inspector = Inspector.build(
            renderer.index.xyz, gt_options=renderer.options, options=options, scene=renderer.scene
        )
        roots = [layout.raw.colmap_img_root, layout.workspace.colmap_img_root]
        return inspector.write(jobs, roots, layout.workspace.inspection / point)

    return _safely(point, run)
