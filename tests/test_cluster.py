"""Units of work on Dask (`rdc.cluster`, issue 17): the executors, then the tiny scene's steps
6 to 11 on a real scheduler and two real workers (one killed in step 6), and on `--workers 2`,
against the in-process run of the session's fixture."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from rdc.cluster import Executor, close_executors, executor_for, open_executor
from rdc.errors import RdcError
from rdc.options import full_parser, options_from_args
from rdc.sfm.profile import Phase, SfmProfile
from tests.conftest import TINY_PIPELINE_FLAGS, PartialWorkspace

PROJECT_ROOT = Path(__file__).resolve().parents[1]
VIDEO = "320x240/flight_01"


def _square_or_fail(value: int) -> int:
    """A unit: fails for negative values."""
    if value < 0:
        raise ValueError(f"negative: {value}")
    return value * value


def _pid(_: int) -> int:
    return os.getpid()


def test_in_process_map_keeps_order_and_names_failures() -> None:
    outcomes = Executor().map(_square_or_fail, [("a", 2), ("b", -1), ("c", 3)], desc="test")
    assert [o.key for o in outcomes] == ["a", "b", "c"]
    assert [o.value for o in outcomes] == [4, None, 9]
    failed = outcomes[1]
    assert not failed.ok and failed.error == "negative: -1"
    assert "this process" in failed.worker and str(os.getpid()) in failed.worker
    assert failed.describe_failure().startswith("b failed on this process")
    assert outcomes[0].max_rss_mb > 0


def test_no_option_is_this_process() -> None:
    executor = open_executor()
    assert not executor.distributed and executor.description == "this process"


def test_a_cluster_without_dask_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    for workers, scheduler in ((2, None), (None, "tcp://127.0.0.1:8786")):
        with pytest.raises(RdcError) as error:
            open_executor(workers, scheduler)
        assert "not installed" in str(error.value) and ".[cluster]" in str(error.value)


def test_cluster_options_parse_and_are_not_recorded() -> None:
    from rdc.step_options import (
        ConversionStepOptions,
        GroundTruthStepOptions,
        LocalizationStepOptions,
        VideosStepOptions,
    )

    options = options_from_args(full_parser().parse_args(["--scheduler", "tcp://10.0.0.1:8786"]))
    assert options.scheduler == "tcp://10.0.0.1:8786" and options.workers is None
    for cls in (
        VideosStepOptions,
        LocalizationStepOptions,
        GroundTruthStepOptions,
        ConversionStepOptions,
    ):
        assert {"workers", "scheduler"} <= cls.names()
        assert not {"workers", "scheduler"} & cls.recorded_names()
    for argv in (["--workers", "0"], ["--scheduler", "localhost"], ["--workers", "2",
                 "--scheduler", "tcp://h:1"]):  # fmt: skip
        with pytest.raises(SystemExit):
            full_parser().parse_args(argv)


def test_profiles_of_units_add_up() -> None:
    total, one = SfmProfile(), SfmProfile()
    one.phases["mapping"] = Phase(wall_s=2.0, cpu_s=3.0, calls=1, images=10)
    total.add(one)
    total.add(one)
    assert total.phases["mapping"] == Phase(wall_s=4.0, cpu_s=6.0, calls=2, images=20)


# --------------------------------------------------------------------------- a real cluster


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class DaskCluster:
    """`dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays
    dead, as a lost machine) on 127.0.0.1."""

    address: str
    scheduler: subprocess.Popen[bytes]
    workers: dict[str, subprocess.Popen[bytes]]
    """By worker name (`w0`, `w1`)."""

    def client(self) -> Any:
        from distributed import Client

        return Client(self.address, timeout=30)


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    pytest.importorskip("distributed", reason="missing dask: pip install '.[cluster]'")
    # the tests' own units (this module) are importable there too
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(map(str, (PROJECT_ROOT, Path(__file__).parent))),
    }
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = ["--no-dashboard"]
    logs = tmp_path / "dask_logs"
    logs.mkdir()
    started: list[subprocess.Popen[bytes]] = []

    def start(name: str, *args: str) -> subprocess.Popen[bytes]:
        with (logs / f"{name}.log").open("wb") as log:
            process = subprocess.Popen(
                [sys.executable, "-m", "dask", *args, *common],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        started.append(process)
        return process

    try:
        scheduler = start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port))
        workers = {
            name: start(
                name,
                "worker",
                address,
                "--name",
                name,
                "--nthreads",
                "1",
                "--no-nanny",
                "--host",
                "127.0.0.1",
            )
            for name in ("w0", "w1")
        }
        cluster = DaskCluster(address, scheduler, workers)
        deadline = time.monotonic() + 120
        while True:  # the scheduler may not listen yet
            try:
                with cluster.client() as client:
                    client.wait_for_workers(2, timeout=120)
                break
            except OSError:
                assert time.monotonic() < deadline, (logs / "scheduler.log").read_text()
                time.sleep(1)
        yield cluster
    finally:
        for process in started:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGTERM)
        for process in started:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


def test_units_on_a_real_scheduler(dask_cluster: DaskCluster) -> None:
    executor = open_executor(scheduler=dask_cluster.address)
    try:
        assert executor.distributed
        units = [(f"u{i}", i) for i in range(-1, 6)]
        outcomes = executor.map(_square_or_fail, units, desc="test")
        assert [o.value for o in outcomes] == [None, 0, 1, 4, 9, 16, 25]
        assert outcomes[0].error == "negative: -1"
        assert "worker w" in outcomes[0].worker and "127.0.0.1" in outcomes[0].worker
        pids = {o.value for o in executor.map(_pid, [(str(i), i) for i in range(8)], desc="t")}
        assert os.getpid() not in pids
    finally:
        executor.close()


def test_no_scheduler_there_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed", reason="missing dask: pip install '.[cluster]'")
    monkeypatch.setattr("rdc.cluster.CONNECT_TIMEOUT_S", 3)
    with pytest.raises(RdcError, match="no Dask scheduler answers"):
        executor_for(scheduler=f"tcp://127.0.0.1:{_free_port()}")


# --------------------------------------------------------------------------- the tiny scene


def _rerun_steps(
    partial: PartialWorkspace, tmp_path: Path, first: int, *extra: str
) -> subprocess.Popen[str]:
    """Steps `first` to 11 of the copy `partial` (see `_fresh_copy`)."""
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *partial.folder_args(),
        *TINY_PIPELINE_FLAGS, "--resume_work", "--begin_step", str(first),
        "--log", str(tmp_path / "run.log"), *extra,
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _fresh_copy(partial: PartialWorkspace, tmp_path: Path, first: int) -> PartialWorkspace:
    """A copy of the fixture whose steps `first` (6 or 10) to 11 will run again: their
    outputs removed."""
    import shutil

    copy = partial.copy(tmp_path / "run")
    steps = copy.workspace / ".rdc" / "steps"  # they name the fixture's outputs
    redone = [p for p in steps.iterdir() if p.name[:2].isdigit() and int(p.name[:2]) >= first]
    outputs = {
        6: [copy.raw, copy.workspace / "Video_reconstructions"],
        10: [copy.raw / "ground_truth_depth", copy.raw / "occlusion_depth"],
    }[first]
    for path in [*outputs, copy.converted, *redone]:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    return copy


def _dataset_files(dataset: Path) -> set[str]:
    return {str(p.relative_to(dataset)) for p in dataset.rglob("*") if p.is_file()}


def _check_against_in_process(
    tiny_scene: Path, reference: PartialWorkspace, run: PartialWorkspace
) -> dict[str, Any]:
    """The run's dataset has the in-process run's files and, within noise, its scores."""
    from rdc.formats.colmap_model import read_model
    from rdc.layout import Layout
    from rdc.sfm.localization import merge_lowfps_models, videos_to_localize
    from rdc.synthetic.evaluate import evaluate

    dataset, expected = run.converted / "dataset", reference.converted / "dataset"
    mine_files, theirs_files = _dataset_files(dataset), _dataset_files(expected)
    # the same files, but for the depth of a frame or two the trajectory filter judged
    # otherwise (the photogrammetry is not bit-reproducible from run to run)
    assert {f for f in mine_files if not f.endswith(".npy")} == {
        f for f in theirs_files if not f.endswith(".npy")
    }
    assert len(mine_files ^ theirs_files) <= 2, sorted(mine_files ^ theirs_files)
    # georef_full: the same images as the in-process run's, each video merged once
    full, theirs_full = (
        read_model(p.workspace / "Thorough" / "georef_full") for p in (run, reference)
    )
    names = sorted(im.name for im in full.images.values() if im.has_pose)
    assert names == sorted(im.name for im in theirs_full.images.values() if im.has_pose)
    assert any(name.startswith(f"Videos/{VIDEO}/") for name in names)
    layout = Layout.from_folders(run.input, run.workspace, run.raw, run.converted)
    videos = videos_to_localize(layout.workspace.videos)
    assert merge_lowfps_models(layout.workspace, layout.raw, videos) == 0  # merged already
    mine = evaluate(tiny_scene / "truth", dataset)["videos"][VIDEO]
    theirs = evaluate(tiny_scene / "truth", expected)["videos"][VIDEO]
    print({k: (mine[k], theirs[k]) for k in ("frames_localized", "frames_with_depth",
           "abs_rel_median", "outlier_rate", "density", "ate_rmse_m")})  # fmt: skip
    assert mine["frames_localized"] == mine["frames_in_truth"] == theirs["frames_localized"]
    assert abs(mine["frames_with_depth"] - theirs["frames_with_depth"]) <= 2
    assert abs(mine["abs_rel_median"] - theirs["abs_rel_median"]) < 0.001
    assert abs(mine["outlier_rate"] - theirs["outlier_rate"]) < 0.005
    assert abs(mine["density"] - theirs["density"]) < 0.02
    assert abs(mine["ate_rmse_m"] - theirs["ate_rmse_m"]) < 0.005
    return dict(mine)


@pytest.mark.slow
def test_tiny_scene_on_a_scheduler_with_a_worker_killed_in_step_6(
    tiny_scene: Path,
    tiny_partial_workspace: PartialWorkspace,
    dask_cluster: DaskCluster,
    tmp_path: Path,
) -> None:
    run = _fresh_copy(tiny_partial_workspace, tmp_path, 6)
    process = _rerun_steps(run, tmp_path, 6, "--scheduler", dask_cluster.address)
    killed = ""
    try:
        with dask_cluster.client() as client:
            deadline = time.monotonic() + 600
            while not killed:  # the worker localizing the video, SIGKILLed mid-way
                assert process.poll() is None, process.communicate()[1][-3000:]
                assert time.monotonic() < deadline, "step 6 never ran on the cluster"
                busy = [
                    address
                    for address, keys in client.processing().items()
                    if any("localize_video_unit" in str(key) for key in keys)
                ]
                if busy:
                    time.sleep(8)  # the unit takes about 25 s
                    names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
                    killed = str(names[busy[0]])
                    os.kill(dask_cluster.workers[killed].pid, signal.SIGKILL)
                time.sleep(0.5)
        stdout, stderr = process.communicate(timeout=900)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, stderr[-3000:]
    assert dask_cluster.workers[killed].poll() == -signal.SIGKILL
    survivor = next(name for name in dask_cluster.workers if name != killed)
    log = (tmp_path / "run.log").read_text()
    assert f"{VIDEO} done on worker {survivor} " in log
    assert "not localized" not in stdout
    _check_against_in_process(tiny_scene, tiny_partial_workspace, run)


@pytest.mark.slow
def test_tiny_scene_on_a_local_cluster_of_two_workers(
    tiny_scene: Path, tiny_partial_workspace: PartialWorkspace, tmp_path: Path
) -> None:
    """Steps 10 and 11 (step 6's units on Dask are the test above's): the local cluster
    started and stopped, step 10's frames shared by its two workers, the same dataset."""
    pytest.importorskip("distributed", reason="missing dask: pip install '.[cluster]'")
    run = _fresh_copy(tiny_partial_workspace, tmp_path, 10)
    process = _rerun_steps(run, tmp_path, 10, "--workers", "2")
    _, stderr = process.communicate(timeout=900)
    assert process.returncode == 0, stderr[-3000:]
    log = (tmp_path / "run.log").read_text()
    assert "local Dask cluster of 2 workers" in log
    # step 10's frames ran as units of 25 frames, on both workers
    frame_units = [line for line in log.splitlines() if "flight_01 frames " in line]
    assert len(frame_units) == 4
    assert len({line.split(" done on worker ")[1].split()[0] for line in frame_units}) == 2
    _check_against_in_process(tiny_scene, tiny_partial_workspace, run)


def _tree(root: Path, run: Path) -> dict[str, bytes]:
    """Every file under `root`, with `run`'s folder (the copies' differ) named `RUN`."""
    return {
        str(path.relative_to(root)): path.read_bytes().replace(str(run).encode(), b"RUN")
        for path in sorted(p for p in root.rglob("*") if p.is_file())
    }


def _run_step_3(partial: PartialWorkspace, *extra: str) -> None:
    """Step 3 on its own, on the copy's input and workspace."""
    from rdc.layout import Layout
    from rdc.media.step import run_videos
    from rdc.pipelines import step_context

    args = full_parser().parse_args([*partial.folder_args(), *TINY_PIPELINE_FLAGS, *extra])
    options = options_from_args(args)
    layout = Layout.from_folders(partial.input, partial.workspace, partial.raw, partial.converted)
    try:
        run_videos(step_context("videos", options, layout))
    finally:
        close_executors()


@pytest.mark.slow
def test_step_3_on_a_scheduler_gives_the_same_frames_and_masks(
    tiny_partial_workspace: PartialWorkspace,
    dask_cluster: DaskCluster,
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
) -> None:
    from rdc.layout import Workspace

    here = tiny_partial_workspace.copy(tmp_path / "here")
    there = tiny_partial_workspace.copy(tmp_path / "there")
    _run_step_3(here)
    with caplog.at_level(logging.INFO, logger="rdc.cluster"):
        _run_step_3(there, "--scheduler", dask_cluster.address)
    assert f"{VIDEO} done on worker w" in caplog.text
    mine, theirs = Workspace(there.workspace), Workspace(here.workspace)
    videos = _tree(mine.videos, there.root)
    assert videos == _tree(theirs.videos, here.root)
    assert sum(name.endswith(".jpg") for name in videos) >= 90
    masks = _tree(mine.masks / "Videos", there.root)
    assert len(masks) >= 90 and masks == _tree(theirs.masks / "Videos", here.root)
