"""The one exception type for problems a user can cause and fix."""

from __future__ import annotations

from pathlib import Path


class RdcError(Exception):
    """Bad input, a missing file, a wrong option: something the user can fix.

    The message says what was wrong, where (the path, when there is one) and
    what to do. The command-line entry points print it without a traceback and
    exit with status 2; library code never catches it to carry on.
    """

    def __init__(self, what: str, *, path: Path | str | None = None, fix: str | None = None):
        self.what = what
        self.path = Path(path) if path is not None else None
        self.fix = fix
        parts = [what if self.path is None else f"{self.path}: {what}"]
        if fix:
            parts.append(f"Fix: {fix}")
        super().__init__("\n".join(parts))
