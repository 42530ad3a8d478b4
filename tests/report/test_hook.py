"""The report written at the end of a run (`rdc.pipelines.driver.run_steps`), and
`python -m rdc.cli.report`."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import pytest
from report_run import write_small_run

from rdc.cli.report import main
from rdc.errors import RdcError
from rdc.layout import Layout
from rdc.options import PipelineOptions
from rdc.pipelines.driver import run_steps
from rdc.steps import Context, Step, StepRunner


def _layout(tmp_path: Path) -> tuple[Layout, PipelineOptions]:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "raw", tmp_path / "c")
    layout.input.root.mkdir()
    options = PipelineOptions(
        input_folder=layout.input.root,
        workspace=layout.workspace.root,
        raw_output_folder=layout.raw.root,
        converted_output_folder=layout.converted.root,
    )
    return layout, options


def _first(ctx: Context) -> list[Path]:
    path = ctx.layout.workspace.root / "first.txt"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("done\n")
    return [path]


def _fails(ctx: Context) -> None:
    raise RdcError("the second step cannot go on", path=ctx.layout.workspace.root, fix="none")


STEPS = (Step(1, "first", "First step", _first), Step(2, "second", "Second step", _fails))


def test_a_run_that_stops_on_an_error_gets_its_report(tmp_path: Path) -> None:
    layout, options = _layout(tmp_path)
    runner = StepRunner(STEPS, layout.workspace.state)
    with pytest.raises(RdcError, match="cannot go on"):
        run_steps(runner, options, layout)
    text = (layout.converted.root / "report" / "index.html").read_text()
    assert "The run stopped on an error: RdcError" in text
    assert "failed: RdcError" in text and "the second step cannot go on" in text
    assert "stopped at step 2" in text and "1 of 2 steps done" in text


def test_a_finished_run_gets_its_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    layout, options = _layout(tmp_path)
    run_steps(StepRunner(STEPS[:1], layout.workspace.state), options, layout)
    assert "Summary:" in capsys.readouterr().out
    text = (layout.converted.root / "report" / "index.html").read_text()
    assert "1 of 1 steps done" in text  # the script's own steps
    assert "stopped at step" not in text and "step 1 (First step) not done" not in text


def test_a_run_names_its_report_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """The summary's last line says where the report is, and nothing else says it again;
    a run stopped by an error (no summary) logs it, once."""
    layout, options = _layout(tmp_path)
    index = layout.converted.root / "report" / "index.html"
    with caplog.at_level(logging.DEBUG, logger="rdc"):
        run_steps(StepRunner(STEPS[:1], layout.workspace.state), options, layout)
    out = capsys.readouterr()
    said = out.out + out.err + caplog.text
    assert said.count(str(index)) == 1, said
    assert out.out.rstrip().splitlines()[-1] == f"  report: {index}"
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="rdc"), pytest.raises(RdcError):
        run_steps(StepRunner(STEPS, layout.workspace.state), options, layout)
    out = capsys.readouterr()
    assert (out.out + out.err + caplog.text).count(str(index)) == 1
    assert f"report: {index}" in caplog.text


def test_the_report_never_fails_the_run(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    layout, options = _layout(tmp_path)
    tmp_path.joinpath("c").write_text("a file where the converted output folder should be\n")
    with caplog.at_level(logging.ERROR, logger="rdc.report"):
        reports = run_steps(StepRunner(STEPS[:1], layout.workspace.state), options, layout)
    assert [r.status for r in reports] == ["done"]
    assert "the report could not be written" in caplog.text
    # and a failing step's own error is the one raised, not the report's
    with pytest.raises(RdcError, match="cannot go on"):
        run_steps(StepRunner(STEPS, layout.workspace.state), replace(options), layout)


def test_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = write_small_run(tmp_path)
    folders = [
        "--workspace", str(run.layout.workspace.root),
        "--raw_output_folder", str(run.layout.raw.root),
        "--converted_output_folder", str(run.layout.converted.root),
    ]  # fmt: skip
    out = tmp_path / "elsewhere"
    assert main([*folders, "--out", str(out), "--log", str(run.log)]) == 0
    assert capsys.readouterr().out.strip() == str(out / "index.html")
    assert "second line of the error" in (out / "index.html").read_text()
    assert main([*folders[:1], str(tmp_path / "none"), *folders[2:]]) == 2
    assert "no such workspace" in capsys.readouterr().err
    assert main([*folders, "--truth", str(tmp_path / "no_truth")]) == 2
