"""Trajectory filtering of a localized video (the original's `filter_colmap_model.py`).

A drone cannot jump: a frame whose localized pose deviates from a smooth fit of
its neighbours is a localization failure. For one video, in time order:

1. Quaternions are made sign-continuous (q and -q are the same rotation).
2. Missing frames (not registered, or already rejected) are filled by linear
   interpolation of camera centres and slerp of rotations, so that a
   Savitzky-Golay filter (`degree`, window `window_s` seconds) can run on the
   uniform sequence.
3. Frames farther than a threshold from the filtered trajectory, in position
   (metres) or rotation (radians), are rejected. The thresholds are the video's own:
   `noise_multiple` times the median deviation of its registered frames from the
   first fit (a robust scale of its localization noise, which outliers do not move),
   never below `threshold_t` and `threshold_q` (the original's fixed 1 cm and
   5e-3 rad, all there is with `noise_multiple=None`). So a frame is rejected for
   being an outlier of its video, not for a localization noise of a few centimetres
   that every frame of a video filmed from 50 m has. Only local maxima of the
   deviation are rejected at a time, since an outlier also drags its neighbours'
   fit, and the fit is redone until no frame exceeds the thresholds.
4. Rejected and unregistered frames between the first and the last kept frame
   are interpolated (linear centres, slerp rotations); frames outside that span
   are never extrapolated and stay unlocalized. Kept frames keep their pose.

Poses are `cam_from_world`; positions are camera centres in the world frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import maximum_filter1d
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation, Slerp

logger = logging.getLogger(__name__)

MAX_ITERATIONS = 20
NOISE_MULTIPLE = 4.0
"""`FilterSettings.noise_multiple`'s default (module docstring, step 3)."""


@dataclass(frozen=True, kw_only=True)
class FilterSettings:
    degree: int = 3
    """Polynomial degree of the Savitzky-Golay filter."""
    window_s: float = 0.1
    """Half-width of the filter's time window (seconds): the window is 2 * window_s * fps + 1."""
    threshold_t: float = 0.01
    """Largest distance between a camera centre and the filtered trajectory (metres); with
    `noise_multiple`, the least the threshold is."""
    threshold_q: float = 5e-3
    """Largest rotation angle between a pose and the filtered trajectory (radians); with
    `noise_multiple`, the least the threshold is."""
    noise_multiple: float | None = NOISE_MULTIPLE
    """The thresholds are this many times the video's median deviation from the first fit
    (at least `threshold_t`, `threshold_q`); None: the fixed thresholds, as the original."""


@dataclass(frozen=True)
class FilteredTrajectory:
    centres: NDArray[np.float64]
    """(N, 3) camera centres in the world frame; nan where not localized."""
    quats_xyzw: NDArray[np.float64]
    """(N, 4) `cam_from_world` rotations, scipy order (x, y, z, w); nan where not localized."""
    rejected: NDArray[np.bool_]
    """Registered frames whose pose was rejected as an outlier."""
    interpolated: NDArray[np.bool_]
    """Frames whose pose is interpolated (rejected, or not registered, inside the kept span)."""
    threshold_t: float = 0.0
    """The position threshold used (metres)."""
    threshold_q: float = 0.0
    """The rotation threshold used (radians)."""
    rejected_for_rotation: NDArray[np.bool_] | None = None
    """Of the rejected frames, those whose rotation was the farther off (in thresholds);
    the others were rejected for their position."""

    @property
    def localized(self) -> NDArray[np.bool_]:
        return np.all(np.isfinite(self.centres), axis=1)


def _sign_continuous(quats: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.float64]:
    """`quats` with signs flipped so that consecutive `valid` ones have a positive dot product."""
    out = quats.copy()
    index = np.flatnonzero(valid)
    if len(index) < 2:
        return out
    dots = np.sum(quats[index[1:]] * quats[index[:-1]], axis=1)
    signs = np.cumprod(np.concatenate([[1.0], np.where(dots < 0, -1.0, 1.0)]))
    out[index] *= signs[:, None]
    return out


