"""Multi-scan alignment of a MeshLab project (the role of ETH3D's `ICPScanAligner`).

`align_scans(mlp_in, mlp_out)` refines the `project_from_mesh` matrices of a
project's clouds so that overlapping scans agree. The first mesh is the
reference: its matrix is kept as it is (identity in a project made by
`meshlab_xml_writer create`). Each following mesh, in order, is registered by
robust point-to-plane ICP (`rdc.lidar.icp`) onto the union of the meshes
before it, already placed; with `passes=2` every non-reference mesh is then
registered once more onto all the others. The refined matrices are written to
`mlp_out` (which may be `mlp_in`).

This also serves the original's lidar-to-reconstruction registration "option 1"
(step 8): `meshlab_xml_writer add --start_index 0` puts the reconstruction
first, so it stays fixed and the lidar scans move onto it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.formats.cloud_io import read_cloud
from rdc.formats.meshlab import read_project, set_transforms, write_project
from rdc.lidar.icp import IcpOptions, IcpResult, apply_transform, estimate_spacing, icp

logger = logging.getLogger(__name__)

MIN_INLIER_FRACTION = 0.05


@dataclass(frozen=True)
class ScanAlignment:
    """The outcome for one mesh of the project.

    Attributes:
        label: the mesh's label.
        path: its file.
        project_from_mesh: (4, 4) the refined matrix written.
        icp: the last ICP run that moved it; None for the reference.
    """

    label: str
    path: Path
    project_from_mesh: np.ndarray
    icp: IcpResult | None


def align_scans(
    mlp_in: Path | str,
    mlp_out: Path | str,
    *,
    number_of_scales: int = 5,
    options: IcpOptions | None = None,
    passes: int = 1,
) -> list[ScanAlignment]:
    """Refine the placement of every mesh of `mlp_in` but the first; write `mlp_out`.

    Args:
        mlp_in: the project to align.
        mlp_out: where the aligned project is written (atomically).
        number_of_scales: ICP pyramid levels (the original's `--number_of_scales`).
        options: further ICP options (its `number_of_scales` is replaced).
        passes: 1 registers each mesh onto those before it; 2 then registers
            each onto all the others.

    Returns one `ScanAlignment` per mesh, in project order.
    """
    project = read_project(mlp_in)
    options = replace(options or IcpOptions(), number_of_scales=number_of_scales)
    transforms = [m.project_from_mesh.copy() for m in project.meshes]
    results: list[IcpResult | None] = [None] * len(project.meshes)
    if len(project.meshes) > 1:
        # scan points in their own files' frames; placed = transform @ points
        raw = [read_cloud(m.path).xyz.astype(np.float64) for m in project.meshes]
        placed = [apply_transform(t, p) for t, p in zip(transforms, raw, strict=True)]
        if options.resolution_m is None:
            # twice the coarsest scan's own spacing (a union of overlapping scans would
            # look denser than any of them)
            spacing = max(estimate_spacing(p, seed=options.seed) for p in placed)
            options = replace(options, resolution_m=2.0 * spacing)
            logger.info("ICP finest resolution: %.4g m", options.resolution_m)
        schedule = list(range(1, len(raw)))
        for pass_index in range(max(1, passes)):
            for i in schedule:
                others = range(i) if pass_index == 0 else [j for j in range(len(raw)) if j != i]
                target = np.concatenate([placed[j] for j in others])
                result = icp(placed[i], target, options=options)
                if not result.inlier_fraction >= MIN_INLIER_FRACTION:
                    raise RdcError(
                        f"could not align {project.meshes[i].label} onto the other scans: only "
                        f"{100 * result.inlier_fraction:.1f}% of its points found a partner",
                        path=project.meshes[i].path,
                        fix=(
                            "check that the scans overlap and are roughly placed (within a few "
                            f"times {options.resolution_m * 2 ** (number_of_scales - 1):.3g} m), "
                            "or give another --resolution"
                        ),
                    )
                centre = placed[i].mean(axis=0)
                transforms[i] = result.target_from_source @ transforms[i]
                placed[i] = apply_transform(transforms[i], raw[i])
                results[i] = result
                shift = float(
                    np.linalg.norm(
                        apply_transform(result.target_from_source, centre[None])[0] - centre
                    )
                )
                cosine = (np.trace(result.target_from_source[:3, :3]) / result.scale - 1) / 2
                logger.info(
                    "%s: moved by %.4f m at its centroid and %.4f deg; "
                    "residual %.4f m, inliers %.1f%%",
                    project.meshes[i].label,
                    shift,
                    float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))),
                    result.rms_residual_m,
                    100 * result.inlier_fraction,
                )
    aligned = set_transforms(project, transforms)
    write_project(aligned, mlp_out)
    return [
        ScanAlignment(label=m.label, path=m.path, project_from_mesh=t, icp=r)
        for m, t, r in zip(project.meshes, transforms, results, strict=True)
    ]
