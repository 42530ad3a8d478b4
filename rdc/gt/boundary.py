"""Invalidating ground truth near occlusion boundaries, where the occluders are uncertain.

The occlusion geometry (a Poisson mesh and splats) places an object's outline
only to within some distance `radius_m` of where it really is: the mesh may
shrink a thin object by up to the splat threshold before splats take over,
and splats overhang the points by up to their half side. Within that band
of an occlusion boundary a pixel can get the background through the edge of
a foreground object (the mesh shrank) or the foreground where the background
is (the occluder overhangs). `boundary_mask` marks those pixels (the role of
ETH3D's splat radius, `--eth3d_splat_radius`).

A ground-truth pixel p of depth z is dropped when, within the band,

- an occluder is nearer than z / (1 + jump): a foreground edge whose true
  outline may cover p (the band is measured at the foreground's depth:
  `radius_m * f / d` pixels), or
- an occluder is farther than z * (1 + jump), or there is none: p may be a
  foreground point overhanging the background (band at p's depth).

A relative `jump` plus a slope allowance (`slope * r / f` over r pixels) keeps
slanted but continuous surfaces, whose depth changes steadily from pixel to
pixel, from counting as boundaries. Sliding minima and
maxima use the doubling trick (log of the window size passes of numpy
minimum/maximum); when the bands are narrow, only the neighbourhoods of the
(usually sparse) ground-truth pixels are looked at.
"""

from __future__ import annotations

import numpy as np

MAX_RADIUS_PX = 32
GATHER_MAX_RADIUS_PX = 2


def _sliding(a: np.ndarray, radius: int, axis: int, take_min: bool) -> np.ndarray:
    """Min (or max) of (H, W) `a` over [i - radius, i + radius] along `axis`, padded neutrally."""
    if radius <= 0:
        return a
    op = np.minimum if take_min else np.maximum
    window = 2 * radius + 1
    n = a.shape[axis]
    pad = ((radius, radius), (0, 0)) if axis == 0 else ((0, 0), (radius, radius))
    acc = np.pad(a, pad, constant_values=np.inf if take_min else -np.inf)

    def part(x: np.ndarray, start: int, stop: int) -> np.ndarray:
        return x[start:stop] if axis == 0 else x[:, start:stop]

    span = 1
    while 2 * span <= window:  # acc[i] = op over padded i .. i + 2 span - 1
        length = acc.shape[axis] - span
        acc = op(part(acc, 0, length), part(acc, span, span + length))
        span *= 2
    # two windows of `span`, at i and at i + window - span, cover the whole window
    return op(part(acc, 0, n), part(acc, window - span, window - span + n))


def sliding_extreme(a: np.ndarray, radius: int, take_min: bool) -> np.ndarray:
    """(H, W) min (or max) of `a` over the (2 radius + 1)^2 square around each pixel."""
    return _sliding(_sliding(a, radius, 0, take_min), radius, 1, take_min)


