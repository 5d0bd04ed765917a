"""Write requirements-lock.txt: the exact version of every distribution that
``pip install -e '.[bench,test]'`` brought into this virtual environment.

    .venv/bin/python .ci/lock.py            # write requirements-lock.txt
    .venv/bin/python .ci/lock.py --check    # exit 1 if the file differs

The set is the closure of the package's own requirements (with the bench and test
extras) over the installed distributions' metadata, so anything installed by hand into
the venv stays out. ``make venv`` installs with ``-c requirements-lock.txt``: CI gets
these versions, within setup.py's ranges (test/unit/test_requirements_lock.py). To move
the lock, upgrade the venv (``.venv/bin/pip install -U -e '.[bench,test]'``), run the
tests, then this script.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements-lock.txt"
PACKAGE = "spectral_allocator"
EXTRAS = ("bench", "test")
HEADER = """\
# The exact versions CI installs (make venv: pip install -c requirements-lock.txt -e '.[bench,test]'),
# each within setup.py's range (test/unit/test_requirements_lock.py). Made by .ci/lock.py from the
# venv's installed distributions; edit setup.py for a range, this file only through the script.
"""


def _wanted(requirement: Requirement, extras) -> bool:
    if requirement.marker is None:
        return True
    return any(requirement.marker.evaluate({"extra": extra}) for extra in (extras or ("",)))


def locked_versions() -> dict[str, str]:
    """Distribution name (as its metadata spells it) -> installed version, over the closure
    of the package's requirements with :data:`EXTRAS`."""
    found: dict[str, str] = {}
    pending = [Requirement(text) for text in distribution(PACKAGE).requires or ()]
    pending = [requirement for requirement in pending if _wanted(requirement, EXTRAS)]
    visited = set()
    while pending:
        requirement = pending.pop()
        key = (canonicalize_name(requirement.name), frozenset(requirement.extras))
        if key in visited:
            continue
        visited.add(key)
        try:
            dist = distribution(requirement.name)
        except PackageNotFoundError:
            sys.exit(f"lock: {requirement} is not installed in {sys.prefix}")
        found[dist.metadata["Name"]] = dist.version
        pending += [child for child in map(Requirement, dist.requires or ())
                    if _wanted(child, requirement.extras)]
    return found


def lock_text() -> str:
    versions = locked_versions()
    lines = [f"{name}=={versions[name]}" for name in sorted(versions, key=canonicalize_name)]
    return HEADER + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python .ci/lock.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help=f"write nothing; exit 1 if {LOCK.name} differs")
    args = parser.parse_args(argv)
    text = lock_text()
    if args.check:
        same = LOCK.is_file() and LOCK.read_text() == text
        print(f"{LOCK.name}: {'up to date' if same else 'differs from this venv'}")
        return 0 if same else 1
    LOCK.write_text(text)
    print(f"wrote {LOCK}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
