"""The step registry and runner: order, skip, begin, resume, markers, a killed step."""

from __future__ import annotations

import ast
import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import pytest

from rdc.errors import RdcError
from rdc.fsutil import atomic_path
from rdc.layout import Layout, RunState
from rdc.options import PipelineOptions
from rdc.pipelines import NO_LIDAR_STEPS, PIPELINE_STEPS
from rdc.step_options import StepOptions
from rdc.steps import Context, Step, StepRunner, format_steps, recorded_pipeline

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def test_pipeline_has_the_originals_steps_in_order() -> None:
    assert [s.number for s in PIPELINE_STEPS] == list(range(1, 12))
    keys = [s.key for s in PIPELINE_STEPS]
    assert keys == [
        "lidar_preparation", "pictures", "videos", "thorough_photogrammetry",
        "georegistration", "video_localization", "densification", "lidar_registration",
        "occlusion_mesh", "ground_truth", "conversion",
    ]  # fmt: skip
    assert PIPELINE_STEPS[5].substeps  # per-video sub-steps of video localization
    listing = format_steps(PIPELINE_STEPS)
    assert "6) Video localization" in listing and "Sky mask generation" in listing


def _all_steps() -> list[Step]:
    from rdc.pipelines import PICTURE_LOCALIZATION_STEPS

    return [*PIPELINE_STEPS, *NO_LIDAR_STEPS, *PICTURE_LOCALIZATION_STEPS]


def test_step_options_are_real_options_of_the_same_types() -> None:
    fields = {f.name: f for f in dataclasses.fields(PipelineOptions)}
    for step in _all_steps():
        assert issubclass(step.options, StepOptions), step.key
        for f in dataclasses.fields(step.options):
            assert f.name in fields, (step.key, f.name)
            assert f.type == fields[f.name].type, (step.key, f.name, f.type)
        assert step.options.of(PipelineOptions()).snapshot().keys() == step.options.recorded_names()


def test_a_step_that_reads_an_option_it_does_not_declare_fails(setup) -> None:
    _, runner, layout = setup

    def sneaky(ctx: Context[StepOptions]) -> None:
        ctx.options.total_frames  # type: ignore[attr-defined]  # noqa: B018

    steps = [replace(runner.steps[0], implementation=sneaky)]
    with pytest.raises(AttributeError, match="total_frames"):
        StepRunner(steps, runner.state_folder).run(PipelineOptions(), layout)


SCRIPT_MODULES = {
    "rdc/options.py", "rdc/option_rules.py", "rdc/step_options.py", "rdc/steps.py",
    "rdc/pipelines/tables.py", "rdc/pipelines/driver.py", "rdc/pipelines/main.py",
    "rdc/pipelines/pictures.py", "rdc/demo.py",
}  # fmt: skip


def test_only_the_scripts_see_the_whole_options() -> None:
    """Step code gets its own options only (`rdc.step_options`): no other module of rdc
    takes `PipelineOptions` (the command-line scripts under `rdc/cli` do)."""
    root = Path(__file__).resolve().parents[1]
    offenders = []
    for path in sorted((root / "rdc").rglob("*.py")):
        relative = path.relative_to(root).as_posix()
        if relative in SCRIPT_MODULES or relative.startswith("rdc/cli/"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Name | ast.Attribute) and "PipelineOptions" in (
                getattr(node, "id", None),
                getattr(node, "attr", None),
            ):
                offenders.append(relative)
            if isinstance(node, ast.ImportFrom) and any(
                alias.name == "PipelineOptions" for alias in node.names
            ):
                offenders.append(relative)
    assert offenders == []


def _recorded_steps(root: Path) -> tuple[list[Step], list[int]]:
    """The pipeline's steps, their options as they are, their work a file each."""
    calls: list[int] = []

    def fake(number: int):  # type: ignore[no-untyped-def]
        def run(ctx: Context[StepOptions]) -> list[Path]:
            calls.append(number)
            out = root / f"out{number}.txt"
            with atomic_path(out) as tmp:
                tmp.write_text(str(ctx.options.snapshot()))
            return [out]

        return run

    return [replace(s, implementation=fake(s.number)) for s in PIPELINE_STEPS], calls


