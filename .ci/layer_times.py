#!/usr/bin/env python3
"""Tests and time per layer of a pytest run, from its JUnit XML (``make test`` writes
``build/test-results.xml``).

    .venv/bin/python .ci/layer_times.py build/test-results.xml

A layer is the folder under ``test/`` (unit, node, system). Its time is the sum of its
tests' durations (setup, call and teardown, as pytest reports them): in a parallel run
the layers overlap, so the sums add up to more than the run's wall time; they say where
the suite spends its time, and docs/TESTING.md quotes them.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ElementTree
from collections import defaultdict
from pathlib import Path


def layer_of(classname: str) -> str:
    """``test.unit.test_x`` -> ``unit``; anything else is its first part."""
    parts = classname.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "test" else parts[0]


def layer_times(path: Path) -> dict[str, tuple[int, float, int]]:
    """layer -> (tests, seconds, failed or errored)."""
    counts: dict[str, list] = defaultdict(lambda: [0, 0.0, 0])
    for case in ElementTree.parse(path).getroot().iter("testcase"):
        entry = counts[layer_of(case.get("classname", ""))]
        entry[0] += 1
        entry[1] += float(case.get("time", 0.0))
        entry[2] += any(child.tag in ("failure", "error") for child in case)
    return {layer: tuple(entry) for layer, entry in sorted(counts.items())}


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    path = Path(argv[0])
    if not path.is_file():
        print(f"layer_times: {path}: no such file (did pytest run?)", file=sys.stderr)
        return 1
    print("| layer | tests | failed | test time (sum) |\n|---|---:|---:|---:|")
    for layer, (tests, seconds, failed) in layer_times(path).items():
        print(f"| {layer} | {tests} | {failed} | {seconds / 60:.1f} min |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
