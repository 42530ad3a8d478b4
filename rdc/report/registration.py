"""The registration section: the similarity step 8 found (`matrix_thorough.txt`) and how
far the reconstruction's cloud lies from the lidar once moved by it.

The residual of each reconstructed point (a sample of `RECONSTRUCTION_POINTS`) is its
distance to the nearest lidar point (a sample of at most `LIDAR_POINTS`, within a few
metres of the reconstruction): the lidar's sampling adds about half its point spacing.
"""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rdc.frames import similarity_scale
from rdc.report.clouds import lidar_points, sample_ply, transformed
from rdc.report.context import ReportContext
from rdc.report.html import Markup, figure, join, missing, number, paragraph, percent, table
from rdc.report.plots import new_figure, save

RECONSTRUCTION_POINTS = 50_000
LIDAR_POINTS = 2_000_000
CROP_MARGIN_M = 2.0
PLANE_RADIUS_M = 0.5
_ICP_LINE = re.compile(r"registration: (scale .*)$")


def similarity(matrix: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(scale, rotation angle in degrees, translation) of a 4 x 4 similarity."""
    linear = matrix[:3, :3]
    scale = similarity_scale(matrix)
    rotation = linear / scale if scale > 0 else linear
    # Through the quaternion, not arccos((trace - 1) / 2): that loses half the digits near 0
    # (a rotation of none read as 1.7e-6 degrees)
    angle = Rotation.from_matrix(rotation).magnitude()
    return scale, float(np.degrees(angle)), matrix[:3, 3].copy()


def _crop(points: np.ndarray, around: np.ndarray, margin: float) -> np.ndarray:
    """The indices of `points` within `margin` of the bounding box of `around`."""
    low, high = around.min(axis=0) - margin, around.max(axis=0) + margin
    return np.flatnonzero(np.all((points >= low) & (points <= high), axis=1))


def residuals_m(ctx: ReportContext, matrix: np.ndarray) -> tuple[np.ndarray, str] | None:
    """Distance (m) of each sampled reconstructed point, registered, to the lidar, and how
    it was measured; None without both clouds.

    With the lidar's normals (`Lidar/lidar_with_normals.ply`, step 9, in the
    reconstruction's frame): the distance along the normal of the nearest lidar point when
    that point is within `PLANE_RADIUS_M`, so that the lidar's point spacing does not count,
    else the distance to it. Without: the distance to the nearest lidar point."""
    workspace = ctx.layout.workspace
    if not workspace.georef_dense_ply.is_file():
        return None
    reconstruction = sample_ply(workspace.georef_dense_ply, RECONSTRUCTION_POINTS)
    scale = similarity_scale(matrix)
    if workspace.lidar_with_normals.is_file():
        lidar, normals = sample_ply(workspace.lidar_with_normals, LIDAR_POINTS, normals=True)
        if normals is not None:
            keep = _crop(lidar, reconstruction, CROP_MARGIN_M / scale)
            if keep.size:
                lidar, normals = lidar[keep], normals[keep]
                distance, index = cKDTree(lidar).query(reconstruction, k=1, workers=1)
                along = np.abs(((reconstruction - lidar[index]) * normals[index]).sum(axis=1))
                within = distance * scale < PLANE_RADIUS_M
                result = np.where(within, along, distance) * scale
                return result, (
                    "the distance to the lidar's surface: along the normal of the nearest lidar "
                    f"point (Lidar/lidar_with_normals.ply) when it is within {PLANE_RADIUS_M} m, "
                    "else to that point"
                )
    scan = lidar_points(ctx, LIDAR_POINTS)
    if scan is None:
        return None
    registered = transformed(reconstruction, matrix)
    near = scan[_crop(scan, registered, CROP_MARGIN_M)]
    if len(near) == 0:
        return np.full(len(registered), np.inf), "no lidar point near the reconstruction"
    distance, _ = cKDTree(near).query(registered, k=1, workers=1)
    return np.asarray(distance, dtype=np.float64), (
        "the distance to the nearest lidar point (no lidar normals yet, step 9: the lidar's "
        "point spacing adds to it)"
    )


def section(ctx: ReportContext) -> Markup:
    """The registration section."""
    workspace = ctx.layout.workspace
    matrix = ctx.registration()
    if matrix is None:
        what = "unreadable" if workspace.matrix_thorough.is_file() else "not done"
        ctx.note_missing(f"lidar registration {what} (step 8: {workspace.matrix_thorough})")
        ctx.at_a_glance("lidar registration", what)
        return missing(f"No registration matrix ({what}): {workspace.matrix_thorough}.")
    scale, angle, translation = similarity(matrix)
    glance = f"scale {number(scale, 5)}, rotation {number(angle, 3, 'degrees')}"
    rows = [
        ["scale (lidar metres per reconstruction unit)", number(scale, 5)],
        ["rotation", number(angle, 3, "degrees")],
        [
            "translation",
            f"{number(float(np.linalg.norm(translation)), 3, 'm')} "
            f"({', '.join(number(float(v), 3) for v in translation)})",
        ],
    ]
    icp = _icp_line(ctx)
    if icp:
        rows.append(["the registration's own figures (log)", icp])
    parts = [
        paragraph(
            "matrix_thorough.txt maps the reconstruction onto the lidar "
            f"({workspace.matrix_thorough}):"
        ),
        table(None, rows),
    ]
    if not workspace.lidar_mlp.is_file():
        parts.append(
            paragraph(
                "No lidar scan (main_pipeline_no_lidar.py): the reconstruction's own cleaned cloud "
                "is the ground truth, with the identity registration."
            )
        )
        ctx.at_a_glance("lidar registration", "none: no lidar, identity (" + glance + ")")
        return join(parts)
    found = residuals_m(ctx, matrix)
    if found is None:
        ctx.note_missing(
            "registration residuals: no reconstruction cloud (step 7) or no lidar (step 1)"
        )
        parts.append(
            missing(
                "No residuals: the reconstruction's cloud (step 7) or the lidar (step 1) "
                "is missing."
            )
        )
        return join(parts)
    distances, how = found
    parts.append(_histogram(ctx, distances, how))
    finite = distances[np.isfinite(distances)]
    if finite.size:
        glance += (
            f"; residuals: median {number(float(np.median(finite)), 3, 'm')}, 90 % within "
            f"{number(float(np.quantile(finite, 0.9)), 3, 'm')}"
        )
    ctx.at_a_glance("lidar registration", glance)
    return join(parts)


def _icp_line(ctx: ReportContext) -> str:
    if ctx.log is None or not ctx.log.is_file():
        return ""
    found = ""
    with open(ctx.log, encoding="utf-8", errors="replace") as file:
        for line in file:
            match = _ICP_LINE.search(line.rstrip())
            if match and "rdc.lidar.registration" in line:
                found = match.group(1)
    return found


def _histogram(ctx: ReportContext, distances: np.ndarray, how: str) -> Markup:
    finite = distances[np.isfinite(distances)]
    fig, ax = new_figure(8.0, 3.8)
    top = float(np.quantile(finite, 0.99)) if finite.size else 1.0
    ax.hist(np.clip(finite, 0, top), bins=60, range=(0, max(top, 1e-3)), color="#1565c0")
    ax.set_xlabel("distance to the lidar (m); the last bar holds the farthest 1 %")
    ax.set_ylabel("reconstructed points")
    ax.set_title("Residuals of the registered reconstruction")
    ax.grid(True, alpha=0.3)
    name = save(fig, ctx.out, "registration_residuals.png")
    caption = (
        f"{len(distances):,} points of the reconstruction's cloud (Thorough/georef_dense.ply, a "
        f"sample), registered by matrix_thorough.txt; {how}. Median "
        f"{number(float(np.median(finite)) if finite.size else None, 3, 'm')}, 90 % within "
        f"{number(float(np.quantile(finite, 0.9)) if finite.size else None, 3, 'm')}; "
        f"{percent(float((finite < 0.05).mean()) if finite.size else None)} within 5 cm, "
        f"{percent(float((finite < 0.2).mean()) if finite.size else None)} within 20 cm. The "
        "far ones are surfaces the lidar did not see (walls, for an airborne scan) or the "
        "reconstruction's outliers (step 8 removes them, --SOR, before registering)."
    )
    return figure(name, caption, alt="histogram of the registration residuals")
