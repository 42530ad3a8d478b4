"""Multi-view stereo on a CPU: step 7's dense cloud where patch-match stereo (CUDA) cannot run.

Three passes over the registered images of a model, one reference image at a time:

1. **Neighbours** (`choose_neighbours`): for each image, the `neighbours` images
   sharing the most triangulated points with it whose median triangulation angle
   over those points is between `min_angle_deg` and `max_angle_deg`, and whose
   baseline lies well off both optical axes (so that rectification keeps the
   images whole).
2. **Depth** (`image_depth`): the image and each neighbour, resized to at most
   `max_image_size` pixels, are rectified onto one virtual pinhole camera pair
   (straight from their own distorted pixels, so no undistorted copy is written)
   and matched by OpenCV's semi-global matching over the disparities of the
   image's sparse points (with a margin); each pair's disparity becomes depth
   along the reference image's rays, and the image's depth map is the median of
   its pairs'. Sky-masked pixels (`Masks/`) and depths outside
   `[min_depth, max_depth]` get none. Each map is written to disk (float32);
   nothing but the images of the pairs in hand (an image and its neighbours per
   thread) is held in memory. The maps are made on several threads while the
   fusion follows them (`dense_cloud`).
3. **Geometric consistency and fusion** (`fuse_image`), as COLMAP's: a pixel's depth
   is kept when, projected into at least `min_consistent` of its neighbours, the
   neighbour's depth there agrees within `max_depth_error` (relative) and the
   neighbour's point projects back within `max_reproj_error` pixels. The kept
   pixel and the neighbours' pixels that agreed become one point, their mean,
   seen by those images (its `.vis` entry), coloured by their mean colour, with
   the normal of the reference depth map's surface; the neighbours' pixels so used
   are not fused again from their own image (COLMAP's fused-pixel masks). With a
   `fusion_stride` above 1, only one pixel in `fusion_stride` x `fusion_stride` of each
   map starts a point (the maps keep their resolution, so each point is as precise, and
   the cloud covers the same surfaces with fewer points).

Image indices are positions among the model's registered images sorted by image id,
as in `.vis` files (`rdc.formats.vis`).
"""

from __future__ import annotations

import copy
import functools
import logging
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, TypeVar

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.vis import Visibility

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
T = TypeVar("T")

MAX_DISPARITIES = 256
"""Most disparities semi-global matching searches (its time grows with them)."""
MAP_STEP = 8
"""Pixels between the exact evaluations of a smooth pixel map (`smooth_map`)."""
FAR = -1e5
"""A pixel coordinate outside any image."""


@dataclass(frozen=True)
class MvsSettings:
    """What `--dense_*` and `--stereo_*_depth` set (docs/scripts.md gives their cost)."""

    max_image_size: int = 1000
    neighbours: int = 4
    min_consistent: int = 2
    max_depth_error: float = 0.01
    max_reproj_error: float = 2.0
    min_depth: float = 0.1
    max_depth: float = 100.0
    min_angle_deg: float = 3.0
    max_angle_deg: float = 40.0
    block_size: int = 5
    fusion_stride: int = 1


@dataclass(frozen=True)
class View:
    """A registered image at the size it is matched at."""

    index: int
    """Its position among the registered images sorted by image id (its `.vis` index)."""
    image_id: int
    name: str
    camera: pycolmap.Camera
    """The image's camera rescaled to `size`."""
    rotation: F64
    """cam_from_world rotation."""
    translation: F64
    centre: F64

    @property
    def size(self) -> tuple[int, int]:
        return int(self.camera.width), int(self.camera.height)

    @property
    def axis(self) -> F64:
        """The optical axis in the world."""
        return np.asarray(self.rotation[2])

    def to_camera(self, world: F64) -> F64:
        return affine(world, self.rotation, self.translation)

    def to_world(self, cam: F64) -> F64:
        return affine(cam, self.rotation.T, self.centre)


