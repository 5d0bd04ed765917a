"""setup.py declares ranges, requirements-lock.txt the exact versions CI installs within them.

The runtime requirements are ranges so that a ROS machine's own builds fit (a Jetson's
torch, Ubuntu's numpy); ``make venv`` installs with ``-c requirements-lock.txt`` so that CI
gets the same versions on every run. A lock entry outside its range, a requirement with no
lock entry, or an exact pin in ``install_requires`` fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version
from pure_helpers import setup_script

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements-lock.txt"


def lock_entries(text: str) -> dict[str, Version]:
    """Canonical name -> pinned version; ValueError on a line that is not ``name==version``."""
    pins = {}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        requirement = Requirement(line)
        specifiers = list(requirement.specifier)
        if len(specifiers) != 1 or specifiers[0].operator != "==" or requirement.marker or requirement.extras:
            raise ValueError(f"requirements-lock.txt line {number}: {line!r} is not name==version")
        pins[canonicalize_name(requirement.name)] = Version(specifiers[0].version)
    return pins


def setup_requirements() -> list[Requirement]:
    """install_requires and every extra's requirements."""
    script = setup_script()
    texts = list(script.globals["INSTALL_REQUIRES"])
    for extra in script.setup["extras_require"].values():
        texts += extra
    return [Requirement(text) for text in texts]


def outside_the_lock(requirements, pins) -> list[str]:
    problems = []
    for requirement in requirements:
        pinned = pins.get(canonicalize_name(requirement.name))
        if pinned is None:
            problems.append(f"{requirement}: no entry in requirements-lock.txt")
        elif not requirement.specifier.contains(pinned, prereleases=True):
            problems.append(f"{requirement}: the lock pins {pinned}, outside the range")
    return problems


def test_every_requirement_of_setup_py_is_locked_within_its_range():
    assert not outside_the_lock(setup_requirements(), lock_entries(LOCK.read_text()))


def test_the_runtime_requirements_are_ranges_not_exact_pins():
    pinned = [text for text in setup_script().globals["INSTALL_REQUIRES"]
              if any(spec.operator in ("==", "===") for spec in Requirement(text).specifier)]
    assert not pinned


def test_make_venv_installs_with_the_lock():
    makefile = (ROOT / "Makefile").read_text()
    recipe = makefile.split("\n$(STAMP):", 1)[1].split("\n\n", 1)[0]
    assert "requirements-lock.txt" in recipe.splitlines()[0], "the stamp must depend on the lock"
    assert re.search(r"pip install -c requirements-lock\.txt -e '\.\[bench,test\]'", recipe), recipe


def test_the_check_finds_a_version_outside_its_range_and_a_missing_entry():
    pins = lock_entries("# header\ntorch==2.0.1\nnumpy==2.4.6  # note\n")
    problems = outside_the_lock([Requirement("torch>=2.1,<3"), Requirement("numpy>=1.24,<3"),
                                 Requirement("scipy>=1.10")], pins)
    assert problems == ["torch<3,>=2.1: the lock pins 2.0.1, outside the range",
                        "scipy>=1.10: no entry in requirements-lock.txt"]
    # A local build (+cpu) is within a range of the release.
    assert not outside_the_lock([Requirement("torch>=2.1,<3")], lock_entries("torch==2.13.0+cpu"))


@pytest.mark.parametrize("line", ["numpy>=2", "numpy", "numpy==2.4.6; python_version<'3.12'"])
def test_a_lock_line_that_is_not_an_exact_pin_is_refused(line):
    with pytest.raises(ValueError, match="line 1: .* is not name==version"):
        lock_entries(line)
