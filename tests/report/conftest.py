"""The report tests' helpers (`report_run`, `chromium_page`) and the toolkit on the path."""

from __future__ import annotations

import sys
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]
# The toolkit is its own package; its page is opened in the browser too (as in tests/dataset).
sys.path.insert(0, str(PROJECT_ROOT / "evaluation_toolkit"))