def affine(points: F64, matrix: F64, offset: F64) -> F64:
    """(N, 3) `points @ matrix.T + offset`, column by column (twice as fast as a matrix
    product with three columns)."""
    out = np.empty((len(points), 3), dtype=np.float64)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    for c in range(3):
        out[:, c] = x * matrix[c, 0] + y * matrix[c, 1] + z * matrix[c, 2] + offset[c]
    return out


@dataclass
class Pixels:
    """An image as read for matching: grey, colour, where depth is allowed, and rays."""

    grey: NDArray[np.uint8]
    colour: NDArray[np.uint8]
    """RGB."""
    valid: NDArray[np.bool_]
    """False on the sky mask."""
    rays: F32
    """(H, W, 2) normalized camera coordinates of the pixel centres."""


def make_views(rec: pycolmap.Reconstruction, max_image_size: int) -> list[View]:
    """The registered images of `rec` sorted by id, their cameras at most `max_image_size`."""
    views = []
    for index, image_id in enumerate(sorted(rec.reg_image_ids())):
        image = rec.images[image_id]
        camera = copy.copy(rec.cameras[image.camera_id])
        scale = min(1.0, max_image_size / max(camera.width, camera.height))
        if scale < 1.0:
            camera.rescale(round(camera.width * scale), round(camera.height * scale))
        pose = image.cam_from_world()
        rotation = np.asarray(pose.rotation.matrix(), dtype=np.float64)
        translation = np.asarray(pose.translation, dtype=np.float64)
        views.append(
            View(
                index,
                image_id,
                image.name,
                camera,
                rotation,
                translation,
                -rotation.T @ translation,
            )
        )
    return views


# --------------------------------------------------------------------------- neighbours


def _angle_deg(a: F64, b: F64) -> F64:
    cos = np.sum(a * b, axis=-1) / np.maximum(
        np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12
    )
    return np.asarray(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def choose_neighbours(
    rec: pycolmap.Reconstruction, views: list[View], settings: MvsSettings
) -> list[list[int]]:
    """For each view, the indices of its neighbours, best first (module docstring)."""
    index_of = {v.image_id: v.index for v in views}
    shared: dict[tuple[int, int], list[int]] = {}
    xyz = []
    for n, point in enumerate(rec.points3D.values()):
        xyz.append(point.xyz)
        seen = sorted(
            {index_of[e.image_id] for e in point.track.elements if e.image_id in index_of}
        )
        for a_pos, a in enumerate(seen):
            for b in seen[a_pos + 1 :]:
                shared.setdefault((a, b), []).append(n)
    points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    candidates: list[list[tuple[bool, int, int]]] = [[] for _ in views]
    for (a, b), ids in shared.items():
        va, vb = views[a], views[b]
        on_points = points[ids]
        angle = float(np.median(_angle_deg(on_points - va.centre, on_points - vb.centre)))
        if not settings.min_angle_deg <= angle <= settings.max_angle_deg:
            continue
        baseline = vb.centre - va.centre
        # the baseline at least 50 degrees off each optical axis: the epipoles far outside
        off_axis = [_angle_deg(baseline, v.axis) for v in (va, vb)]
        if any(abs(90.0 - float(x)) > 40.0 for x in off_axis):
            continue
        if float(_angle_deg(va.axis, vb.axis)) > settings.max_angle_deg + 20.0:
            continue
        for ref, src, cands in ((va, b, candidates[a]), (vb, a, candidates[b])):
            # the disparities to search, as `pair_depth` finds them, within MAX_DISPARITIES
            depth = ref.to_camera(on_points)[:, 2]
            depth = depth[depth > 0]
            if len(depth) < 3:
                continue
            near, far = np.percentile(depth, [1, 99])
            f_b = float(ref.camera.mean_focal_length()) * float(np.linalg.norm(baseline))
            fits = f_b * (1.25 / near - 0.8 / far) <= MAX_DISPARITIES
            cands.append((fits, len(ids), src))  # those that fit first
    return [[j for *_, j in sorted(c, reverse=True)[: settings.neighbours]] for c in candidates]


def sparse_points(rec: pycolmap.Reconstruction, view: View) -> F64:
    """(N, 3) the 3D points `view`'s image observes."""
    image = rec.images[view.image_id]
    xyz = [rec.points3D[p.point3D_id].xyz for p in image.points2D if p.has_point3D()]
    return np.asarray(xyz, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- images


def read_pixels(view: View, image_root: Path, mask_of: Callable[[str], Path]) -> Pixels:
    """The view's image resized to its camera, its sky mask, and its pixel rays."""
    path = image_root / view.name
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RdcError(
            f"cannot read the image {view.name} of the model", path=path, fix="redo steps 2 to 6"
        )
    width, height = view.size
    if bgr.shape[:2] != (height, width):
        bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    valid = np.ones((height, width), dtype=bool)
    mask_path = mask_of(view.name)
    if mask_path.is_file():
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if mask is not None:
            if mask.shape != (height, width):
                mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)
            valid = mask > 0

    def rays_of(pixel: F64) -> F64:
        return np.asarray(view.camera.cam_from_img(pixel + 0.5), dtype=np.float64)

    rays = smooth_map(rays_of, width, height)
    return Pixels(
        grey=np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8),
        colour=np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8),
        valid=valid,
        rays=rays,
    )


