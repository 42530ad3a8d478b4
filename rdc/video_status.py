"""The videos step 6 could not localize, and why: `Workspace/videos_not_localized.json`.

Step 6 writes it (`<WxH>/<stem>` -> the reason) and removes it when every video is
localized; steps 10 and 11, the inspection and the summary skip or list those videos,
so one bad video never sinks the others' datasets.
"""

from __future__ import annotations

import json
from pathlib import Path

from rdc.fsutil import write_text_atomic


def write_not_localized(path: Path, failed: dict[str, str]) -> None:
    """Record `failed` at `path` (removed when it is empty)."""
    if failed:
        write_text_atomic(path, json.dumps(failed, indent=1, sort_keys=True) + "\n")
    else:
        path.unlink(missing_ok=True)


def read_not_localized(path: Path) -> dict[str, str]:
    """`<WxH>/<stem>` -> why, of the videos step 6 could not localize ({} when none)."""
    return json.loads(path.read_text()) if path.is_file() else {}