@pytest.mark.parametrize(
    ("changed", "first_redone"),
    [
        ({"colmap": Path("/usr/bin/colmap")}, 4),  # steps 4, 6, 7 and 9 run the executable
        ({"stereo_max_depth": 80.0}, 7),
        ({"nw": Path("/opt/bin/nw")}, 3),
        ({"full_metadata": Path("/data/all_metadata.csv")}, 3),
        ({"pcl_util": Path("/opt/pcl_util/build")}, 1),
        ({"splats": False}, 9),
        ({"inspect_dataset": True}, None),  # drawn images only: nothing is redone
    ],
)
def test_a_resumed_run_redoes_the_steps_that_read_a_changed_option(
    tmp_path: Path, changed: dict[str, object], first_redone: int | None
) -> None:
    steps, calls = _recorded_steps(tmp_path / "outputs")
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    (tmp_path / "in").mkdir()
    StepRunner(steps, layout.workspace.state).run(PipelineOptions(), layout)
    calls.clear()
    resumed = replace(PipelineOptions(resume_work=True), **changed)  # type: ignore[arg-type]
    StepRunner(steps, layout.workspace.state).run(resumed, layout)
    expected = [] if first_redone is None else list(range(first_redone, 12))
    assert calls == expected


def test_adding_colmap_redoes_the_densification_and_what_follows(tmp_path: Path) -> None:
    steps, calls = _recorded_steps(tmp_path / "outputs")
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    (tmp_path / "in").mkdir()
    StepRunner(steps, layout.workspace.state).run(PipelineOptions(), layout)
    calls.clear()
    resumed = PipelineOptions(resume_work=True, colmap=Path("/usr/bin/colmap"), begin_step=7)
    StepRunner(steps, layout.workspace.state).run(resumed, layout)
    assert calls == [7, 8, 9, 10, 11]
    marker = json.loads((layout.workspace.state / "steps" / "07_densification.json").read_text())
    assert marker["options"]["colmap"] == "/usr/bin/colmap"


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class _Frames(StepOptions):
    total_frames: int


class Recorder:
    """Fake steps that write one output file each and record that they ran."""

    def __init__(self, root: Path):
        self.root = root
        self.calls: list[int] = []

    def step(self, number: int, options: type[StepOptions] = StepOptions) -> Step:
        def run(ctx: Context[StepOptions]) -> list[Path]:
            self.calls.append(number)
            out = self.root / f"out{number}.txt"
            with atomic_path(out) as tmp:
                tmp.write_text(f"{number} {ctx.options.snapshot()}")
            return [out]

        return Step(number, f"fake{number}", f"Fake step {number}", run, options=options)


@pytest.fixture
def setup(tmp_path: Path) -> tuple[Recorder, StepRunner, Layout]:
    recorder = Recorder(tmp_path / "outputs")
    steps = [recorder.step(1), recorder.step(2, _Frames), recorder.step(3)]
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    (tmp_path / "in").mkdir()
    return recorder, StepRunner(steps, layout.workspace.state), layout


def _fresh(runner: StepRunner) -> StepRunner:
    return StepRunner(runner.steps, runner.state_folder)


def test_runs_every_step_in_order_and_writes_markers(setup) -> None:
    recorder, runner, layout = setup
    reports = runner.run(PipelineOptions(), layout)
    assert recorder.calls == [1, 2, 3]
    assert [r.status for r in reports] == ["done"] * 3
    marker = json.loads((layout.workspace.state / "steps" / "02_fake2.json").read_text())
    assert marker["options"] == {"total_frames": 100}
    assert marker["outputs"] == [str(recorder.root / "out2.txt")]


def test_the_runner_records_its_pipeline_with_its_first_marker(setup) -> None:
    _, runner, layout = setup
    state = RunState(layout.workspace.state)
    runner.run(PipelineOptions(), layout)
    assert not state.pipeline_record.exists()  # no pipeline named: no record
    assert recorded_pipeline(state.root) is None

    def boom(ctx: Context[StepOptions]) -> None:
        raise RuntimeError("boom")

    failing = [replace(runner.steps[0], implementation=boom), *runner.steps[1:]]
    with pytest.raises(RuntimeError):
        StepRunner(failing, state.root, pipeline="no_lidar").run(PipelineOptions(), layout)
    assert recorded_pipeline(state.root) is None  # a run that stops first changes nothing

    named = StepRunner(runner.steps, state.root, pipeline="no_lidar")
    named.run(PipelineOptions(), layout)
    record = json.loads(state.pipeline_record.read_text())
    assert record == {"pipeline": "no_lidar", "steps": ["01_fake1", "02_fake2", "03_fake3"],
                      "version": 1}  # fmt: skip
    assert recorded_pipeline(state.root) == "no_lidar"
    written = state.pipeline_record.stat().st_mtime_ns
    StepRunner(runner.steps, state.root, pipeline="no_lidar").run(
        PipelineOptions(resume_work=True), layout
    )
    assert state.pipeline_record.stat().st_mtime_ns == written  # the same: left as it is
    StepRunner(runner.steps, state.root, pipeline="main").run(
        PipelineOptions(resume_work=True), layout
    )
    assert recorded_pipeline(state.root) == "main"  # found done, recorded as the last to run
    state.pipeline_record.write_text("{not json")
    assert recorded_pipeline(state.root) is None


