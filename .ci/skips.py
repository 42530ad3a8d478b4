"""What a test run left out: every skipped test with its reason, from pytest's JUnit report.

    python .ci/skips.py REPORT.xml [--expect TOOL ...]

A test that skips because a tool is missing says so as `missing TOOL: how to get it`
(docs/testing.md). Exits 1 when one of them names a tool given to --expect (one this
machine should have had), or when no test ran at all; 0 otherwise.
"""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ElementTree
from collections import Counter

MISSING = re.compile(r"^missing (?P<tool>[\w.-]+):")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", help="pytest's --junitxml file")
    parser.add_argument("--expect", nargs="*", default=[], help="tools this machine must have")
    args = parser.parse_args(argv)

    root = ElementTree.parse(args.report).getroot()
    cases = list(root.iter("testcase"))
    skipped = [(case, case.find("skipped")) for case in cases]
    skipped = [(case, mark) for case, mark in skipped if mark is not None]
    ran = len(cases) - len(skipped)
    print(f"{ran} tests ran, {len(skipped)} skipped")
    missing: Counter[str] = Counter()
    for case, mark in skipped:
        reason = mark.get("message", "").strip() or (mark.text or "").strip()
        print(f"  skipped {case.get('classname')}::{case.get('name')}: {reason}")
        found = MISSING.match(reason)
        if found and found["tool"] in args.expect:
            missing[found["tool"]] += 1
    if ran <= 0:
        print("no test ran")
        return 1
    if missing:
        counts = ", ".join(f"{tool} ({n} tests)" for tool, n in sorted(missing.items()))
        print(f"tests skipped for tools this machine should have: {counts}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