class _Cache(Generic[T]):
    """The last few items made by `make`, by key (memory bounded by `size` items); safe
    from several threads (one item is made at a time)."""

    def __init__(self, make: Callable[[int], T], size: int) -> None:
        self.make, self.size = make, size
        self.items: OrderedDict[int, T] = OrderedDict()
        self.lock = threading.Lock()

    def get(self, key: int) -> T:
        with self.lock:
            item = self.items.get(key)
            if item is None:
                item = self.items[key] = self.make(key)
                while len(self.items) > self.size:
                    self.items.popitem(last=False)
            else:
                self.items.move_to_end(key)
            return item


# --------------------------------------------------------------------------- depth


def _turned(rays: F32, rotation: F64) -> tuple[F32, F32, F32]:
    """The three coordinates of the rays `(x, y, 1)` of an (H, W, 2) ray map turned by
    `rotation`, each (H, W) float32."""
    m = rotation.astype(np.float32)
    x, y = rays[..., 0], rays[..., 1]
    turned = [m[c, 0] * x + m[c, 1] * y + m[c, 2] for c in range(3)]
    return turned[0], turned[1], turned[2]


def smooth_map(
    function: Callable[[F64], F64], width: int, height: int, step: int = MAP_STEP
) -> F32:
    """(H, W, 2) `function` of every pixel `(column, row)` of a `width` x `height` grid,
    evaluated every `step` pixels and interpolated bilinearly between (the maps here are
    smooth: a lens distortion, a rotation). Non-finite values become far outside any image."""
    columns = np.arange(0, width - 1 + step, step, dtype=np.float64)
    rows = np.arange(0, height - 1 + step, step, dtype=np.float64)
    u, v = np.meshgrid(columns, rows)
    nodes = np.asarray(function(np.column_stack([u.ravel(), v.ravel()])), dtype=np.float64)
    nodes[~np.isfinite(nodes).all(axis=1)] = FAR
    coarse = nodes.astype(np.float32).reshape(len(rows), len(columns), 2)
    x, y = _node_coordinates(width, height, step)
    return np.asarray(cv2.remap(coarse, x, y, cv2.INTER_LINEAR), dtype=np.float32)


