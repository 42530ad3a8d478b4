"""Similarity alignment of trajectories (Umeyama) and rotation alignment, for the evaluator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Sim3:
    """`y = scale * rotation @ x + translation`."""

    scale: float
    rotation: F64
    translation: F64

    def apply(self, points: F64) -> F64:
        """Transform points (N, 3)."""
        return self.scale * points @ self.rotation.T + self.translation


def umeyama(source: F64, target: F64, with_scale: bool = True) -> Sim3:
    """Least-squares similarity mapping `source` (N, 3) onto `target` (N, 3), N >= 2.

    Umeyama (1991): minimises sum |target - (s R source + t)|^2.
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 2:
        raise ValueError(f"{src.shape=} {dst.shape=} but expected two (N >= 2, 3) arrays")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rotation = u @ sign @ vt
    var_s = (xs**2).sum() / len(src)
    scale = float(np.trace(np.diag(d) @ sign) / var_s) if with_scale and var_s > 0 else 1.0
    translation = mu_d - scale * rotation @ mu_s
    return Sim3(scale, rotation, translation)


def align_rotations(target: F64, source: F64) -> F64:
    """The rotation A (3, 3) minimising sum ||target_i - A @ source_i||_F (chordal mean).

    `target` and `source` are stacks (N, 3, 3) of rotations; used to compare
    camera orientations expressed in two frames (e.g. world and first camera).
    """
    m = np.einsum("nij,nkj->ik", target, source)  # sum target_i @ source_i^T
    u, _, vt = np.linalg.svd(m)
    sign = np.eye(3)
    if np.linalg.det(u @ vt) < 0:
        sign[2, 2] = -1.0
    return np.asarray(u @ sign @ vt)
