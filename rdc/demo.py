"""The demo: a synthetic scene, the whole pipeline on it, and its scores against the truth.

`python main_pipeline.py --demo DIR` (or `rdc-main-pipeline --demo DIR`) lays out

    DIR/scene/Input      the synthetic input (lidar, pictures, videos), never written again
    DIR/scene/truth      its true poses and depth (`rdc.synthetic`)
    DIR/workspace        the pipeline's workspace
    DIR/raw_output       full-size depth maps and models
    DIR/converted_output the dataset, visualizations, evaluation list
    DIR/scores.json      the converted dataset scored against the truth

and prints the scores. Running it again resumes (`--resume_work`): the scene is
generated once, and steps already done with the same options are skipped.

The demo runs `main_pipeline.py`'s defaults, as a user's data gets them: it only
resumes (`DEMO_SETTINGS`, unless the command line says otherwise). Every option of
`main_pipeline.py` applies as given (e.g. `-v`, `--log`, `--match_method`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rdc.markers import StepReport
from rdc.options import PipelineOptions, default_of

if TYPE_CHECKING:
    from rdc.synthetic.capture import Capture
    from rdc.synthetic.telemetry import SrtFocal

logger = logging.getLogger(__name__)

DEMO_SETTINGS: dict[str, Any] = {"resume_work": True}
"""Options the demo sets unless the command line does (a value other than the default)."""

SCORES_JSON = "scores.json"


@dataclass(frozen=True)
class DemoFolders:
    """Where the demo puts everything (see the module docstring)."""

    root: Path

    @property
    def scene(self) -> Path:
        return self.root / "scene"

    @property
    def input(self) -> Path:
        return self.scene / "Input"

    @property
    def truth(self) -> Path:
        return self.scene / "truth"

    @property
    def workspace(self) -> Path:
        return self.root / "workspace"

    @property
    def raw_output(self) -> Path:
        return self.root / "raw_output"

    @property
    def converted_output(self) -> Path:
        return self.root / "converted_output"

    @property
    def scores(self) -> Path:
        return self.root / SCORES_JSON


def demo_options(base: PipelineOptions, folders: DemoFolders) -> PipelineOptions:
    """`base` with the demo's folders, and `DEMO_SETTINGS` where `base` kept the default."""
    settings = {
        name: value
        for name, value in DEMO_SETTINGS.items()
        if getattr(base, name) == default_of(name)
    }
    return replace(
        base,
        input_folder=folders.input,
        workspace=folders.workspace,
        raw_output_folder=folders.raw_output,
        converted_output_folder=folders.converted_output,
        **settings,
    )


@dataclass(frozen=True)
class DemoResult:
    options: PipelineOptions
    generation_s: float
    reports: list[StepReport]
    pipeline_s: float
    scores: dict[str, Any]
    pipeline_cpu_s: float = 0.0
    """CPU seconds of the pipeline: this process's and its finished children's."""


def run_demo(
    root: Path | str,
    base: PipelineOptions | None = None,
    preset: str = "small",
    seed: int = 0,
    telemetry: str = "csv",
    srt_focal: SrtFocal | None = None,
    capture: str | Capture = "ideal",
) -> DemoResult:
    """Generate the scene (once), run the pipeline on it, score it; see the module docstring.
    `srt_focal`: how the scene's per-frame SRT files write their focal length
    (`rdc.synthetic.telemetry.SrtFocal`; exact by default); `capture`: how its videos are
    captured, by name (`rdc.synthetic.capture.CAPTURES`: `ideal` or `real`) or as a
    `Capture` (the scores' `capture` is then its JSON, e.g. one effect alone:
    `benchmarks/capture_ablation.py`)."""
    from rdc.pipelines.main import run_pipeline
    from rdc.sfm.profile import cpu_seconds
    from rdc.synthetic.capture import CAPTURES
    from rdc.synthetic.evaluate import evaluate
    from rdc.synthetic.generate import generate
    from rdc.synthetic.telemetry import EXACT_SRT_FOCAL

    folders = DemoFolders(Path(root).resolve())
    options = demo_options(base or PipelineOptions(), folders)
    chosen = CAPTURES[capture] if isinstance(capture, str) else capture
    started = time.perf_counter()
    if isinstance(capture, str):
        how = "" if capture == "ideal" else f", {capture} capture"
    else:  # the fields that differ from the ideal capture's
        ideal = CAPTURES["ideal"].to_json()
        how = "".join(f", {k} {v}" for k, v in chosen.to_json().items() if v != ideal[k])
    print(f"demo: the {preset} synthetic scene (seed {seed}{how}) in {folders.scene}", flush=True)
    generate(
        folders.scene,
        preset,
        seed,
        telemetry=telemetry,
        srt_focal=srt_focal or EXACT_SRT_FOCAL,
        capture=chosen,
    )
    generation_s = time.perf_counter() - started

    started, cpu = time.perf_counter(), cpu_seconds()
    reports = run_pipeline(options, lidar=True)
    pipeline_s, pipeline_cpu_s = time.perf_counter() - started, cpu_seconds() - cpu

    scores = evaluate(folders.truth, folders.converted_output / "dataset")
    scores["preset"], scores["seed"], scores["telemetry"] = preset, seed, telemetry
    scores["capture"] = capture if isinstance(capture, str) else chosen.to_json()
    folders.scores.write_text(json.dumps(scores, indent=2) + "\n")
    from rdc.pipelines.driver import layout_of
    from rdc.report import write_report_safely

    # again, now with the scores; at the path the pipeline's summary printed, not said again
    write_report_safely(
        layout_of(options), log=options.log, input_folder=folders.input, announce=False
    )
    print(format_scores(scores))
    print(f"  scores: {folders.scores}")
    return DemoResult(options, generation_s, reports, pipeline_s, scores, pipeline_cpu_s)


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"


def _number(value: float | None, unit: str, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f} {unit}"


def format_scores(scores: dict[str, Any]) -> str:
    """A few lines a person reads: per video and overall, the accuracy against the truth."""
    rows = [*scores["videos"].items(), ("overall", scores["overall"])]
    header = (
        f"{'':<22} {'localized':>11} {'with depth':>11} {'density':>8} {'median':>8} "
        f"{'outliers':>9} {'ATE':>9} {'scale':>8}"
    )
    lines = [
        "",
        "Scores against the truth (depth: |rel| error; outliers: > 5 % off; scale: the "
        "trajectory's |scale - 1|):",
        header,
    ]
    for name, m in rows:
        localized = f"{m['frames_localized']}/{m['frames_in_truth']}"
        with_depth = f"{m['frames_with_depth']}/{m['frames_in_truth']}"
        lines.append(
            f"{name:<22} {localized:>11} {with_depth:>11} {_percent(m['density']):>8} "
            f"{_percent(m['abs_rel_median']):>8} {_percent(m['outlier_rate']):>9} "
            f"{_number(m['ate_rmse_m'], 'm'):>9} {_percent(m.get('scale_error')):>8}"
        )
    return "\n".join(lines)


def step_times(reports: Sequence[StepReport]) -> dict[str, dict[str, Any]]:
    """Per step number: title, status, seconds."""
    return {
        str(r.number): {"title": r.title, "status": r.status, "s": round(r.duration_s, 1)}
        for r in reports
    }