@functools.lru_cache(maxsize=4)
def _node_coordinates(width: int, height: int, step: int) -> tuple[F32, F32]:
    """Where each pixel of a `width` x `height` grid lies among nodes `step` pixels apart."""
    columns = np.arange(width, dtype=np.float32) / step
    rows = np.arange(height, dtype=np.float32)[:, None] / step
    x = np.ascontiguousarray(np.broadcast_to(columns, (height, width)), dtype=np.float32)
    y = np.ascontiguousarray(np.broadcast_to(rows, (height, width)), dtype=np.float32)
    x.setflags(write=False)  # shared by the calls
    y.setflags(write=False)
    return x, y


def _source_map(view: View, rect_from_world: F64, k: F64, size: tuple[int, int]) -> F32:
    """(H, W, 2) where each pixel of the rectified image lies in `view`'s image (cv2 pixel
    coordinates; far outside where behind the camera)."""
    rotation = view.rotation @ rect_from_world.T

    def image_of(pixel: F64) -> F64:
        rect = np.column_stack(
            [
                (pixel[:, 0] - k[0, 2]) / k[0, 0],
                (pixel[:, 1] - k[1, 2]) / k[1, 1],
                np.ones(len(pixel)),
            ]
        )
        cam = rect @ rotation.T
        behind = cam[:, 2] <= 1e-9
        cam[behind, 2] = 1.0
        xy = np.asarray(view.camera.img_from_cam(cam, check_cheirality=False), np.float64) - 0.5
        xy[behind] = np.nan
        return xy

    return smooth_map(image_of, *size)


def _matcher(min_disparity: int, disparities: int, block: int) -> cv2.StereoSGBM:
    return cv2.StereoSGBM.create(
        minDisparity=min_disparity,
        numDisparities=disparities,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )


def _bounds(plane: F64) -> tuple[F64, F64]:
    """The smallest and largest coordinates of an (H, W, 2) map of the image's pixels onto a
    plane. The map is continuous and one-to-one, so they lie on the image's border."""
    border = np.concatenate([plane[0], plane[-1], plane[:, 0], plane[:, -1]])
    return border.min(axis=0), border.max(axis=0)


