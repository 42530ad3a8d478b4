"""Command-line entry points. Each module has `build_parser()` and `main(argv) -> int`.

Every command line of rdc is here: the scripts' (run by the thin ones at the repository's
root) and those run as `python -m rdc.cli.NAME`: `synthetic` (a synthetic scene),
`synthetic_evaluate` and `synthetic_model_errors` (a run scored against its truth),
`report` (the report of an existing run), `telemetry` (a drone video's telemetry as a
CSV). The library imports none of them.

Every `main` is wrapped by `entry_point`, which makes memory cheap to get
(`rdc.memory`) and turns an `RdcError` into a one-line message on stderr and exit status
2, without a traceback. A command line
argparse refuses (a value outside its option's rule, `rdc.option_rules`) is returned
as its exit status too (2), so that `main(argv)` always returns the script's status.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable, Sequence

from rdc.errors import RdcError
from rdc.memory import configure_memory

EXIT_USER_ERROR = 2

MainFunction = Callable[[Sequence[str] | None], int]


def entry_point(main: MainFunction) -> MainFunction:
    """Wrap a script's `main(argv) -> int` so user errors exit cleanly."""

    @functools.wraps(main)
    def wrapped(argv: Sequence[str] | None = None) -> int:
        configure_memory()
        try:
            return main(argv)
        except RdcError as error:
            logging.getLogger("rdc").debug("user error", exc_info=True)
            print(f"error: {error}", file=sys.stderr)
            return EXIT_USER_ERROR
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        except SystemExit as exit_:  # argparse: -h (0) or a refused command line (2)
            if exit_.code is None or isinstance(exit_.code, int):
                return exit_.code or 0
            print(exit_.code, file=sys.stderr)
            return 1

    return wrapped


def run(main: MainFunction) -> None:
    """`if __name__ == "__main__": run(main)` for the top-level scripts."""
    sys.exit(main(sys.argv[1:]))
