"""Sky masks: keep feature extraction off the sky (moving clouds, no fixed points).

The mask of `<colmap_img_root>/rel/x.jpg` is `<mask_root>/rel/x.jpg.png` (COLMAP's
`ImageReader.mask_path` convention): an 8-bit PNG, 255 where features may be
found, 0 on the sky. The kept (white) region is eroded by `EROSION_PX` pixel, so
the sky's border is masked too.

Two detectors:

- **classical** (default, no weights): the sky is the bright, smooth region
  connected to the top border. At a working size of at most `working_size`
  pixels, pixels with little local gradient, bright enough, and either blue or
  bright white-grey (overcast) are candidates; the connected candidate regions
  touching the top border are the seed. A smooth colour model (a quadratic in
  the pixel coordinates, per channel) is fitted to the seed; the sky is then
  the seed's pixels within `colour_tolerance` of the model, grown pixel by
  pixel into the band along its border (the texture test leaves it out) while
  each new pixel's colour stays within `grow_tolerance` of its sky neighbours,
  with small enclosed holes (wires, birds) filled. The mask is brought back to full
  size.
- **network** (`--method network --model_path FILE`, torch needed): an
  ENet-style segmentation network with the Cityscapes classes
  (`rdc.media.sky_network`); the pixels of class 'sky' are the sky.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

EROSION_PX = 1
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png")

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, kw_only=True)
class ClassicalSkySettings:
    """Parameters of the classical detector; colours and gradients in [0, 1] units."""

    working_size: int = 640
    """Largest side of the image the detector works on, pixels."""
    texture_max: float = 0.025
    """Largest mean gradient magnitude (per pixel, 5x5 window) of a sky candidate."""
    min_brightness: float = 0.3
    """Smallest luminance of a sky candidate."""
    min_blue_excess: float = 0.04
    """A blue sky candidate's blue exceeds its red by at least this."""
    min_white_brightness: float = 0.65
    """Smallest luminance of a white or grey (overcast) sky candidate that is not blue."""
    max_red_excess: float = 0.08
    """A white or grey candidate's red may exceed its blue by at most this."""
    colour_tolerance: float = 0.07
    """Largest distance (RGB, Euclidean) between a sky pixel and the fitted sky model."""
    grow_px: int = 12
    """How far (working pixels) the sky may grow into the band along its border."""
    grow_tolerance: float = 0.05
    """Largest distance (RGB) between a pixel the sky grows into and its sky neighbours' mean."""
    hole_fraction: float = 0.002
    """Enclosed non-sky regions smaller than this fraction of the image become sky."""
    min_seed_fraction: float = 0.002
    """Less sky than this fraction of the image counts as no sky at all."""


def _fit_colour_model(
    rgb: np.ndarray, seed: BoolArray, max_samples: int = 4000
) -> np.ndarray | None:
    """`(H, W, 3)` predicted sky colour: per channel, a quadratic in (x, y) fitted to `seed`."""
    ys, xs = np.nonzero(seed)
    if len(ys) < 12:
        return None
    if len(ys) > max_samples:
        pick = np.linspace(0, len(ys) - 1, max_samples).astype(np.int64)
        ys, xs = ys[pick], xs[pick]
    h, w = seed.shape
    scale = float(max(h, w))

    def design(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u, v = x / scale, y / scale
        return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)

    coefficients, *_ = np.linalg.lstsq(design(xs, ys), rgb[ys, xs], rcond=None)
    grid_y, grid_x = np.mgrid[0:h, 0:w].astype(np.float32)
    model: np.ndarray = (design(grid_x, grid_y) @ coefficients.astype(np.float32)).astype(
        np.float32
    )
    return model