def median_of_maps(maps: list[F32]) -> F32:
    """The per-pixel median of the finite values of the depth maps `maps` (NaN where none
    is); `np.nanmedian`, without its cost on many small stacks."""
    stack = np.sort(np.stack(maps), axis=0)  # NaN last: where none is finite, index 0 is NaN
    count = np.isfinite(stack).sum(axis=0)
    low = np.take_along_axis(stack, np.maximum(count - 1, 0)[None] // 2, axis=0)[0]
    high = np.take_along_axis(stack, count[None] // 2, axis=0)[0]
    return np.asarray((low + high) / 2, dtype=np.float32)


def pair_depth(
    ref: View,
    ref_pixels: Pixels,
    src: View,
    src_pixels: Pixels,
    sparse_xyz: F64,
    block: int,
) -> F32 | None:
    """The depth of `ref`'s pixels matched in `src` (NaN where none) over the disparities of
    the sparse points `sparse_xyz` (with a margin), or None when the pair cannot be
    rectified."""
    baseline_vector = src.centre - ref.centre
    baseline = float(np.linalg.norm(baseline_vector))
    if baseline <= 0:
        return None
    x = baseline_vector / baseline
    z = ref.axis + src.axis
    z = z - np.dot(z, x) * x
    if np.linalg.norm(z) < 1e-6:
        return None
    z /= np.linalg.norm(z)
    rect_from_world = np.stack([x, np.cross(z, x), z])
    focal = float(ref.camera.mean_focal_length())
    # the reference rays in the rectified frame, and where they land on its image plane
    rx, ry, rz = _turned(ref_pixels.rays, rect_from_world @ ref.rotation.T)
    if np.any(rz <= 1e-6):
        return None
    plane = np.stack([rx / rz, ry / rz], axis=-1)
    lo, hi = _bounds(plane)
    # disparities f b / z of the sparse points, 0.8 times the nearest to 1.25 the farthest
    z_rect = ((sparse_xyz - ref.centre) @ rect_from_world.T)[:, 2]
    z_rect = z_rect[z_rect > 0]
    if len(z_rect) < 3:
        return None
    d_low, d_high = focal * baseline / np.percentile(z_rect, [99, 1])
    shift = int(np.floor(d_low / 1.25)) - 1  # the source moved right by it: d = shift + d'
    disparities = int(np.ceil((d_high / 0.8 - shift + 1) / 16.0)) * 16
    if disparities > MAX_DISPARITIES:
        logger.debug(
            "%s/%s: %d disparities needed, %d searched", ref.name, src.name, disparities,
            MAX_DISPARITIES,
        )  # fmt: skip
        disparities = MAX_DISPARITIES
    width = int(np.ceil((hi[0] - lo[0]) * focal)) + disparities + 2
    height = int(np.ceil((hi[1] - lo[1]) * focal)) + 2
    if width * height > 4 * ref.size[0] * ref.size[1]:
        return None  # too oblique a pair: the rectified images would be huge
    k = np.array(
        [[focal, 0, disparities - lo[0] * focal], [0, focal, 1 - lo[1] * focal], [0, 0, 1]]
    )
    rectified = []
    for view, pixels, offset in ((ref, ref_pixels, 0), (src, src_pixels, shift)):
        shifted = k.copy()
        shifted[0, 2] += offset
        xy = _source_map(view, rect_from_world, shifted, (width, height))
        grey = cv2.remap(pixels.grey, xy[..., 0], xy[..., 1], cv2.INTER_LINEAR)
        valid = cv2.remap(pixels.valid.astype(np.uint8), xy[..., 0], xy[..., 1], cv2.INTER_NEAREST)
        rectified.append((grey, valid > 0))
    (ref_grey, ref_valid), (src_grey, src_valid) = rectified
    # only the rows both images cover, and the columns the source's pixels can match
    rows = np.nonzero(ref_valid.any(axis=1) & src_valid.any(axis=1))[0]
    columns = np.nonzero(src_valid.any(axis=0))[0]
    if len(rows) < block or len(columns) < block:
        return None
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    c0, c1 = max(0, int(columns[0]) - disparities), min(width, int(columns[-1]) + disparities + 1)
    logger.debug(
        "%s/%s: rectified %dx%d, disparities %d+%d", ref.name, src.name, c1 - c0, r1 - r0,
        shift, disparities,
    )  # fmt: skip
    raw = _matcher(0, disparities, block).compute(ref_grey[r0:r1, c0:c1], src_grey[r0:r1, c0:c1])
    disparity = np.full((height, width), np.nan, dtype=np.float32)
    disparity[r0:r1, c0:c1] = np.where(raw < 0, np.nan, raw.astype(np.float32) / 16.0)
    # matched where the source image has pixels (not its border or its sky)
    cols = np.arange(width, dtype=np.float32)[None, :] - np.nan_to_num(disparity, nan=1e6)
    rows_ = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], cols.shape)
    seen = cv2.remap(
        src_valid.astype(np.uint8), cols.astype(np.float32), np.ascontiguousarray(rows_),
        cv2.INTER_NEAREST, borderValue=0,
    )  # fmt: skip
    disparity[seen == 0] = np.nan
    # back on the reference's pixels: depth = f b / d along the rectified z, then the ray's
    u = float(k[0, 0]) * plane[..., 0] + float(k[0, 2])
    v = float(k[1, 1]) * plane[..., 1] + float(k[1, 2])
    d = cv2.remap(disparity, u, v, cv2.INTER_NEAREST, borderValue=np.nan) + shift
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(focal * baseline) / d / rz
    depth[~(d > 0)] = np.nan
    return depth.astype(np.float32)


