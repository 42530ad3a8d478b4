"""Airborne lidar simulation and LAS 1.4 output (EPSG:2154).

A scanner flies parallel lines at constant altitude and sweeps its beam across
the track (zigzag, +-`MAX_SCAN_ANGLE_DEG`). Each pulse records its first return
only, found by ray casting, so nothing under an overhang is ever sampled. The
range gets Gaussian noise; a small share of the pulses become outliers (in the
air, e.g. birds or dust, or behind the surface, multipath). Points are cropped
to the lidar tile (a square `tile_m` wide) and kept in time order.
"""

from __future__ import annotations

import datetime
import logging
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
import pyproj
from numpy.typing import NDArray

from rdc.synthetic.mesh import Mesh
from rdc.synthetic.workers import WorkerPool

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

MAX_SCAN_ANGLE_DEG = 25.0
BEAM_FOOTPRINT_M = 0.08
PULSE_RATE_HZ = 200_000.0
LAS_SCALE = 0.001
LAS_DATE = datetime.date(2024, 5, 14)
SYSTEM_EPSG = 2154


@dataclass(frozen=True)
class ScanPlan:
    """One airborne scan: flight lines along `line_axis` ("x" or "y"), over a tile of the site."""

    name: str
    line_axis: str
    tile: tuple[float, float, float, float]
    """(xmin, xmax, ymin, ymax) of the delivered points, scene frame, metres."""
    altitude_m: float
    """Flight altitude above the scene frame's z = 0, metres."""
    points: int
    """Approximate number of points delivered."""
    range_noise_m: float
    outlier_rate: float
    line_spacing_factor: float = 0.6
    """Line spacing as a share of the swath width (0.6: 40 % side lap)."""


@dataclass
class LidarScan:
    """Simulated returns of one scan (scene frame), in time order."""

    xyz: F64
    """(N, 3) measured points, metres."""
    true_xyz: F64
    """(N, 3) where the beam hit the surface (before noise and outliers)."""
    colour: NDArray[np.float32]
    """(N, 3) shaded surface colour, 0..1."""
    intensity: NDArray[np.uint16]
    classification: NDArray[np.uint8]
    gps_time: F64
    scan_angle_deg: F64
    line_id: NDArray[np.uint16]
    outliers: NDArray[np.int64]
    """Sorted indices of the outlier points."""


def _pulses(plan: ScanPlan) -> tuple[F64, F64, F64, F64, NDArray[np.uint16]]:
    """Origins, unit directions, times, scan angles and line ids of every pulse."""
    xmin, xmax, ymin, ymax = plan.tile
    area = (xmax - xmin) * (ymax - ymin)
    density = plan.points / area
    swath = 2 * plan.altitude_m * np.tan(np.radians(MAX_SCAN_ANGLE_DEG))
    spacing = plan.line_spacing_factor * swath
    step = float(np.sqrt(1.0 / (plan.line_spacing_factor * density)))  # along and across, m
    n_angles = max(int(np.ceil(swath / step)), 8)
    along_lo, along_hi, across_lo, across_hi = (
        (xmin, xmax, ymin, ymax) if plan.line_axis == "x" else (ymin, ymax, xmin, xmax)
    )
    margin = 5.0
    lines = np.arange(across_lo - spacing / 2, across_hi + spacing, spacing)
    sweeps = np.arange(along_lo - margin, along_hi + margin, step)
    angles = np.radians(np.linspace(-MAX_SCAN_ANGLE_DEG, MAX_SCAN_ANGLE_DEG, n_angles))
    origins, directions, times, scan, ids = [], [], [], [], []
    t0 = 0.0
    for k, across in enumerate(lines):
        sign = 1.0 if k % 2 == 0 else -1.0
        s = sweeps if sign > 0 else sweeps[::-1]
        # zigzag: the beam goes back and forth while the aircraft moves on
        order = np.where((np.arange(len(s)) % 2 == 0)[:, None], angles[None], angles[None, ::-1])
        progress = (np.arange(n_angles) / n_angles)[None] * step * sign
        along = s[:, None] + progress
        across_pos = np.full_like(along, across)
        a = order.ravel()
        along_flat = along.ravel()
        d_across = np.sin(a)
        d_down = -np.cos(a)
        if plan.line_axis == "x":
            o = np.column_stack([along_flat, across_pos.ravel(), np.full(a.size, plan.altitude_m)])
            d = np.column_stack([np.zeros(a.size), d_across, d_down])
        else:
            o = np.column_stack([across_pos.ravel(), along_flat, np.full(a.size, plan.altitude_m)])
            d = np.column_stack([d_across, np.zeros(a.size), d_down])
        origins.append(o)
        directions.append(d)
        times.append(t0 + np.arange(a.size) / PULSE_RATE_HZ)
        t0 = times[-1][-1] + 20.0  # the turn between lines
        scan.append(np.degrees(a))
        ids.append(np.full(a.size, k + 1, dtype=np.uint16))
    return (
        np.concatenate(origins),
        np.concatenate(directions),
        np.concatenate(times),
        np.concatenate(scan),
        np.concatenate(ids),
    )