def _touching_top(candidate: BoolArray) -> BoolArray:
    """The connected regions (8-connectivity) of `candidate` that touch the top row."""
    count, labels = cv2.connectedComponents(candidate.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros_like(candidate)
    top = np.unique(labels[0][labels[0] > 0])
    return np.isin(labels, top)


def _fill_small_holes(sky: BoolArray, max_area: int) -> BoolArray:
    """Non-sky regions not touching the border and smaller than `max_area` become sky."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (~sky).astype(np.uint8), connectivity=4
    )
    h, w = sky.shape
    out = sky.copy()
    for label in range(1, count):
        x, y, bw, bh, area = stats[label]
        on_border = x == 0 or y == 0 or x + bw == w or y + bh == h
        if not on_border and area <= max_area:
            out[labels == label] = True
    return out


def _grow(
    sky: BoolArray, rgb: np.ndarray, allowed: BoolArray, steps: int, tolerance: float
) -> BoolArray:
    """Grow `sky` pixel by pixel (up to `steps`) into `allowed` pixels whose colour is within
    `tolerance` of the mean colour of their sky neighbours (3x3): the smooth band along
    the horizon that the texture test left out, never across an edge. Each step looks only
    at the ring's bounding box and a pixel around it (the same result, at a fraction of
    the cost: the ring is a thin band)."""
    kernel = np.ones((3, 3), np.uint8)
    sky = sky.copy()
    h, w = sky.shape
    for _ in range(steps):
        ring = cv2.dilate(sky.astype(np.uint8), kernel).astype(bool) & ~sky & allowed
        rows, cols = np.flatnonzero(ring.any(axis=1)), np.flatnonzero(ring.any(axis=0))
        if not len(rows):
            break
        box = (
            slice(max(rows[0] - 1, 0), min(rows[-1] + 2, h)),
            slice(max(cols[0] - 1, 0), min(cols[-1] + 2, w)),
        )
        part = sky[box].astype(np.float32)
        weight = np.asarray(cv2.blur(part, (3, 3)), np.float32)
        total = np.asarray(cv2.blur(rgb[box] * part[..., None], (3, 3)), np.float32)
        mean = total / np.maximum(weight, 1e-6)[..., None]
        close = ring[box] & (np.linalg.norm(rgb[box] - mean, axis=-1) <= tolerance)
        if not close.any():
            break
        sky[box] |= close
    return sky


def detect_sky_classical(
    image_rgb: npt.NDArray[np.uint8], settings: ClassicalSkySettings | None = None
) -> BoolArray:
    """`(H, W)` True on the sky of an `(H, W, 3)` RGB image (see the module docstring)."""
    s = settings or ClassicalSkySettings()
    h, w = image_rgb.shape[:2]
    factor = min(1.0, s.working_size / max(h, w))
    small: np.ndarray = image_rgb
    if factor < 1.0:
        small = cv2.resize(
            image_rgb, (round(w * factor), round(h * factor)), interpolation=cv2.INTER_AREA
        )
    rgb = small.astype(np.float32) / 255.0
    luminance = rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    blurred = cv2.GaussianBlur(luminance, (0, 0), 1.0)
    gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    texture = cv2.blur(np.hypot(gx, gy), (5, 5))
    blue_excess = rgb[..., 2] - rgb[..., 0]
    blue = blue_excess >= s.min_blue_excess
    white = (luminance >= s.min_white_brightness) & (-blue_excess <= s.max_red_excess)
    candidate = (texture <= s.texture_max) & (luminance >= s.min_brightness) & (blue | white)
    seed = _touching_top(candidate)
    area = seed.size
    if seed.sum() < s.min_seed_fraction * area:
        return np.zeros((h, w), dtype=bool)
    model = _fit_colour_model(rgb, seed)
    if model is None:
        return np.zeros((h, w), dtype=bool)
    fits = np.linalg.norm(rgb - model, axis=-1) <= s.colour_tolerance
    sky = _touching_top(seed & fits)
    sky = _grow(sky, rgb, luminance >= s.min_brightness, s.grow_px, s.grow_tolerance)
    sky = _fill_small_holes(sky, int(s.hole_fraction * area))
    if sky.sum() < s.min_seed_fraction * area:
        return np.zeros((h, w), dtype=bool)
    if factor < 1.0:
        up = cv2.resize(sky.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        return np.asarray(up >= 0.5)
    return sky


def mask_from_sky(sky: BoolArray, erosion_px: int = EROSION_PX) -> npt.NDArray[np.uint8]:
    """The COLMAP mask: 255 where features are kept, 0 on the sky and `erosion_px` around it."""
    keep = np.where(sky, 0, 255).astype(np.uint8)
    if erosion_px > 0:
        size = 2 * erosion_px + 1
        kernel = np.ones((size, size), np.uint8)
        keep = np.asarray(cv2.erode(keep, kernel, borderType=cv2.BORDER_REPLICATE), np.uint8)
    return keep


def mask_path_for(image: Path, colmap_img_root: Path, mask_root: Path) -> Path:
    """`<mask_root>/<image relative to colmap_img_root>.png`.

    Raises `RdcError` when `image` is not under `colmap_img_root`.
    """
    try:
        relative = Path(image).resolve().relative_to(Path(colmap_img_root).resolve())
    except ValueError as error:
        raise RdcError(
            f"the image is not under --colmap_img_root {colmap_img_root}",
            path=image,
            fix="give an --img_dir inside --colmap_img_root",
        ) from error
    return Path(mask_root) / relative.parent / f"{relative.name}.png"


def find_images(img_dir: Path, extensions: Sequence[str] = IMAGE_EXTENSIONS) -> list[Path]:
    """Image files under `img_dir`, recursively, sorted."""
    wanted = {e.lower() if e.startswith(".") else f".{e.lower()}" for e in extensions}
    if Path(img_dir).is_file():
        return [Path(img_dir)]
    return sorted(p for p in Path(img_dir).rglob("*") if p.is_file() and p.suffix.lower() in wanted)


def read_rgb(path: Path) -> npt.NDArray[np.uint8]:
    """An image as `(H, W, 3)` uint8 RGB; `RdcError` when it cannot be read."""
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise RdcError("cannot read this image", path=path, fix="check the file, or remove it")
    return np.ascontiguousarray(image[..., ::-1])


def write_mask(mask: npt.NDArray[np.uint8], path: Path) -> None:
    """Write a PNG mask atomically."""
    ok, buffer = cv2.imencode(".png", mask)
    if not ok:
        raise OSError(f"PNG encoding failed for {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.part")
    partial.write_bytes(buffer.tobytes())
    os.replace(partial, path)


def generate_sky_masks(
    images: Iterable[Path],
    colmap_img_root: Path,
    mask_root: Path,
    *,
    method: str = "classical",
    model_path: Path | None = None,
    batch_size: int = 8,
    overwrite: bool = False,
    settings: ClassicalSkySettings | None = None,
    workers: int | None = None,
) -> list[Path]:
    """Write the mask of every image; return the mask paths (existing ones included).

    Masks already there are kept unless `overwrite`. `method` is `classical` or
    `network` (then `model_path` is the checkpoint, `batch_size` images per batch).
    """
    todo: list[tuple[Path, Path]] = []
    masks: list[Path] = []
    for image in images:
        target = mask_path_for(image, colmap_img_root, mask_root)
        masks.append(target)
        if overwrite or not target.is_file():
            todo.append((Path(image), target))
    if not todo:
        return masks
    if method == "classical":

        def one(job: tuple[Path, Path]) -> None:
            image, target = job
            write_mask(mask_from_sky(detect_sky_classical(read_rgb(image), settings)), target)

        with ThreadPoolExecutor(workers or max(1, os.cpu_count() or 1)) as pool:
            for _ in tqdm(pool.map(one, todo), total=len(todo), desc="sky masks", disable=None):
                pass
    elif method == "network":
        if model_path is None:
            raise RdcError("the network method needs a checkpoint", fix="give --model_path FILE")
        from rdc.media.sky_network import SkyNetwork

        network = SkyNetwork.load(model_path)
        by_size: dict[tuple[int, ...], list[tuple[np.ndarray, Path]]] = {}
        progress = tqdm(total=len(todo), desc="sky masks", disable=None)

        def flush(batch: list[tuple[np.ndarray, Path]]) -> None:
            skies = network.detect(np.stack([image for image, _ in batch]))
            for sky, (_, target) in zip(skies, batch, strict=True):
                write_mask(mask_from_sky(sky), target)
            progress.update(len(batch))

        for image, target in todo:
            rgb = read_rgb(image)
            batch = by_size.setdefault(rgb.shape, [])
            batch.append((rgb, target))
            if len(batch) >= max(1, batch_size):
                flush(batch)
                by_size[rgb.shape] = []
        for batch in by_size.values():
            if batch:
                flush(batch)
        progress.close()
    else:
        raise RdcError(f"unknown sky mask method {method!r}", fix="use classical or network")
    logger.info("%d sky masks written under %s", len(todo), mask_root)
    return masks