def image_depth(
    ref: View,
    neighbours: list[View],
    pixels: Callable[[int], Pixels],
    sparse_xyz: F64,
    settings: MvsSettings,
) -> F32 | None:
    """The depth map of `ref` from its pairs (module docstring); None without any."""
    depth_of_sparse = ref.to_camera(sparse_xyz)[:, 2]
    in_range = (depth_of_sparse >= settings.min_depth) & (depth_of_sparse <= settings.max_depth)
    sparse_xyz = sparse_xyz[in_range]
    if len(sparse_xyz) < 3:
        return None
    ref_pixels = pixels(ref.index)
    depths = []
    for src in neighbours:
        depth = pair_depth(ref, ref_pixels, src, pixels(src.index), sparse_xyz, settings.block_size)
        if depth is not None:
            depths.append(depth)
    if not depths:
        return None
    depth = depths[0] if len(depths) == 1 else median_of_maps(depths)
    depth[~ref_pixels.valid] = np.nan
    depth[(depth < settings.min_depth) | (depth > settings.max_depth)] = np.nan
    return depth


# --------------------------------------------------------------------------- fusion


def _normals_at(
    view: View, rays: F32, depth: F32, rows: NDArray[np.int64], cols: NDArray[np.int64]
) -> F64:
    """(N, 3) world normals of the depth map's surface at its pixels `(rows, cols)`, from
    central differences, towards the camera (NaN where a neighbouring pixel has no depth or
    is off the map)."""
    padded_depth = np.pad(depth, 1, constant_values=np.nan)  # off the map: no depth
    padded_rays = np.pad(rays, ((1, 1), (1, 1), (0, 0)), mode="edge")

    def points(dr: int, dc: int) -> F64:
        r, c = rows + 1 + dr, cols + 1 + dc
        d = padded_depth[r, c].astype(np.float64)
        return np.column_stack([padded_rays[r, c] * d[:, None], d])

    du = points(0, 1) - points(0, -1)
    dv = points(1, 0) - points(-1, 0)
    normal = np.cross(du, dv)
    towards = np.sum(normal * points(0, 0), axis=1) > 0
    normal[towards] *= -1
    with np.errstate(invalid="ignore", divide="ignore"):
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return np.asarray(normal @ view.rotation, dtype=np.float64)


@dataclass
class _Fused:
    xyz: F32
    colours: NDArray[np.uint8]
    normals: F32
    counts: NDArray[np.int64]
    indices: NDArray[np.uint32]


@dataclass
class _Agreement:
    """The pixels of one neighbour that confirm reference points."""

    other: View
    points: NDArray[np.int64]
    """Which reference points they confirm (indices, ascending)."""
    xyz: F64
    """The neighbour's own 3D points there."""
    rgb: NDArray[np.uint8]
    pixels: NDArray[np.int64]
    """(N, 2) their rows and columns in the neighbour's depth map."""


def _agreement(
    view: View,
    world: F64,
    here: F64,
    other: View,
    other_depth: F32,
    other_pixels: Pixels,
    settings: MvsSettings,
) -> _Agreement:
    """Which of the reference points `world` (seen at the reference pixels `here`) the
    neighbour `other` confirms: its depth agrees and its point projects back close."""
    height, width = other_depth.shape
    there = other.to_camera(world)
    ahead = there[:, 2] > 1e-9
    xy = np.asarray(
        other.camera.img_from_cam(np.where(ahead[:, None], there, 1.0), check_cheirality=False),
        dtype=np.float64,
    )
    ok = ahead & np.isfinite(xy).all(axis=1)
    xy = np.clip(np.where(ok[:, None], xy, -1.0), -1.0, 1e7)
    qc = np.floor(xy[:, 0]).astype(np.int64)
    qr = np.floor(xy[:, 1]).astype(np.int64)
    ok &= (qc >= 0) & (qc < width) & (qr >= 0) & (qr < height)
    sel = np.nonzero(ok)[0]
    qr, qc = qr[sel], qc[sel]
    dq = other_depth[qr, qc].astype(np.float64)
    with np.errstate(invalid="ignore"):
        good = np.abs(dq - there[sel, 2]) <= settings.max_depth_error * there[sel, 2]
    sel, qr, qc, dq = sel[good], qr[good], qc[good], dq[good]
    ray = other_pixels.rays[qr, qc]
    back = other.to_world(np.column_stack([ray * dq[:, None], dq]))
    again = view.camera.img_from_cam(view.to_camera(back), check_cheirality=False)
    with np.errstate(invalid="ignore"):
        close = np.linalg.norm(again - here[sel], axis=1) <= settings.max_reproj_error
    qr, qc = qr[close], qc[close]
    return _Agreement(
        other, sel[close], back[close], other_pixels.colour[qr, qc], np.column_stack([qr, qc])
    )


