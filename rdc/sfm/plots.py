"""Inspection plots (PNG, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pycolmap

from rdc.formats.colmap_model import images_by_name
from rdc.fsutil import atomic_path
from rdc.sfm.video_model import FilterReport


def _centres(rec: pycolmap.Reconstruction, names: list[str]) -> np.ndarray:
    by_name = images_by_name(rec)
    out = np.full((len(names), 3), np.nan)
    for i, name in enumerate(names):
        if name in by_name and rec.images[by_name[name]].has_pose:
            out[i] = rec.images[by_name[name]].projection_center()
    return out


def plot_filtered_trajectory(
    raw: pycolmap.Reconstruction,
    filtered: pycolmap.Reconstruction,
    metadata: pd.DataFrame,
    report: FilterReport,
    output: Path,
) -> None:
    """Camera centres against time, localized vs filtered, rejected frames marked."""
    names = list(metadata["image_path"])
    t = metadata["time"].to_numpy() / 1e6
    before, after = _centres(raw, names), _centres(filtered, names)
    rejected = np.isin(names, report.rejected)
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for axis, ax in enumerate(axes):
        ax.plot(t, before[:, axis], ".", ms=3, label="localized")
        ax.plot(t, after[:, axis], "-", lw=1, label="filtered and interpolated")
        ax.plot(t[rejected], before[rejected, axis], "rx", label="rejected")
        ax.set_ylabel("xyz"[axis] + " (m)")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
