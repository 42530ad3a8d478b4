"""The occlusion section: the sizes of the occlusion mesh and the splats (step 9)."""

from __future__ import annotations

import json

from rdc.report.clouds import ply_counts
from rdc.report.context import ReportContext
from rdc.report.html import Markup, join, missing, paragraph, table


def section(ctx: ReportContext) -> Markup:
    """Counts read from the PLY headers, and the options step 9 ran with."""
    workspace = ctx.layout.workspace
    files = [
        (workspace.occlusion_mesh, "occlusion mesh", "triangles"),
        (workspace.splats, "lidar splats (--splats)", "splats"),
        (workspace.reconstruction_splats, "reconstruction splats", "splats"),
        (workspace.lidar_with_normals, "lidar with normals", "points"),
    ]
    rows: list[list[object]] = []
    glance: list[str] = []
    for path, what, unit in files:
        if not path.is_file():
            rows.append([what, "-", "-", f"absent ({path.name})"])
            continue
        counts = ply_counts(path)
        # a splat is a square: 4 vertices, 2 triangles
        count = counts.faces // 2 if unit == "splats" else counts.faces or counts.vertices
        size_mb = path.stat().st_size / 1e6
        rows.append([what, count, unit, f"{counts.vertices:,} vertices, {size_mb:.1f} MB"])
        glance.append(f"{what} {count:,} {unit}")
    parts = [table(["", "count", "of", "file"], rows)]
    ctx.at_a_glance("occlusion", ", ".join(glance[:3]) or "not made (step 9)")
    if not workspace.occlusion_mesh.is_file():
        ctx.note_missing(f"occlusion mesh not made (step 9: {workspace.occlusion_mesh})")
        parts.insert(0, missing("No occlusion mesh: step 9 not done."))
    marker = workspace.state / "steps" / "09_occlusion_mesh.json"
    try:
        options = json.loads(marker.read_text()).get("options", {})
    except (OSError, ValueError):
        options = {}
    if options:
        shown = ", ".join(f"--{k} {json.dumps(v)}" for k, v in sorted(options.items()))
        parts.append(paragraph(f"Step 9 ran with {shown}."))
    return join(parts)