def fuse_image(
    view: View,
    depth: F32,
    pixels: Pixels,
    others: list[tuple[View, F32, Pixels]],
    used: dict[int, NDArray[np.bool_]],
    settings: MvsSettings,
) -> _Fused:
    """The points of one reference image whose depth its neighbours `others` confirm
    (module docstring); marks the neighbours' pixels that joined them in `used`. A point
    whose surface has no normal (a pixel beside it without depth) gets the direction to
    the mean of the cameras that see it."""
    free = np.isfinite(depth)
    if view.index in used:
        free &= ~used.pop(view.index)
    stride = settings.fusion_stride
    if stride > 1:
        on_grid = np.zeros_like(free)
        on_grid[::stride, ::stride] = True
        free &= on_grid
    rows, cols = np.nonzero(free)
    d = depth[rows, cols].astype(np.float64)
    world = view.to_world(np.column_stack([pixels.rays[rows, cols] * d[:, None], d]))
    here = np.column_stack([cols + 0.5, rows + 0.5])
    agreements = [
        _agreement(view, world, here, other, other_depth, other_pixels, settings)
        for other, other_depth, other_pixels in others
    ]
    count = np.zeros(len(d), dtype=np.int64)
    for agreement in agreements:
        count[agreement.points] += 1
    kept = np.nonzero(count >= settings.min_consistent)[0]
    slot = np.full(len(d), -1, dtype=np.int64)
    slot[kept] = np.arange(len(kept))
    total_xyz = world[kept]
    total_rgb = pixels.colour[rows[kept], cols[kept]].astype(np.float64)
    cameras = np.tile(view.centre, (len(kept), 1))
    table = np.full((len(kept), 1 + len(others)), np.iinfo(np.int64).max, dtype=np.int64)
    table[:, 0] = view.index
    for m, agreement in enumerate(agreements):
        joins = slot[agreement.points] >= 0
        at = slot[agreement.points[joins]]  # each kept point at most once per neighbour
        total_xyz[at] += agreement.xyz[joins]
        total_rgb[at] += agreement.rgb[joins]
        cameras[at] += agreement.other.centre
        table[at, 1 + m] = agreement.other.index
        if agreement.other.index > view.index:  # not yet fused from its own image
            shape = others[m][1].shape
            mask = used.setdefault(agreement.other.index, np.zeros(shape, dtype=bool))
            mark = agreement.pixels[joins]
            mask[mark[:, 0], mark[:, 1]] = True
    joined = 1 + count[kept]
    xyz = total_xyz / joined[:, None]
    normals = _normals_at(view, pixels.rays, depth, rows[kept], cols[kept])
    unknown = ~np.isfinite(normals).all(axis=1)
    towards = cameras[unknown] / joined[unknown, None] - xyz[unknown]
    normals[unknown] = towards / np.maximum(np.linalg.norm(towards, axis=1, keepdims=True), 1e-12)
    # visibility: the reference and the neighbours that agreed, ascending
    table.sort(axis=1)
    return _Fused(
        xyz=xyz.astype(np.float32),
        colours=np.clip(np.rint(total_rgb / joined[:, None]), 0, 255).astype(np.uint8),
        normals=normals.astype(np.float32),
        counts=joined,
        indices=table[table != np.iinfo(np.int64).max].astype(np.uint32),
    )