def test_skip_step_and_begin_step(setup) -> None:
    recorder, runner, layout = setup
    reports = runner.run(PipelineOptions(skip_step=(2,)), layout)
    assert recorder.calls == [1, 3]
    assert reports[1].status == "skipped" and reports[1].reason == "--skip_step"
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(begin_step=2), layout)
    assert recorder.calls == [2, 3]


def test_unknown_step_numbers_are_refused(setup) -> None:
    _, runner, layout = setup
    with pytest.raises(RdcError, match="no such step"):
        runner.run(PipelineOptions(skip_step=(7,)), layout)
    with pytest.raises(RdcError, match="no such step"):
        runner.run(PipelineOptions(begin_step=0), layout)


def test_resume_skips_finished_steps(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    recorder.calls.clear()
    reports = _fresh(runner).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == []
    assert [r.status for r in reports] == ["already done"] * 3


def test_without_resume_everything_is_redone(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(), layout)
    assert recorder.calls == [1, 2, 3]


def test_resume_redoes_a_step_whose_options_changed_and_the_steps_after_it(
    setup, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="rdc.steps")
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(resume_work=True, total_frames=800), layout)
    assert recorder.calls == [2, 3]
    assert "options changed (total_frames: 100 -> 800)" in caplog.text
    assert "an earlier step was redone" in caplog.text


def test_options_a_step_does_not_depend_on_do_not_redo_it(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(resume_work=True, lowfps=3), layout)
    assert recorder.calls == []


