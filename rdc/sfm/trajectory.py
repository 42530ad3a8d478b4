"""Trajectory filtering of a localized video (the original's `filter_colmap_model.py`).

A drone cannot jump: a frame whose localized pose deviates from a smooth fit of
its neighbours is a localization failure. For one video, in time order:

1. Quaternions are made sign-continuous (q and -q are the same rotation).
2. Missing frames (not registered, or already rejected) are filled by linear
   interpolation of camera centres and slerp of rotations, so that a
   Savitzky-Golay filter (`degree`, window `window_s` seconds) can run on the
   uniform sequence.
3. Frames farther than `threshold_t` (metres) or `threshold_q` (radians) from the
   filtered trajectory are rejected. Only local maxima of the deviation are
   rejected at a time, since an outlier also drags its neighbours' fit, and the
   fit is redone until no frame exceeds the thresholds.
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


@dataclass(frozen=True, kw_only=True)
class FilterSettings:
    degree: int = 3
    """Polynomial degree of the Savitzky-Golay filter."""
    window_s: float = 0.1
    """Half-width of the filter's time window (seconds): the window is 2 * window_s * fps + 1."""
    threshold_t: float = 0.01
    """Largest distance between a camera centre and the filtered trajectory (metres)."""
    threshold_q: float = 5e-3
    """Largest rotation angle between a pose and the filtered trajectory (radians)."""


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


def _deviation_score(
    times: NDArray[np.float64],
    centres: NDArray[np.float64],
    quats: NDArray[np.float64],
    keep: NDArray[np.bool_],
    length: int,
    settings: FilterSettings,
) -> NDArray[np.float64]:
    """Deviation of each kept frame from the filtered trajectory, in thresholds (-inf elsewhere).

    The filter runs over the span of kept frames only (gaps filled inside it), with
    polynomial fits at its ends, so nothing is extrapolated.
    """
    n = len(times)
    score = np.full(n, -np.inf)
    first, last = np.flatnonzero(keep)[[0, -1]]
    span = slice(first, last + 1)
    filled_c, filled_q = _fill(times[span], centres[span], quats[span], keep[span])
    size = min(length, (last - first + 1) if (last - first) % 2 == 0 else (last - first))
    if size <= settings.degree:
        return score
    smooth_c = savgol_filter(filled_c, size, settings.degree, axis=0, mode="interp")
    smooth_q = savgol_filter(filled_q, size, settings.degree, axis=0, mode="interp")
    smooth_q /= np.linalg.norm(smooth_q, axis=1, keepdims=True)
    kept = keep[span]
    dev_t = np.linalg.norm(centres[span][kept] - smooth_c[kept], axis=1)
    cos_half = np.clip(np.abs(np.sum(quats[span][kept] * smooth_q[kept], axis=1)), 0.0, 1.0)
    dev_q = 2.0 * np.arccos(cos_half)
    local = np.full(last - first + 1, -np.inf)
    local[kept] = np.maximum(dev_t / settings.threshold_t, dev_q / settings.threshold_q)
    score[span] = local
    return score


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

    if keep.sum() > settings.degree + 1 and length > settings.degree:
        for _ in range(MAX_ITERATIONS):
            score = _deviation_score(times, centres, quats, keep, length, settings)
            # Reject only the worst frame of each filter window: an outlier drags the fit of
            # its neighbours, which are judged again once it is gone.
            window_max = maximum_filter1d(score, size=length, mode="constant", cval=-np.inf)
            reject = keep & (score > 1.0) & (score >= window_max)
            if not reject.any():
                break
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
        "trajectory: %d frames, %d registered, %d rejected, %d interpolated",
        n,
        registered.sum(),
        rejected.sum(),
        interpolated.sum(),
    )
    return FilteredTrajectory(out_c, out_q, rejected, interpolated)