def _radius_px(depth: np.ndarray, radius_m: float, focal_px: float) -> np.ndarray:
    """Band half-width in pixels (0 to MAX_RADIUS_PX) for surfaces at `depth` metres."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.ceil(radius_m * focal_px / depth)
    r = np.where(np.isfinite(r), r, 0)
    return np.clip(r, 0, MAX_RADIUS_PX).astype(np.int64)


def boundary_mask(
    depth: np.ndarray,
    occlusion: np.ndarray,
    radius_m: float,
    focal_px: float,
    jump: float = 0.03,
    slope: float = 4.0,
    method: str = "auto",
) -> np.ndarray:
    """(H, W) bool: the ground-truth pixel lies in an occlusion boundary's uncertainty band.

    `depth` and `occlusion` are (H, W) float32 z-depths (metres, `inf` = none),
    `focal_px` the camera's mean focal length. Only pixels with a finite
    `depth` can be marked. A depth change counts as a boundary when it is more
    than `jump + slope * r / focal_px` relative over r pixels (a surface at
    incidence angle theta changes by about tan(theta) / focal_px per pixel;
    `slope` = 4 lets surfaces up to 76 degrees pass).

    `method`: `gather` looks at the neighbourhood of each ground-truth pixel
    only (fast when ground truth is sparse and bands are at most
    `GATHER_MAX_RADIUS_PX` wide), `filter` runs sliding minima and maxima over
    the whole map; `auto` picks. Both give the same mask.
    """
    valid = np.isfinite(depth)
    if radius_m <= 0 or not valid.any():
        return np.zeros(depth.shape, dtype=bool)
    nearest = min(float(depth.min()), float(occlusion.min()))  # inf is never the minimum
    widest = int(min(MAX_RADIUS_PX, np.ceil(radius_m * focal_px / nearest)))
    if method == "gather" or (method == "auto" and widest <= GATHER_MAX_RADIUS_PX):
        return _mask_by_gather(depth, occlusion, valid, radius_m, focal_px, jump, slope, widest)
    return _mask_by_filters(depth, occlusion, valid, radius_m, focal_px, jump, slope)


def _mask_by_gather(
    depth: np.ndarray,
    occlusion: np.ndarray,
    valid: np.ndarray,
    radius_m: float,
    focal_px: float,
    jump: float,
    slope: float,
    widest: int,
) -> np.ndarray:
    height, width = occlusion.shape
    flat = occlusion.reshape(-1)
    rows, cols = np.nonzero(valid)
    out = np.zeros(depth.shape, dtype=bool)
    interior = (
        (rows >= widest) & (rows < height - widest) & (cols >= widest) & (cols < width - widest)
    )
    for part in (interior, ~interior):
        r, c = rows[part], cols[part]
        if len(r) == 0:
            continue
        z = depth[r, c]
        band = np.float32(radius_m * focal_px)
        # radii as floats: ceil(band / inf) = 0, NaN compares false
        r_pixel = np.minimum(np.ceil(band / z), MAX_RADIUS_PX)
        far_limit = z * (1 + jump + np.float32(slope / focal_px) * r_pixel)
        base = r * width + c
        flagged = np.zeros(len(z), dtype=bool)
        for dy in range(-widest, widest + 1):
            for dx in range(-widest, widest + 1):
                reach = max(abs(dy), abs(dx))
                if part is interior:
                    q = flat[base + (dy * width + dx)]
                else:  # near the image border: NaN outside, neither nearer nor farther
                    inside = (r + dy >= 0) & (r + dy < height) & (c + dx >= 0) & (c + dx < width)
                    q = flat[np.where(inside, base + (dy * width + dx), 0)]
                    q = np.where(inside, q, np.float32(np.nan))
                with np.errstate(invalid="ignore", divide="ignore"):
                    r_q = np.minimum(np.ceil(band / q), MAX_RADIUS_PX)
                    near_limit = q * (1 + jump + np.float32(slope / focal_px) * r_q)
                    flagged |= (reach <= r_q) & (near_limit < z)
                    flagged |= (reach <= r_pixel) & (q > far_limit)
        out[r[flagged], c[flagged]] = True
    return out


def _mask_by_filters(
    depth: np.ndarray,
    occlusion: np.ndarray,
    valid: np.ndarray,
    radius_m: float,
    focal_px: float,
    jump: float,
    slope: float,
) -> np.ndarray:
    out = np.zeros(depth.shape, dtype=bool)
    # a nearer occluder whose band (at its own depth) reaches the pixel
    occluder_radius = _radius_px(occlusion, radius_m, focal_px)
    counts = np.bincount(occluder_radius.ravel(), minlength=MAX_RADIUS_PX + 1)
    for r in np.flatnonzero(counts[1:]) + 1:
        layer = np.where(occluder_radius == r, occlusion, np.float32(np.inf))
        nearest = sliding_extreme(layer.astype(np.float32), int(r), take_min=True)
        out |= valid & (nearest * np.float32(1 + jump + slope * r / focal_px) < depth)
    # a farther occluder (or none) within the band at the pixel's own depth
    pixel_radius = _radius_px(depth, radius_m, focal_px)
    counts = np.bincount(pixel_radius[valid], minlength=MAX_RADIUS_PX + 1)
    for r in np.flatnonzero(counts[1:]) + 1:
        farthest = sliding_extreme(occlusion, int(r), take_min=False)
        here = valid & (pixel_radius == r)
        out |= here & (farthest > depth * np.float32(1 + jump + slope * r / focal_px))
    return out
