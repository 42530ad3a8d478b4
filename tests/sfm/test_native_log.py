"""What native code prints reaches the log, also from threads inside at once."""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable

import pytest

from rdc.sfm.native_log import native_output_to_log


def _identity(fd: int) -> tuple[int, int]:
    stat = os.fstat(fd)
    return stat.st_dev, stat.st_ino


def test_lines_printed_at_the_file_descriptor_are_logged(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="rdc.external")
    before = _identity(2)
    with native_output_to_log():
        os.write(2, b"I20261217 glog line\n")
        os.write(1, b"printed on stdout\n")
    assert _identity(2) == before
    logged = [r.getMessage() for r in caplog.records if r.name == "rdc.external.pycolmap"]
    assert logged == ["I20261217 glog line", "printed on stdout"]


def test_threads_inside_at_once_share_it_and_the_last_out_restores(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Thread a enters first and leaves first, while b is still inside and prints after."""
    caplog.set_level(logging.DEBUG, logger="rdc.external")
    before = (_identity(1), _identity(2))
    both_inside = threading.Barrier(2)
    a_left = threading.Event()
    errors: list[BaseException] = []

    def a() -> None:
        with native_output_to_log():
            both_inside.wait(timeout=10)
            for i in range(50):
                os.write(2, f"a {i}\n".encode())
        a_left.set()

    def b() -> None:
        with native_output_to_log():
            both_inside.wait(timeout=10)
            assert a_left.wait(timeout=10)
            for i in range(50):
                os.write(2, f"b {i}\n".encode())

    def run(target: Callable[[], None]) -> None:
        try:
            target()
        except BaseException as error:  # reported by the test below
            errors.append(error)

    threads = [threading.Thread(target=run, args=(f,)) for f in (a, b)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert not errors
    assert (_identity(1), _identity(2)) == before
    logged = {r.getMessage() for r in caplog.records if r.name == "rdc.external.pycolmap"}
    assert {f"{who} {i}" for who in "ab" for i in range(50)} <= logged