def _fill(
    times: NDArray[np.float64],
    centres: NDArray[np.float64],
    quats: NDArray[np.float64],
    keep: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centres and rotations at every time, interpolated from the `keep` frames (held at ends)."""
    t_keep = times[keep]
    filled_c = np.stack([np.interp(times, t_keep, centres[keep, i]) for i in range(3)], axis=1)
    slerp = Slerp(t_keep, Rotation.from_quat(quats[keep]))
    clipped = np.clip(times, t_keep[0], t_keep[-1])
    filled_q = slerp(clipped).as_quat()
    filled_q = _sign_continuous(filled_q, np.ones(len(times), dtype=bool))
    # Align with the sign of the kept quaternions so that deviations are comparable.
    if np.dot(filled_q[keep][0], quats[keep][0]) < 0:
        filled_q *= -1
    return filled_c, filled_q


def _deviations(
    times: NDArray[np.float64],
    centres: NDArray[np.float64],
    quats: NDArray[np.float64],
    keep: NDArray[np.bool_],
    length: int,
    degree: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distance (m) and rotation angle (rad) of each kept frame from the filtered
    trajectory (NaN elsewhere, and everywhere when the span is too short to filter).

    The filter runs over the span of kept frames only (gaps filled inside it), with
    polynomial fits at its ends, so nothing is extrapolated.
    """
    n = len(times)
    dev_t, dev_q = np.full(n, np.nan), np.full(n, np.nan)
    first, last = np.flatnonzero(keep)[[0, -1]]
    span = slice(first, last + 1)
    filled_c, filled_q = _fill(times[span], centres[span], quats[span], keep[span])
    size = min(length, (last - first + 1) if (last - first) % 2 == 0 else (last - first))
    if size <= degree:
        return dev_t, dev_q
    smooth_c = savgol_filter(filled_c, size, degree, axis=0, mode="interp")
    smooth_q = savgol_filter(filled_q, size, degree, axis=0, mode="interp")
    smooth_q /= np.linalg.norm(smooth_q, axis=1, keepdims=True)
    rows = np.flatnonzero(keep[span]) + first
    dev_t[rows] = np.linalg.norm(centres[rows] - smooth_c[rows - first], axis=1)
    cos_half = np.clip(np.abs(np.sum(quats[rows] * smooth_q[rows - first], axis=1)), 0.0, 1.0)
    dev_q[rows] = 2.0 * np.arccos(cos_half)
    return dev_t, dev_q


def _thresholds(
    dev_t: NDArray[np.float64], dev_q: NDArray[np.float64], settings: FilterSettings
) -> tuple[float, float]:
    """The position and rotation thresholds of a video from its first fit's deviations."""
    if settings.noise_multiple is None or not np.isfinite(dev_t).any():
        return settings.threshold_t, settings.threshold_q
    k = settings.noise_multiple
    return (
        max(settings.threshold_t, k * float(np.nanmedian(dev_t))),
        max(settings.threshold_q, k * float(np.nanmedian(dev_q))),
    )


def _window(times: NDArray[np.float64], settings: FilterSettings, n: int) -> int:
    dt = np.median(np.diff(times)) if n > 1 else 1.0
    fps = 1.0 / dt if dt > 0 else 1.0
    length = 2 * int(settings.window_s * fps) + 1
    length = min(length, n if n % 2 == 1 else n - 1)
    return length


def filter_trajectory(
    times_s: NDArray[np.float64],
    centres: NDArray[np.float64],
    quats_xyzw: NDArray[np.float64],
    settings: FilterSettings | None = None,
) -> FilteredTrajectory:
    """Reject impossible poses of a video and interpolate the gaps (see the module docstring).

    `times_s` (N,) must increase; `centres` (N, 3) and `quats_xyzw` (N, 4) hold
    nan for frames that were not registered.
    """
    settings = settings or FilterSettings()
    times = np.asarray(times_s, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.float64)
    quats = np.asarray(quats_xyzw, dtype=np.float64)
    n = len(times)
    if centres.shape != (n, 3) or quats.shape != (n, 4):
        raise ValueError(f"{times.shape=}, {centres.shape=}, {quats.shape=}: expected N, Nx3, Nx4")
    if n > 1 and np.any(np.diff(times) <= 0):
        raise ValueError("times_s must be strictly increasing")
    registered = np.all(np.isfinite(centres), axis=1) & np.all(np.isfinite(quats), axis=1)
    quats = quats.copy()
    quats[registered] /= np.linalg.norm(quats[registered], axis=1, keepdims=True)
    quats = _sign_continuous(quats, registered)
    keep = registered.copy()
    length = _window(times, settings, n)
    threshold_t, threshold_q = settings.threshold_t, settings.threshold_q
    for_rotation = np.zeros(n, dtype=bool)

    if keep.sum() > settings.degree + 1 and length > settings.degree:
        for iteration in range(MAX_ITERATIONS):
            dev_t, dev_q = _deviations(times, centres, quats, keep, length, settings.degree)
            if iteration == 0:
                threshold_t, threshold_q = _thresholds(dev_t, dev_q, settings)
            ratio_t, ratio_q = dev_t / threshold_t, dev_q / threshold_q
            score = np.nan_to_num(np.fmax(ratio_t, ratio_q), nan=-np.inf)
            # Reject only the worst frame of each filter window: an outlier drags the fit of
            # its neighbours, which are judged again once it is gone.
            window_max = maximum_filter1d(score, size=length, mode="constant", cval=-np.inf)
            reject = keep & (score > 1.0) & (score >= window_max)
            if not reject.any():
                break
            for_rotation |= reject & (ratio_q > ratio_t)
            keep &= ~reject
            if keep.sum() <= settings.degree + 1:
                break
    else:
        logger.warning("too few registered frames (%d) to filter the trajectory", keep.sum())

    rejected = registered & ~keep
    out_c = np.full((n, 3), np.nan)
    out_q = np.full((n, 4), np.nan)
    interpolated = np.zeros(n, dtype=bool)
    if keep.sum() >= 2:
        first, last = np.flatnonzero(keep)[[0, -1]]
        span = np.zeros(n, dtype=bool)
        span[first : last + 1] = True
        filled_c, filled_q = _fill(times, centres, quats, keep)
        out_c[span] = filled_c[span]
        out_q[span] = filled_q[span]
        interpolated = span & ~keep
    out_c[keep] = centres[keep]
    out_q[keep] = quats[keep]
    logger.info(
        "trajectory: %d frames, %d registered, %d rejected (%d for their rotation; thresholds "
        "%.3f m, %.2f deg), %d interpolated",
        n,
        registered.sum(),
        rejected.sum(),
        (for_rotation & rejected).sum(),
        threshold_t,
        np.degrees(threshold_q),
        interpolated.sum(),
    )
    return FilteredTrajectory(
        out_c, out_q, rejected, interpolated, threshold_t, threshold_q, for_rotation & rejected
    )