# --------------------------------------------------------------------------- all together


def _cpu_threads() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def dense_cloud(
    rec: pycolmap.Reconstruction,
    image_root: Path,
    mask_of: Callable[[str], Path],
    work_dir: Path,
    settings: MvsSettings,
    threads: int | None = None,
) -> tuple[PointCloud, Visibility]:
    """The fused cloud of `rec`'s registered images (module docstring) and its visibility;
    the depth maps are written to `work_dir` (one `.npy` per image, by `.vis` index).

    `threads` (default: the process's cores) compute depth maps side by side (OpenCV and
    numpy's large operations release the GIL), while this thread fuses each image, in
    order, as soon as its map and its neighbours' are written: the same cloud as one map
    after the other, then the fusion."""
    views = make_views(rec, settings.max_image_size)
    neighbours = choose_neighbours(rec, views, settings)
    threads = threads or _cpu_threads()
    cache = (threads + 1) * (settings.neighbours + 1) + 1
    pixels = _Cache(lambda i: read_pixels(views[i], image_root, mask_of), cache)
    work_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    def depth_map(view: View) -> bool:
        began = time.perf_counter()
        path = work_dir / f"{view.index}.npy"
        path.unlink(missing_ok=True)
        depth = image_depth(
            view,
            [views[j] for j in neighbours[view.index]],
            pixels.get,
            sparse_points(rec, view),
            settings,
        )
        share = 0.0 if depth is None else float(np.isfinite(depth).mean())
        if depth is not None:
            np.save(path, depth)
        logger.info(
            "dense depth %d/%d, %s: %d neighbours, %.0f %% of its pixels, %.1f s",
            view.index + 1, len(views), view.name, len(neighbours[view.index]), 100 * share,
            time.perf_counter() - began,
        )  # fmt: skip
        return depth is not None

    def load(i: int) -> F32:  # a map `depth_map` wrote
        return np.asarray(np.load(work_dir / f"{i}.npy"), dtype=np.float32)

    depths = _Cache(load, cache)
    used: dict[int, NDArray[np.bool_]] = {}
    parts = []
    pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="mvs")
    try:
        made = [pool.submit(depth_map, view) for view in views]  # started in order
        for view in views:
            if not made[view.index].result():
                continue
            others = [
                (views[j], depths.get(j), pixels.get(j))
                for j in neighbours[view.index]
                if made[j].result()
            ]
            fused = fuse_image(
                view, depths.get(view.index), pixels.get(view.index), others, used, settings
            )
            parts.append(fused)
            logger.info(
                "fusion %d/%d, %s: %d points",
                view.index + 1, len(views), view.name, len(fused.counts),
            )  # fmt: skip
    finally:
        pool.shutdown(cancel_futures=True)  # on an error, the maps not yet begun are not made
    if not parts:
        empty = np.zeros((0, 3), dtype=np.float32)
        return PointCloud(empty, colors=np.zeros((0, 3), np.uint8), normals=empty), Visibility(
            np.zeros(1, np.int64), np.zeros(0, np.uint32)
        )
    fused = _Fused(
        xyz=np.concatenate([p.xyz for p in parts]),
        colours=np.concatenate([p.colours for p in parts]),
        normals=np.concatenate([p.normals for p in parts]),
        counts=np.concatenate([p.counts for p in parts]),
        indices=np.concatenate([p.indices for p in parts]),
    )
    logger.info(
        "CPU multi-view stereo: %d points from %d images in %.0f s",
        len(fused.counts), len(views), time.perf_counter() - start,
    )  # fmt: skip
    offsets = np.concatenate([[0], np.cumsum(fused.counts)])
    cloud = PointCloud(fused.xyz, colors=fused.colours, normals=fused.normals)
    return cloud, Visibility(offsets, fused.indices)
