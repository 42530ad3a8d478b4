"""The scores section: a demo's or a synthetic scene's dataset against its truth.

The scores are the demo's `scores.json` beside the run's folders (`rdc.demo`), when it
scored this very dataset, or computed now with `rdc.synthetic.evaluate` from the
report's `--truth DIR`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rdc.report.context import ReportContext
from rdc.report.html import Markup, join, missing, number, paragraph, percent, table

SCORES_JSON = "scores.json"
"""The name `rdc.demo` writes its scores under, in the demo's folder."""


def demo_scores(ctx: ReportContext) -> tuple[dict[str, Any], Path] | None:
    """The `scores.json` beside the converted output that scored its dataset, if any."""
    dataset = ctx.layout.converted.dataset.resolve()
    for folder in {
        ctx.layout.converted.root.resolve().parent,
        ctx.layout.workspace.root.resolve().parent,
    }:
        path = folder / SCORES_JSON
        try:
            scores = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(scores, dict) and Path(str(scores.get("dataset", ""))).resolve() == dataset:
            return scores, path
    return None


DEMO_TRUTH = Path("scene") / "truth"
"""Where a demo keeps its scene's truth, relative to its `scores.json` (`rdc.demo.DemoFolders`)."""


def truth_folder(ctx: ReportContext) -> Path | None:
    """The truth the run is scored against: the report's `--truth`, else the truth of the
    demo whose `scores.json` scored this dataset; None without one."""
    if ctx.truth is not None:
        return Path(ctx.truth)
    found = demo_scores(ctx)
    if found is None:
        return None
    folder = found[1].parent / DEMO_TRUTH
    return folder if folder.is_dir() else None


def section(ctx: ReportContext) -> Markup:
    """The table of scores, or a line saying there is no truth to score against."""
    if ctx.truth is not None:
        from rdc.synthetic.evaluate import evaluate

        if not ctx.layout.converted.dataset.is_dir():
            ctx.note_missing("scores: no dataset to score (step 11)")
            return missing(f"No dataset to score against {ctx.truth} (step 11 not done).")
        scores = evaluate(ctx.truth, ctx.layout.converted.dataset)
        source = f"computed now against the truth in {ctx.truth}"
    else:
        found = demo_scores(ctx)
        if found is None:
            return paragraph(
                "Not a demo: no truth to score against (python -m rdc.cli.report --truth DIR "
                "scores a synthetic scene's dataset)."
            )
        scores, path = found
        source = f"the demo's {path}"
    overall = scores.get("overall", {})
    ctx.at_a_glance(
        "scores against the truth",
        f"density {percent(overall.get('density'))}, median |relative error| "
        f"{percent(overall.get('abs_rel_median'), 2)}, outliers "
        f"{percent(overall.get('outlier_rate'), 2)}, trajectory error "
        f"{number(overall.get('ate_rmse_m'), 3, 'm')}",
    )
    return join(
        [paragraph(f"The converted dataset against the scene's truth ({source}):"), _table(scores)]
    )


def _table(scores: dict[str, Any]) -> Markup:
    headers = [
        "video", "frames localized", "frames with depth", "density", "median |rel. error|",
        "outliers (> 5 % off)", "a1 (< 1.25)", "trajectory error (ATE)", "rotation error",
        "scale",
    ]  # fmt: skip
    rows = []
    entries = [*scores.get("videos", {}).items(), ("overall", scores.get("overall", {}))]
    for name, m in entries:
        truth_frames = m.get("frames_in_truth", "?")
        rows.append([
            name,
            f"{m.get('frames_localized', '?')} of {truth_frames}",
            f"{m.get('frames_with_depth', '?')} of {truth_frames}",
            percent(m.get("density")),
            percent(m.get("abs_rel_median"), 2),
            percent(m.get("outlier_rate"), 2),
            percent(m.get("a1"), 2),
            number(m.get("ate_rmse_m"), 3, "m"),
            number(m.get("rotation_error_median_deg"), 3, "degrees"),
            number(m.get("scale"), 4),
        ])  # fmt: skip
    missing_videos = scores.get("missing_videos") or []
    result = table(headers, rows)
    if missing_videos:
        result = Markup(
            result
            + missing(f"Videos of the truth with no dataset folder: {', '.join(missing_videos)}.")
        )
    return result