def simulate_scan(
    plan: ScanPlan, mesh: Mesh, pool: WorkerPool, rng: np.random.Generator
) -> LidarScan:
    """Cast the pulses of `plan`, crop to its tile, add range noise and outliers."""
    origins, directions, times, scan, ids = _pulses(plan)
    prim, t, colour = pool.returns(origins, directions, BEAM_FOOTPRINT_M)
    true_xyz = origins + t[:, None].astype(np.float64) * directions
    xmin, xmax, ymin, ymax = plan.tile
    keep = (prim >= 0) & (true_xyz[:, 0] >= xmin) & (true_xyz[:, 0] < xmax)
    keep &= (true_xyz[:, 1] >= ymin) & (true_xyz[:, 1] < ymax)
    idx = np.flatnonzero(keep)
    n = len(idx)
    ranges = t[idx].astype(np.float64) + rng.normal(0.0, plan.range_noise_m, size=n)
    n_out = round(plan.outlier_rate * n)
    outliers = np.sort(rng.choice(n, size=n_out, replace=False))
    in_air = rng.random(n_out) < 0.6
    true_range = t[idx[outliers]].astype(np.float64)
    ranges[outliers] = np.where(
        in_air,
        true_range * rng.uniform(0.3, 0.93, size=n_out),
        true_range + rng.uniform(0.5, 3.0, size=n_out),
    )
    xyz = origins[idx] + ranges[:, None] * directions[idx]
    normals = mesh.normals[prim[idx]]
    cos = np.abs(np.einsum("ij,ij->i", normals, directions[idx]))
    c = colour[idx]
    lum = 0.3 * c[:, 0] + 0.59 * c[:, 1] + 0.11 * c[:, 2]
    intensity = np.clip(lum * (0.4 + 0.6 * cos) * 60000 + rng.normal(0, 300, size=n), 0, 65535)
    logger.info("scan %s: %d points (%d outliers)", plan.name, n, n_out)
    return LidarScan(
        xyz=xyz,
        true_xyz=true_xyz[idx],
        colour=colour[idx],
        intensity=intensity.astype(np.uint16),
        classification=mesh.las_class[prim[idx]],
        gps_time=times[idx],
        scan_angle_deg=scan[idx],
        line_id=ids[idx],
        outliers=outliers.astype(np.int64),
    )


def write_las(path: Path, scan: LidarScan, xyz_system: F64) -> None:
    """Write `scan` with coordinates `xyz_system` (N, 3) as LAS 1.4, point format 7, EPSG:2154.

    Scale 0.001 m, offsets the whole metres below the minimum. The header's
    date is fixed so that the bytes depend on the seed only.
    """
    header = laspy.LasHeader(point_format=7, version="1.4")
    header.scales = np.array([LAS_SCALE] * 3)
    header.offsets = np.floor(xyz_system.min(axis=0))
    header.add_crs(pyproj.CRS.from_epsg(SYSTEM_EPSG))
    header.creation_date = LAS_DATE
    header.system_identifier = "rdc synthetic airborne scanner"
    header.generating_software = "rdc.synthetic"
    las = laspy.LasData(header)
    las.x = xyz_system[:, 0]
    las.y = xyz_system[:, 1]
    las.z = xyz_system[:, 2]
    las.intensity = scan.intensity
    las.return_number = np.ones(len(scan.xyz), dtype=np.uint8)
    las.number_of_returns = np.ones(len(scan.xyz), dtype=np.uint8)
    las.classification = scan.classification
    las.scan_angle = np.round(scan.scan_angle_deg / 0.006).astype(np.int16)
    las.gps_time = scan.gps_time
    las.point_source_id = scan.line_id
    rgb = np.clip(scan.colour * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
    las.red, las.green, las.blue = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    las.write(str(path), do_compress=False)


def las_centroid(path: Path) -> F64:
    """(3,) float64 mean of a LAS file's points as read back (integer records x scale + offset).

    This is how `rdc.lidar` computes the centroid that defines the world frame.
    """
    las = laspy.read(str(path))
    raw = (las.X, las.Y, las.Z)
    means = np.array([np.mean(np.asarray(r), dtype=np.float64) for r in raw])
    return means * np.asarray(las.header.scales) + np.asarray(las.header.offsets)
