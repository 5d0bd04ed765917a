"""Parameter ranges, descriptors and params files, one rule for every node.

A node's parameters are rows ``(name, default, description)`` (the tables in
``coordinator_parameters``, ``agent``, ``world`` and :mod:`graph_parameters`); each node
module adds ``RANGES``, name -> :class:`Range`, for its numeric parameters. From both:

* :func:`declare` declares a parameter with a ``ParameterDescriptor`` carrying the
  description and an ``IntegerRange`` / ``FloatingPointRange``, so that
  ``ros2 param describe`` shows the range and rclpy itself refuses a value outside it,
  at start-up (an override, a params file) and on a later set; a refusal at start-up is
  a ``ValueError`` naming the parameter and the range (the node's ``main`` prints it as
  ``node: reason``, see :mod:`node_runner`);
* :func:`params_file_text` writes the standard ROS 2 params file of a node's defaults,
  one comment line per parameter (``config/*.yaml``, made by
  ``python -m ppo_explorer.param_files``);
* :func:`config_dir` finds those files: the checkout's ``config/``, else the installed
  ``share/spectral_allocator/config``.

A ROS range is closed (``from_value <= v <= to_value``). An open end is written as a
finite stand-in, and the description says so: ``> 0`` as :data:`POSITIVE_MIN`, no upper
limit as :data:`FLOAT_NO_LIMIT` or :data:`INT_NO_LIMIT`.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

#: The lower bound that stands for "> 0" in a floating-point range.
POSITIVE_MIN = 1e-6
#: The upper bound that stands for "no upper limit" in a floating-point range.
FLOAT_NO_LIMIT = 1e9
#: The upper bound that stands for "no upper limit" in an integer range (int32's largest).
INT_NO_LIMIT = 2**31 - 1
#: ``ros2 run`` package whose ``share/`` holds ``config/``.
SHARE_PACKAGE = "spectral_allocator"


@dataclass(frozen=True)
class Range:
    """The closed range ``low .. high`` of a numeric parameter (``step`` 0: any value).

    ``int`` bounds make an ``IntegerRange``, ``float`` bounds a ``FloatingPointRange``.
    """

    low: int | float
    high: int | float
    step: int | float = 0

    @property
    def integer(self) -> bool:
        return isinstance(self.low, int) and isinstance(self.high, int)

    def text(self) -> str:
        """``range 1e-06 .. 1e+09 (that is > 0, no upper limit)``: the declared range, and
        what its stand-in bounds mean."""
        notes = []
        if self.low == POSITIVE_MIN:
            notes.append("that is > 0")
        if self.high in (FLOAT_NO_LIMIT, INT_NO_LIMIT):
            notes.append("no upper limit")
        step = f" step {self.step}" if self.step else ""
        note = f" ({', '.join(notes)})" if notes else ""
        return f"range {self.low:g} .. {self.high:g}{step}{note}" if not self.integer else \
            f"range {self.low} .. {self.high}{step}{note}"


def between(low, high, step=0) -> Range:
    return Range(low, high, step)


def at_least(low: float) -> Range:
    """``low`` or more (float, no upper limit)."""
    return Range(float(low), FLOAT_NO_LIMIT)


def positive() -> Range:
    """``> 0`` (float, no upper limit)."""
    return Range(POSITIVE_MIN, FLOAT_NO_LIMIT)


def count(low: int = 0) -> Range:
    """An integer ``low`` or more (no upper limit)."""
    return Range(int(low), INT_NO_LIMIT)


def full_description(name: str, description: str, ranges: dict) -> str:
    """``description``, then the range of ``name`` if it has one (``--help``, the files)."""
    bounds = ranges.get(name)
    return description if bounds is None else f"{description}; {bounds.text()}"


def describe(name: str, description: str, ranges: dict, *, read_only: bool = False) -> ParameterDescriptor:
    """The descriptor of ``name``: its description and range (from ``ranges``), read-only or not."""
    descriptor = ParameterDescriptor(description=full_description(name, description, ranges),
                                     read_only=read_only)
    bounds = ranges.get(name)
    if bounds is not None:
        if bounds.integer:
            descriptor.integer_range = [IntegerRange(from_value=bounds.low, to_value=bounds.high,
                                                     step=int(bounds.step))]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(bounds.low), to_value=float(bounds.high), step=float(bounds.step))]
    return descriptor


def declare(node, name: str, default, description: str, ranges: dict, *, read_only: bool = False):
    """``node.declare_parameter`` with :func:`describe`'s descriptor; the declared parameter.

    rclpy checks the start-up value (override or params file) against the range and raises
    ``InvalidParameterValueException``; that becomes a ``ValueError`` ``name: ...`` that
    names the range, the way every other refused start-up value of these nodes reads.
    """
    try:
        return node.declare_parameter(name, default, describe(name, description, ranges,
                                                              read_only=read_only))
    except InvalidParameterValueException as error:
        raise ValueError(f"{name}: outside its {ranges[name].text() if name in ranges else 'rules'}"
                         f" ({error})") from None


# ---------------------------------------------------------------------- params files


def yaml_value(value) -> str:
    """``value`` as a params-file scalar or flow sequence of the parameter's own type.

    Floats keep a ``.`` or exponent (``2.0``, ``1e-06``) so rcl types them DOUBLE; strings
    are double-quoted (``""``, ``"8"`` stay strings); a typed empty array is ``[]`` (rcl
    passes it as no value: the node's typed default ``[]`` stands).
    """
    if isinstance(value, Parameter.Type):
        return "[]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    raise TypeError(f"no params-file form for {value!r}")


def params_file_text(key: str, header: str, rows, ranges: dict, *, extra_comments=()) -> str:
    """The params file of ``rows`` (their defaults) for the nodes ``key`` matches
    (``/**/coordinator``), each parameter after a one-line comment (description, range)."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += [f"{key}:", "  ros__parameters:"]
    lines += [f"    # {comment}" for comment in extra_comments]
    for name, default, description in rows:
        lines.append(f"    # {full_description(name, description, ranges)}")
        lines.append(f"    {name}: {yaml_value(default)}")
    return "\n".join(lines) + "\n"


def config_dir() -> Path | None:
    """The folder of the nodes' params files: the checkout's ``config/`` when this package
    runs from one, else ``share/spectral_allocator/config`` of its ament prefix (colcon) or
    of ``sys.prefix`` (pip); None if neither has them."""
    def ament_share():
        try:
            from ament_index_python.packages import get_package_share_directory
            return Path(get_package_share_directory(SHARE_PACKAGE)) / "config"
        except (ImportError, LookupError, OSError):   # no ament index (pip) or not in it
            return None

    candidates = (lambda: Path(__file__).resolve().parents[2] / "config", ament_share,
                  lambda: Path(sys.prefix) / "share" / SHARE_PACKAGE / "config")
    for candidate in candidates:
        path = candidate()
        if path is not None and (path / "coordinator.yaml").is_file():
            return path
    return None


def params_file_args(node: str) -> list[str]:
    """``["--params-file", FILE]`` of ``node``'s file (``coordinator``, ``agent``, ``world``),
    for a ``--ros-args`` block before its ``-p`` overrides; [] when no file is found."""
    folder = config_dir()
    return [] if folder is None else ["--params-file", str(folder / f"{node}.yaml")]