def test_resume_redoes_a_step_whose_outputs_are_missing(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    (recorder.root / "out3.txt").unlink()
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == [3]


def test_kept_steps_are_not_run_and_not_redone_later(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    (recorder.root / "out1.txt").unlink()  # step 1 is redone, as step 3 is with new videos
    recorder.calls.clear()
    kept = StepRunner(runner.steps, runner.state_folder, kept=frozenset({2}))
    reports = kept.run(PipelineOptions(resume_work=True, add_new_videos=True), layout)
    assert recorder.calls == [1, 3]
    assert reports[1].status == "skipped" and reports[1].reason == "--add_new_videos"
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == []  # step 2 was re-stamped on the redone step 1
    # whereas a step left out with --skip_step is redone once an earlier step was
    (recorder.root / "out1.txt").unlink()
    _fresh(runner).run(PipelineOptions(resume_work=True, skip_step=(2,)), layout)
    recorder.calls.clear()
    _fresh(runner).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == [2, 3]


def test_only_the_input_folders_a_step_reads_are_fingerprinted(
    setup, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="rdc.steps")
    recorder, runner, layout = setup
    steps = [replace(runner.steps[0], reads_input=("Videos",)), *runner.steps[1:]]
    StepRunner(steps, runner.state_folder).run(PipelineOptions(), layout)
    recorder.calls.clear()
    (layout.input.pictures / "grid").mkdir(parents=True)
    (layout.input.pictures / "grid" / "new.jpg").write_bytes(b"jpeg")
    StepRunner(steps, runner.state_folder).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == []
    layout.input.videos.mkdir()
    (layout.input.videos / "new.mp4").write_bytes(b"mp4")
    StepRunner(steps, runner.state_folder).run(PipelineOptions(resume_work=True), layout)
    assert recorder.calls == [1, 2, 3]
    assert "the input folder changed (Videos)" in caplog.text


def test_units_done_before_are_kept_when_adding_videos(setup) -> None:
    recorder, runner, layout = setup
    runner.run(PipelineOptions(), layout)
    out = layout.workspace.root / "video_a.txt"
    out.write_text("a")
    ctx = Context(_Frames.of(PipelineOptions()), layout, runner, resume=True)
    ctx.units(runner.steps[1]).mark_done("video_a", outputs=[out])
    (recorder.root / "out1.txt").unlink()
    _fresh(runner).run(PipelineOptions(resume_work=True, begin_step=1, skip_step=(2, 3)), layout)
    # step 1 redone: the unit is stale, unless adding videos (then re-stamped)
    adding = replace(ctx, keep_done=True)
    assert adding.units(runner.steps[1]).is_done("video_a")
    assert ctx.units(runner.steps[1]).is_done("video_a")
    assert not adding.units(runner.steps[1]).is_done("video_a", extra_options={"fps": 2})


def test_adding_videos_needs_a_thorough_model_and_keeps_its_steps(tmp_path: Path) -> None:
    from rdc.formats.database import ensure_database
    from rdc.pipelines import NO_LIDAR_STEPS
    from rdc.pipelines.main import steps_kept_when_adding_videos

    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    ws = layout.workspace
    with pytest.raises(RdcError, match="--add_new_videos: the workspace has no database"):
        steps_kept_when_adding_videos(layout, PIPELINE_STEPS)
    ensure_database(ws.thorough_db)
    with pytest.raises(RdcError, match=r"no georeferenced model \(step 5\)"):
        steps_kept_when_adding_videos(layout, PIPELINE_STEPS)
    for model in (ws.georef, ws.georef_full):
        model.mkdir(parents=True)
        for name in ("cameras", "images", "points3D"):
            (model / f"{name}.bin").touch()
    assert steps_kept_when_adding_videos(layout, PIPELINE_STEPS) == {1, 2, 4, 5}
    ws.matrix_thorough.touch()
    ws.aligned_mlp.touch()
    assert steps_kept_when_adding_videos(layout, PIPELINE_STEPS) == {1, 2, 4, 5, 8}
    assert steps_kept_when_adding_videos(layout, NO_LIDAR_STEPS) == {2, 4, 5}


def test_a_failing_step_leaves_no_marker(setup) -> None:
    _, runner, layout = setup

    def boom(ctx: Context) -> None:
        raise RuntimeError("boom")

    steps = [runner.steps[0], replace(runner.steps[1], implementation=boom)]
    failing = StepRunner(steps, runner.state_folder)
    with pytest.raises(RuntimeError):
        failing.run(PipelineOptions(), layout)
    assert (runner.state_folder / "steps" / "01_fake1.json").exists()
    assert not (runner.state_folder / "steps" / "02_fake2.json").exists()


def test_unit_tracker_resumes_per_unit(setup) -> None:
    _, runner, layout = setup
    ctx = Context(_Frames.of(PipelineOptions()), layout, runner, resume=True)
    units = ctx.units(runner.steps[1])
    out = layout.workspace.root / "video_a.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("a")
    assert not units.is_done("video_a")
    units.mark_done("video_a", outputs=[out])
    assert units.is_done("video_a")
    assert not units.is_done("video_b")
    assert not ctx.units(runner.steps[1]).is_done("video_a", extra_options={"fps": 2})
    no_resume = replace(ctx, resume=False).units(runner.steps[1])
    assert not no_resume.is_done("video_a")


KILLABLE = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from rdc.fsutil import atomic_path
    from rdc.layout import Layout, RunState
    from rdc.logs import setup_logging
    from rdc.options import PipelineOptions
    from rdc.steps import Step, StepRunner

    setup_logging(0)  # as the scripts: rdc's progress on the terminal
    root = Path(sys.argv[1])
    slow = sys.argv[2] == "slow"

    def first(ctx):
        out = root / "first.txt"
        with atomic_path(out) as tmp:
            tmp.write_text("first")
        return [out]

    def second(ctx):
        out = root / "second_folder"
        with atomic_path(out) as tmp:
            tmp.mkdir()
            (tmp / "part1.txt").write_text("half")
            if slow:
                (root / "started").write_text("")
                time.sleep(60)
            (tmp / "part2.txt").write_text("rest")
        return [out]

    steps = [Step(1, "first", "First", first), Step(2, "second", "Second", second)]
    layout = Layout.from_folders(root / "in", root / "ws", root / "raw", root / "conv")
    StepRunner(steps, layout.workspace.state).run(PipelineOptions(resume_work=True), layout)
    print("finished")
    """
)


def test_a_step_killed_midway_leaves_no_marker_and_is_redone(tmp_path: Path) -> None:
    script = tmp_path / "killable.py"
    script.write_text(KILLABLE)
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    process = subprocess.Popen([sys.executable, str(script), str(tmp_path), "slow"], env=env)
    deadline = time.time() + 60
    while not (tmp_path / "started").exists():
        assert process.poll() is None, "the step runner exited before the slow step"
        assert time.time() < deadline, "the slow step never started"
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    markers = tmp_path / "ws" / ".rdc" / "steps"
    assert (markers / "01_first.json").exists()
    assert not (markers / "02_second.json").exists()
    assert not (tmp_path / "second_folder").exists()  # only a hidden temporary sibling

    result = subprocess.run(
        [sys.executable, str(script), str(tmp_path), "fast"],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "finished" in result.stdout
    assert "step 1 (First): already done" in result.stderr
    assert (markers / "02_second.json").exists()
    assert sorted(p.name for p in (tmp_path / "second_folder").iterdir()) == [
        "part1.txt",
        "part2.txt",
    ]
    assert not list(tmp_path.glob(".second_folder.*")), "the killed attempt's temporary is gone"
