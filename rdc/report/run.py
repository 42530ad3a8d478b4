"""The run section: the inputs found, each step's state and time, the options, the
versions of what did the work, and the warnings."""

from __future__ import annotations

import platform
from collections import Counter
from importlib import metadata

from rdc.pipelines.tables import PICTURES
from rdc.report.clouds import ply_counts
from rdc.report.context import ReportContext
from rdc.report.html import Markup, join, missing, paragraph, table, tag
from rdc.report.steps import main_steps, options_table, steps_table
from rdc.report.video_data import find_videos, read_rows
from rdc.report.warnings import section_part as warnings_part

DISTRIBUTIONS = (
    "rdc", "pycolmap", "numpy", "scipy", "pandas", "opencv-python-headless", "av", "embreex",
    "laspy", "pyproj", "plyfile", "isal", "scikit-learn", "pillow", "matplotlib",
)  # fmt: skip
"""The packages whose versions the report lists."""


def section(ctx: ReportContext) -> Markup:
    """The run section: inputs, steps, warnings."""
    parts = []
    if ctx.run is not None and ctx.run.error is not None:
        parts.append(paragraph(f"The run stopped on an error: {ctx.run.error}", class_="failed"))
    parts += [tag("h3", "Inputs found"), inputs_part(ctx), tag("h3", "Steps")]
    workspace = ctx.layout.workspace
    script, steps = main_steps(ctx)
    this_run = ctx.run is not None and ctx.run.state_folder == workspace.state
    parts += [paragraph(f"{script}:"), steps_table(ctx, script, workspace.state, steps, this_run)]
    state = PICTURES.state_folder(workspace)
    if state.is_dir():
        this_run = ctx.run is not None and ctx.run.state_folder == state
        script = PICTURES.script
        parts.append(paragraph(f"{script} (new pictures added to the workspace):"))
        parts.append(steps_table(ctx, script, state, PICTURES.steps, this_run))
    parts += [tag("h3", "Warnings"), warnings_part(ctx)]
    return join(parts)


def settings_section(ctx: ReportContext) -> Markup:
    """The options the steps recorded, and the versions installed."""
    workspace = ctx.layout.workspace
    folders = [workspace.state]
    if workspace.picture_localization_state.is_dir():
        folders.append(workspace.picture_localization_state)
    return join(
        [tag("h3", "Options"), options_table(ctx, folders), tag("h3", "Versions"), versions_part()]
    )


def inputs_part(ctx: ReportContext) -> Markup:
    """What the run took in: lidar scans, pictures by folder, videos."""
    workspace = ctx.layout.workspace
    rows: list[list[object]] = []
    if workspace.lidar_mlp.is_file():
        from rdc.formats.meshlab import read_project

        for item in read_project(workspace.lidar_mlp).meshes:
            points = (
                f"{ply_counts(item.path).vertices:,} points" if item.path.is_file() else "file gone"
            )
            rows.append(["lidar scan", item.label, points])
    elif ctx.input_folder is not None and (ctx.input_folder / "Lidar").is_dir():
        for path in sorted((ctx.input_folder / "Lidar").iterdir()):
            rows.append(
                ["lidar file (not prepared yet)", path.name, f"{path.stat().st_size / 1e6:.1f} MB"]
            )
    pictures = Counter(r.get("folder", "?") for r in read_rows(workspace.pictures_metadata))
    for folder, count in sorted(pictures.items()):
        rows.append(["pictures", folder, f"{count} pictures"])
    if workspace.unreadable_pictures.is_file():
        count = len(workspace.unreadable_pictures.read_text().splitlines())
        rows.append(
            [
                "pictures skipped",
                "unreadable",
                f"{count} (listed in {workspace.unreadable_pictures})",
            ]
        )
    for video in find_videos(ctx):
        info = video.info()
        if info:
            what = (
                f"{info.get('frames', '?')} frames, {info.get('resolution', video.resolution)}, "
                f"telemetry {info.get('kind', '?')}"
            )
            rows.append(["video", video.key, what])
    if ctx.input_folder is not None:
        rows.append(["input folder", str(ctx.input_folder), _input_counts(ctx)])
    if not rows:
        ctx.note_missing("no input prepared yet (steps 1 to 3)")
        return missing("Nothing prepared from the input yet (steps 1 to 3).")
    return table(["what", "name", "size"], rows)


def _input_counts(ctx: ReportContext) -> str:
    root = ctx.input_folder
    if root is None or not root.is_dir():
        return "not found"
    counts = [
        f"{sum(1 for p in (root / sub).rglob('*') if p.is_file())} files in {sub}"
        for sub in ("Lidar", "Pictures", "Videos")
        if (root / sub).is_dir()
    ]
    return ", ".join(counts) or "empty"


def versions_part() -> Markup:
    """The installed versions of Python and of the packages that do the work."""
    rows = [["python", platform.python_version()]]
    for name in DISTRIBUTIONS:
        try:
            rows.append([name, metadata.version(name)])
        except metadata.PackageNotFoundError:
            rows.append([name, "not installed"])
    return join(
        [
            paragraph(f"Installed when the report was written ({platform.platform()}):"),
            table(["package", "version"], rows),
        ]
    )
