"""``python -m ppo_explorer.reference``: write (or ``--check``) ``docs/REFERENCE.md``, the
reference of the mission's topics, the nodes' parameters and the keys of ``report.json``,
made from the tables the code runs on.

- the topics: :data:`spectral_allocator.ros.topics.TOPICS` and the QoS profiles of
  :mod:`spectral_allocator.ros.qos`;
- the parameters of each node: the tables its params file (``config/NODE.yaml``) is made
  from (:func:`ppo_explorer.param_files.node_files`: the coordinator's, the
  agent's and the world's ``PARAMETERS`` and ``RANGES``);
- the report: :data:`ppo_explorer.launch.report.REPORT_KEYS`.

It lives in ``ppo_explorer`` because it reads the agent's and the world's tables (no
module of ``spectral_allocator`` imports ``ppo_explorer``). Change a table, then run this
command: ``make lint`` and ``test/unit/test_reference.py`` fail while the document and
the tables differ.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "REFERENCE.md"
COMMAND = "python -m ppo_explorer.reference"


def cell(text) -> str:
    """``text`` in one cell of a markdown table (a ``|`` would end the cell)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(header: tuple[str, ...], rows) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(value) for value in row) + " |" for row in rows]
    return lines


def topics_section() -> list[str]:
    from spectral_allocator.ros import qos, topics

    def shown(topic) -> str:
        return f"`{topic.absolute}`" if topic.scope == "team" else f"`/R/{topic.name}`"

    def type_of(topic) -> str:
        kind = topic.type_name.replace("/msg/", "/")
        return f"`{kind}` (`{topic.document}`)" if topic.document else f"`{kind}`"

    def profile(name: str) -> tuple:
        p = getattr(qos, name)
        return (f"`{name}`", p.reliability.name.lower(), p.durability.name.lower(),
                f"{p.history.name.lower()} {p.depth}")

    used = sorted({t.qos for t in topics.TOPICS})
    return [
        "## Topics", "",
        "Every topic of a mission (`spectral_allocator/ros/topics.py`). `/R/...` is one per robot `R`, "
        "in the robot's namespace; the others are the team's. The nodes' topic parameters default to "
        "these names: the agent's and the world's team topics absolute and robot topics relative to the "
        "robot's namespace, the coordinator's relative to its own (the root in a mission). "
        "`python -m ppo_explorer.mission --record` records every one. JSON documents are "
        "`std_msgs/String` with `schema` and `version` (`spectral_allocator/ros/mission_messages.py`); "
        "the document's schema is in brackets. Project nodes: "
        + ", ".join(f"`{n}`" for n in topics.PROJECT_NODES) + " (the mission launcher's monitor); "
        "the others are peers outside the project.", "",
        *table(("topic", "type", "QoS", "publishers", "subscribers", "what it carries"),
               [(shown(t), type_of(t), f"`{t.qos}`", ", ".join(t.publishers), ", ".join(t.subscribers),
                 t.description) for t in topics.TOPICS]),
        "", "### QoS profiles", "",
        "Named in `spectral_allocator/ros/qos.py`, where each is documented; both sides of a topic use "
        "the same one. Latched is transient local.", "",
        *table(("profile", "reliability", "durability", "history"), [profile(name) for name in used]),
        "",
    ]


def parameters_section() -> list[str]:
    from ppo_explorer.param_files import node_files
    from spectral_allocator.ros.parameters import yaml_value

    lines = ["## Parameters", "",
             "Every parameter of each node, at its default, as in its params file `config/NODE.yaml` "
             "(`python -m ppo_explorer.param_files` writes both from the same tables).", ""]
    for stem, spec in node_files().items():
        ranges = spec["ranges"]
        lines += [f"### {stem}", "", f"Params-file key `{spec['key']}`.", ""]
        lines += [f"{comment}." for comment in spec.get("extra_comments", ())]
        if spec.get("extra_comments"):
            lines.append("")
        lines += table(("parameter", "default", "range", "description"),
                       [(f"`{name}`", f"`{yaml_value(default)}`",
                         ranges[name].text().removeprefix("range ") if name in ranges else "", description)
                        for name, default, description in spec["rows"]])
        lines.append("")
    return lines


def report_section() -> list[str]:
    from ppo_explorer.launch.report import OPTIONAL_REPORT_KEYS, REPORT_KEYS

    return ["## report.json", "",
            "The keys of `OUT/report.json` of `python -m ppo_explorer.mission` "
            "(`ppo_explorer/launch/report.py`), in order; "
            + ", ".join(f"`{key}`" for key in OPTIONAL_REPORT_KEYS) + " only where said.", "",
            *table(("key", "meaning"), [(f"`{key}`", meaning) for key, meaning in REPORT_KEYS]), ""]


def reference_text() -> str:
    """The text ``docs/REFERENCE.md`` must have."""
    lines = ["# Reference", "",
             f"Made by `{COMMAND}` from the tables the code runs on; do not edit it by hand: change a "
             "table and run the command again (`make lint` fails while they differ).", "",
             "- [Topics](#topics)", "- [Parameters](#parameters)", "- [report.json](#reportjson)", ""]
    lines += topics_section() + parameters_section() + report_section()
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REFERENCE, help=f"the document (default {REFERENCE})")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if the document differs from the tables")
    args = parser.parse_args(argv)
    text = reference_text()
    current = args.out.read_text() if args.out.is_file() else None
    if current == text:
        return 0
    if args.check:
        print(f"{args.out} is out of date with the tables (run {COMMAND})", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
