"""Fixtures of the lidar tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from rdc.logs import reset_logging


@pytest.fixture(autouse=True)
def _drop_cli_log_handlers() -> Iterator[None]:
    """A CLI `main` run in-process installs handlers on the test's captured stderr; drop them."""
    yield
    reset_logging()
